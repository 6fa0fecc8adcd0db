"""``amsipd run``: the service's composition. It builds the parts (driver, camera, optimizer
worker, telemetry, the control and frame loops), starts them in order, tells systemd READY=1 once
the first control cycle ran, then supervises from the main thread: signals, reloads, the health
of every part, progress and the stats line. A fault anywhere ends in the arm stopped, every part
shut down and the documented exit code (:class:`Exit`).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from hal import ArmDriver, CameraDriver, HalError, Lifecycle, Placeable, load_driver

from ..core.index import evaluate
from ..core.kinematics import hand
from ..core.world import load_world
from ..errors import AmsipError
from ..preview.control import PreviewController
from ..preview.pipeline import start_configuration
from ..schema.daemon import DaemonConfig
from .control_loop import ControlLoop
from .exits import Exit
from .frame_loop import FrameLoop, FrameRecords
from .realtime import apply_process_settings, freeze_garbage_collector
from .reload import Reloader, live_config
from .sdnotify import Notifier
from .timing import CycleStats
from .worker import make_worker

log = logging.getLogger("amsipd")

SUPERVISE_S = 0.02  # the main thread's period: signals, health, progress (s)
JOIN_S = 0.5  # how long a loop thread may take to end after a stop (s)


class Service:
    """One daemon run. ``telemetry_factory(cfg, effective_config)`` opens the telemetry (None:
    no telemetry); ``keep_records`` keeps per-frame records for a report (:attr:`records`)."""

    def __init__(self, cfg: DaemonConfig, config_file: Path, sets: list[str],
                 duration_s: float | None = None, notifier: Notifier | None = None,
                 telemetry_factory=None, keep_records: bool = False, progress: bool = False,
                 keep_samples_s: float = 600.0, install_signals: bool = True):
        self.cfg = cfg
        self.config_file, self.sets = Path(config_file), list(sets)
        self.duration_s = duration_s
        self.notify = notifier or Notifier()
        self.telemetry_factory = telemetry_factory
        self.progress, self.install_signals = progress, install_signals
        self.stop_event = threading.Event()
        self.reload_flag = threading.Event()
        self.exit_code = Exit.OK
        self.fault: str | None = None
        self.fault_t: float | None = None  # monotonic time the fault was detected
        self.world = load_world(cfg.scene)
        self.arm = self.world.arm
        self.control_stats = CycleStats(int(cfg.loop.control_rate_hz * keep_samples_s))
        self.frame_stats = CycleStats(int(cfg.loop.frame_rate_hz * keep_samples_s))
        self.records = FrameRecords() if keep_records else None
        self.driver: ArmDriver | None = None
        self.camera: CameraDriver | None = None
        self.worker = None
        self.telemetry = None
        self.control: ControlLoop | None = None
        self.frames: FrameLoop | None = None
        self.reloader = Reloader(self.config_file, self.sets, lambda: self.cfg, self.apply_live,
                                 self.notify, self.summary_line)
        self._threads: list[threading.Thread] = []

    # ------------------------------------------------------------------ faults

    def fail(self, code: int, message: str) -> None:
        """Record the first fault (its message, exit code and monotonic time) and ask every part
        to stop: the control thread commands zero velocity at its next cycle."""
        if self.fault is None:
            self.fault, self.exit_code, self.fault_t = message, Exit(code), time.monotonic()
            log.error("%s", message)
        self.stop_event.set()

    def request_stop(self, reason: str) -> None:
        """A clean stop (SIGTERM, SIGINT): the same path as a fault, with exit code 0."""
        log.info("%s: stopping", reason)
        self.stop_event.set()

    # ------------------------------------------------------------------ start-up

    def controller(self) -> PreviewController:
        return PreviewController(self.arm, self.world.scene,
                                 self.cfg.control or self.world.config.scene.control)

    def _start_driver(self) -> None:
        cls = load_driver(self.cfg.driver.name, ArmDriver)
        self.driver = cls(self.arm, dict(self.cfg.driver.config))
        if isinstance(self.driver, Placeable) and "initial_q_rad" not in self.cfg.driver.config:
            self.driver.set_initial(start_configuration(self.world, 0))
        self.driver.configure()
        self.driver.activate()

    def _start_camera(self) -> None:
        cls = load_driver(self.cfg.camera.name, CameraDriver)
        self.camera = cls({"scene": self.cfg.scene, **self.cfg.camera.config})
        self.camera.start()

    def _start_parts(self) -> int | None:
        """Driver, camera, optimizer, telemetry in that order; an exit code if one failed."""
        cfg = self.cfg
        try:
            self._start_driver()
            self._start_camera()
        except (HalError, AmsipError) as e:
            log.error("driver %s did not start: %s", cfg.driver.name, e)
            return Exit.DRIVER_START
        try:
            self.worker = make_worker(cfg.optimizer.isolation, self.world, cfg.scene, cfg.optimizer.ga)
            self.worker.start(self.stop_event, 120.0)
        except AmsipError as e:
            log.error("%s", e)
            return Exit.OPTIMIZER
        if cfg.telemetry.enabled and self.telemetry_factory is not None:
            try:
                self.telemetry = self.telemetry_factory(cfg, self.effective_config())
            except AmsipError as e:
                log.error("telemetry did not start: %s", e)
                return Exit.CONFIG
        return None

    def _build_loops(self) -> None:
        self.control = ControlLoop(self.driver, self.cfg.driver.name, self.world.scene.path,
                                   self.controller(), self.cfg.loop, self.cfg.realtime,
                                   self.worker.latest, self.notify, self.control_stats, self.fail,
                                   self.stop_event)
        self.frames = FrameLoop(lambda: self.cfg, self.arm, self.world.scene, self.camera,
                                self.worker, self.control, self.frame_stats, self.control_stats,
                                self.telemetry, self.records, lambda: self.fault,
                                lambda: self.driver.state.value)

    def _warm_up(self) -> None:
        """Call every compiled kernel the loops use once before they start: the first call of a
        kernel loads it from numba's cache (or compiles it, holding the GIL for a second or more
        on a cold cache), which must not land in a timed cycle. The control law, the path, the
        index and the telemetry's hand; the optimizer warms up its own when it starts.
        tests/test_daemon.py checks that no kernel is first called once the loops run."""
        q = self.driver.read().q_rad
        path = self.world.scene.path
        self.control.controller.command(q, path.position(0.0), np.zeros(self.arm.m), q, 0.01)
        path.position(np.zeros(2))
        evaluate(self.arm, self.world.scene, q)
        hand(self.arm, q)
        self.worker.latest()  # a process worker's seqlock read kernel

    # ------------------------------------------------------------------ run

    def run(self) -> int:
        cfg = self.cfg
        self._install_signals()
        apply_process_settings(cfg.realtime)
        try:
            code = self._start_parts()
            if code is not None:
                return code
            self._build_loops()
            self._warm_up()
            if cfg.realtime.gc_freeze:
                freeze_garbage_collector()
            self.control.t0 = time.monotonic()
            self._start_thread("control", self.control.run)
            if not self._wait_first_cycle(5.0):
                return self.exit_code
            self.notify.ready(f"running {cfg.robot_id} on {cfg.driver.name}")
            log.info("ready: %s, driver %s active, control %g Hz, frames %g Hz, optimizer in a %s",
                     cfg.robot_id, cfg.driver.name, cfg.loop.control_rate_hz,
                     cfg.loop.frame_rate_hz, cfg.optimizer.isolation)
            self._start_thread("frames", lambda: self.frames.run(self.stop_event))
            self._supervise()
            return self.exit_code
        finally:
            self._stop_everything()

    def _start_thread(self, name: str, target) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(t)
        t.start()

    def _wait_first_cycle(self, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        while not self.control.first_cycle.is_set():
            if self.stop_event.is_set():
                return False
            if time.monotonic() > t_end:
                self.fail(Exit.DRIVER_FAULT, f"the control loop did not complete a cycle in {timeout_s:g} s")
                return False
            self.stop_event.wait(SUPERVISE_S)
        return True

    def _supervise(self) -> None:
        """The main thread until a stop: signals (handled between these waits), reloads, the
        parts' health, the progress and stats lines, and --duration (counted from READY)."""
        t_ready = time.monotonic()
        next_stats = t_ready + self.cfg.loop.stats_interval_s
        next_progress = t_ready
        while not self.stop_event.wait(SUPERVISE_S):
            now = time.monotonic()
            self._check_health(now)
            if self.reload_flag.is_set():
                self.reload_flag.clear()
                self.reloader.request()
            if self.progress and now >= next_progress:
                sys.stderr.write(f"\r{self.summary_line(2.0)}   ")
                next_progress = now + 0.25
            if now >= next_stats:
                line = self.summary_line()
                log.info("%s", line)
                self.notify.status(line)
                next_stats = now + self.cfg.loop.stats_interval_s
            if self.duration_s is not None and now - t_ready >= self.duration_s:
                break
        if self.progress:
            sys.stderr.write("\n")

    def _check_health(self, now: float) -> None:
        why = self.worker.health(now)
        if why is not None:
            self.fail(Exit.OPTIMIZER, f"optimizer failed: {why}; the arm is stopped")
        if self.frames.error is not None:
            self.fail(Exit.OPTIMIZER, f"frame loop: {self.frames.error}; the arm is stopped")

    # ------------------------------------------------------------------ stop

    def _stop_everything(self) -> None:
        """End the loops (the control thread's last act is the zero command), then shut every
        part down, each step bounded in time. Should the control thread not have stopped the arm
        (it died or hangs), the arm is stopped from here, with an error line."""
        self.stop_event.set()
        self.notify.stopping()
        for t in self._threads:
            t.join(JOIN_S)
        if self.driver is not None and (self.control is None or self.control.stopped_at is None):
            if self.control is not None and self.control.first_cycle.is_set():
                log.error("the control thread did not stop the arm: stopping it from the main thread")
            try:
                self.driver.stop()
            except HalError as e:
                log.error("driver %s: stop failed: %s", self.cfg.driver.name, e)
        self._shutdown_driver()
        for part, how in ((self.camera, "stop"), (self.worker, "stop"), (self.telemetry, "close")):
            try:
                if part is not None:
                    getattr(part, how)()
            except Exception as e:
                log.error("shutting down %s: %s", type(part).__name__, e)
        log.info("stopped: %s", self.summary_line())
        self.notify.close()

    def _shutdown_driver(self) -> None:
        if self.driver is None:
            return
        for step in ("deactivate", "shutdown"):
            try:
                if step != "deactivate" or self.driver.state is Lifecycle.ACTIVE:
                    getattr(self.driver, step)()
            except HalError as e:
                log.error("driver %s: %s failed: %s", self.cfg.driver.name, step, e)

    # ------------------------------------------------------------------ signals and reload

    def _install_signals(self) -> None:
        if not self.install_signals or threading.current_thread() is not threading.main_thread():
            return

        def stop(signum, _frame):
            self.request_stop(signal.Signals(signum).name)

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGHUP, lambda *_: self.reload_flag.set())

    def apply_live(self, new: DaemonConfig, live: list[str]) -> dict[str, str]:
        """Put the live fields of ``new`` in effect; the fields that could not be, with why."""
        refused: dict[str, str] = {}
        self.cfg = live_config(self.cfg, new)
        if any(k.startswith("control") for k in live) and self.control is not None:
            self.control.controller = self.controller()  # the next control cycle uses it
        if any(k.startswith("optimizer.ga") for k in live) and new.optimizer.ga is not None:
            try:
                self.worker.retune(new.optimizer.ga)
            except AmsipError as e:
                refused.update({k: f"was not applied: {e}" for k in live if k.startswith("optimizer.ga")})
        if self.telemetry is not None:
            self.telemetry.set_effective_config(self.effective_config())
        return refused

    def effective_config(self) -> dict:
        scene = self.world.config.scene
        if self.cfg.control is not None:
            scene = scene.model_copy(update={"control": self.cfg.control})
        if self.cfg.optimizer.ga is not None:
            scene = scene.model_copy(update={"optimizer": self.cfg.optimizer.ga})
        return {"daemon": self.cfg.model_dump(mode="json"), "scene": scene.model_dump(mode="json"),
                "robot": self.world.config.robot.model_dump(mode="json"),
                "config_file": str(self.config_file)}

    # ------------------------------------------------------------------ lines

    def summary_line(self, seconds: float | None = None) -> str:
        """One line: path time, S, and lateness over the last ``seconds`` (default: one stats
        interval)."""
        loop = self.cfg.loop
        seconds = seconds or loop.stats_interval_s
        f = self.frame_stats.summary(int(seconds * loop.frame_rate_hz) + 1)
        c = self.control_stats.summary(int(seconds * loop.control_rate_hz) + 1)
        s = self.control.sample if self.control is not None else None
        S = float(evaluate(self.arm, self.world.scene, s.q).S) if s is not None else float("nan")

        def ms(v):
            return f"{1e3 * v:.2f}ms"

        return (f"t={s.t_path if s else 0:.1f}s S={S:.3f} frame late p99={ms(f.get('lateness_p99_s', 0))} "
                f"max={ms(f.get('lateness_max_s', 0))} overruns={f['overruns']}; control "
                f"{loop.control_rate_hz:g}Hz late p99={ms(c.get('lateness_p99_s', 0))} "
                f"max={ms(c.get('lateness_max_s', 0))} overruns={c['overruns']}")
