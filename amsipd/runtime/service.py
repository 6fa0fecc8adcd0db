"""``amsipd run``: the service's composition. It builds the parts (driver, camera, optimizer
worker, telemetry, the control and frame loops) and runs them in three steps, each a module of
its own: the start-up in order (:mod:`amsipd.runtime.startup`), READY to systemd once every
kernel of every process is loaded and the first control cycle ran, the supervision from the main
thread (:mod:`amsipd.runtime.supervision`: signals, reloads, the health of every part, progress
and the stats line), and the shutdown (:mod:`amsipd.runtime.shutdown`), every wait bounded.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from functools import cached_property
from pathlib import Path

import numpy as np

import hal
from hal import ArmDriver, CameraDriver, HalError

from ..core.checks import path_problems
from ..core.index import evaluate
from ..core.jit import CACHE_DIR, COLD_AT_IMPORT
from ..core.world import load_world
from ..errors import AmsipError, ConfigError
from ..preview.control import PreviewController
from ..preview.pipeline import start_configuration
from ..schema.daemon import DaemonConfig
from . import shutdown, startup
from .frame_loop import FrameRecords
from .payloads import frame_payloads
from .realtime import apply_process_settings, freeze_garbage_collector, sched_fifo
from .reload import Reloader, live_config
from .sdnotify import Notifier
from .supervision import Supervisor
from .timing import CycleStats

log = logging.getLogger("amsipd")

FIRST_CYCLE_S = 5.0  # how long the control loop may take to its first command after go (s)


def driver_problems(cfg: DaemonConfig, config_file: Path) -> list[str]:
    """What the drivers themselves say of their sections, for ``amsipd check-config``: the arm
    driver and the camera are looked up by entry point and constructed (their constructors
    check their config; nothing is opened or started), the arm driver is told the control rate
    (:class:`hal.Clocked`), the camera's calibration file is read. One line each, naming the
    file and the section."""
    from ..perception.calibration import Calibration

    problems = []
    arm = load_world(cfg.scene).arm
    try:
        hal.arm_driver(cfg.driver.name, arm, cfg.driver.config, rate_hz=cfg.loop.control_rate_hz,
                       source=f"{config_file}: driver.config")
    except (HalError, AmsipError) as e:
        problems.append(str(e) if isinstance(e, HalError) else f"{config_file}: driver.config: {e}")
    try:
        hal.camera_driver(cfg.camera.name, {"scene": cfg.scene, **cfg.camera.config},
                          source=f"{config_file}: camera.config")
    except (HalError, AmsipError) as e:
        problems.append(str(e) if isinstance(e, HalError) else f"{config_file}: camera.config: {e}")
    if cfg.camera.calibration is not None:
        calib = Path(cfg.camera.calibration)
        try:
            Calibration.load(calib if calib.is_absolute() else Path(config_file).parent / calib)
        except AmsipError as e:
            problems.append(f"{config_file}: camera.calibration: {e}")
    return problems


class LiveConfig:
    """The daemon's configuration as the loops read it (``.cfg``): a reload replaces it."""

    def __init__(self, cfg: DaemonConfig):
        self.cfg = cfg


class Service:
    """One daemon run. ``telemetry_factory(cfg, effective_config)`` opens the telemetry (None:
    no telemetry); ``keep_records`` keeps per-frame records for a report (:attr:`records`)."""

    def __init__(self, cfg: DaemonConfig, config_file: Path, sets: list[str],
                 duration_s: float | None = None, notifier: Notifier | None = None,
                 telemetry_factory=None, keep_records: bool = False, progress: bool = False,
                 keep_samples_s: float = 600.0, install_signals: bool = True,
                 mcap_path: str | None = None, idle: bool = False,
                 exit_after_job: bool = False, job_recorder=None):
        self.live = LiveConfig(cfg)
        self.config_file, self.sets = Path(config_file), list(sets)
        self.duration_s = duration_s
        self.notify = notifier or Notifier()
        self.telemetry_factory = telemetry_factory
        self.progress, self.install_signals = progress, install_signals
        self.supervisor = Supervisor(self)
        self.world = load_world(cfg.scene)
        problems = path_problems(self.world, str(cfg.scene))
        if problems:
            raise ConfigError(problems)
        self.arm = self.world.arm
        # the control side's statistics replace this once it is built (in its shared memory)
        self.control_stats = CycleStats(int(cfg.loop.control_rate_hz * keep_samples_s))
        self.frame_stats = CycleStats(int(cfg.loop.frame_rate_hz * keep_samples_s))
        self.records = FrameRecords() if keep_records else None
        # the parts, as start-up builds them (None: not built)
        self.control = None  # a ControlWorker (amsipd.runtime.control_worker)
        self.results = None  # the optimizer's ResultBoard
        self.camera: CameraDriver | None = None
        self.perception = None
        self.cam_thread = None
        self.worker = None
        self.telemetry = None
        self.stage = None
        self.mcap_path = mcap_path  # the run's MCAP file (amsipd run --out DIR: DIR/run.mcap)
        self.viewing = None
        self.viewer_child = None  # spawned ahead, until the viewing stage has it
        self.frames = None
        # jobs (amsipd.runtime.jobs): start idle (--idle) or with the scene's path as the first
        # job; --exit-after-job stops the service when the first job ends; job_recorder(entry)
        # gives a job's records (--out)
        self.idle, self.exit_after_job, self.job_recorder = idle, exit_after_job, job_recorder
        self.jobs = None
        self.job_wire = None
        self.t_ready: float | None = None
        self.reloader = Reloader(self.config_file, self.sets, lambda: self.cfg, self.apply_live,
                                 self.notify, self.summary_line)
        self.threads: dict[str, threading.Thread] = {}
        # threads still running after the stop (a camera thread inside a device read that does
        # not return): the process must then leave without Python's finalization, which would
        # free the device under the read (the CLI does, after the report)
        self.left_behind: list[str] = []
        self._payloads_lock = threading.Lock()
        self._payloads_last: tuple | None = None

    # ------------------------------------------------------------------ state

    @property
    def cfg(self) -> DaemonConfig:
        return self.live.cfg

    @cfg.setter
    def cfg(self, value: DaemonConfig) -> None:
        self.live.cfg = value

    @property
    def stop_event(self) -> threading.Event:
        return self.supervisor.stop_event

    @property
    def reload_flag(self) -> threading.Event:
        """Set (SIGHUP): the supervisor starts a reload at its next wake-up."""
        return self.supervisor.reload_flag

    @property
    def fault(self) -> str | None:
        """The first fault's line (None: none)."""
        return self.supervisor.fault

    @property
    def fault_t(self) -> float | None:
        """Monotonic time the first fault was detected (s)."""
        return self.supervisor.fault_t

    @property
    def exit_code(self) -> int:
        return self.supervisor.exit_code

    def fail(self, code: int, message: str, detected_s: float | None = None) -> None:
        self.supervisor.fail(code, message, detected_s)

    def request_stop(self, reason: str) -> None:
        self.supervisor.request_stop(reason)

    @property
    def driver(self) -> ArmDriver | None:
        """The arm driver where it lives in the daemon (the control thread's), else None."""
        return None if self.control is None else self.control.driver

    @property
    def gil_stats(self) -> CycleStats | None:
        """The bench's GIL probe (GIL_PROBE_ENV), where the control side has one."""
        return None if self.control is None else self.control.gil_stats

    @property
    def latency_stats(self) -> CycleStats | None:
        """The bench's result-to-command latency (TARGET_LATENCY_ENV), where recorded."""
        return None if self.control is None else self.control.latency_stats

    @cached_property
    def q_start(self) -> np.ndarray:
        """The arm's start shape (rad, read-only): the simulated driver's initial configuration,
        the control side's, the run log's warm-up; once per run (a quick global exploration
        and the path followed from its best shapes, 0.1 s)."""
        q = start_configuration(self.world, 0)
        q.setflags(write=False)
        return q

    def controller(self) -> PreviewController:
        """The control law around the newest workpiece."""
        ctl = PreviewController(self.arm, self.world.scene,
                                self.cfg.control or self.world.config.scene.control)
        wp = self.frames.workpiece if self.frames is not None else \
            self.perception.workpiece if self.perception is not None else None
        if wp is not None:
            ctl.use_workpiece(wp)
        return ctl

    # ------------------------------------------------------------------ run

    def run(self) -> int:
        cfg = self.cfg
        self._install_signals()
        apply_process_settings(cfg.realtime)
        if COLD_AT_IMPORT:  # say why READY takes a while, once, before the long silence
            log.info("numba cache %s is empty: compiling the kernels before READY (a minute or "
                     "so; `amsipd warm-up --config FILE` builds it ahead)", CACHE_DIR)
        try:
            code = startup.start_parts(self)
            if code is not None or self.stop_event.is_set():
                return self.exit_code if code is None else code
            startup.build_loops(self)
            startup.warm_up(self)
            self.jobs.start(None if self.idle else self.world.scene.path)
            if cfg.realtime.gc_freeze:
                freeze_garbage_collector()
            self.control.go()
            if not self.supervisor.wait_first_cycle(FIRST_CYCLE_S):
                return self.exit_code
            self.t_ready = time.monotonic()
            self.notify.ready(f"running {cfg.robot_id} on {cfg.driver.name}")
            log.info("ready: %s, driver %s active, control %g Hz in a %s, frames %g Hz, optimizer "
                     "in a %s", cfg.robot_id, cfg.driver.name, cfg.loop.control_rate_hz,
                     cfg.loop.control_isolation, cfg.loop.frame_rate_hz, cfg.optimizer.isolation)
            self._start_threads()
            self.supervisor.supervise(self.t_ready, self.duration_s, self.progress)
            return self.exit_code
        finally:
            if self.control is not None:  # the arm first: zero velocity at the control loop's next
                self.control.request_stop()  # cycle, before the jobs' records and the wire close
            if self.job_wire is not None:
                self.job_wire.close()
            if self.jobs is not None:
                self.jobs.finish(self.exit_code, self.fault, "stopped")
            self.left_behind = shutdown.stop_everything(self)

    def _start_threads(self) -> None:
        """The camera, telemetry, viewing and frame threads."""
        stop = self.stop_event
        # the camera thread stays under the normal scheduler: OpenCV's worker threads inherit its
        # policy, and at SCHED_FIFO they would take the CPUs from the threads of normal priority
        # that hold the interpreter lock the loops wait for
        self._start_thread("camera", lambda: self.cam_thread.run(stop))
        if self.stage is not None:
            self._start_thread("telemetry", lambda: self._below_loops("telemetry", 3, self.stage.run))
        if self.viewing is not None:
            self._start_thread("viewing", lambda: self.viewing.run(stop))
        self._start_thread("frames", lambda: self.frames.run(stop))

    def _below_loops(self, which: str, below: int, run) -> None:
        """A thread that takes the GIL for its Python work at SCHED_FIFO below the loops, so that
        no ordinary process preempts it while it holds the GIL the control thread waits for."""
        sched_fifo(self.cfg.realtime, which, below=below)
        run(self.stop_event)

    def _start_thread(self, name: str, target) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        self.threads[name] = t
        t.start()

    def driver_summary(self) -> dict:
        """The driver's own figures for summary.json (:class:`hal.Summarized`: a simulator's
        physics), asked after its shutdown; {} for a driver without them."""
        return {} if self.control is None else self.control.driver_summary()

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
            self.control.set_controller(self.controller())  # the next control cycle uses it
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

    def payloads(self, view) -> dict[str, dict]:
        """The frame's payloads, built once for the telemetry and the viewing stage (whichever
        asks first builds them; the other, in its own thread, takes them: the stamps copy)."""
        with self._payloads_lock:
            last = self._payloads_last
            if last is not None and last[0] is view:
                return last[1]
            loop = self.cfg.loop
            path = view.path if view.path is not None else self.world.scene.path  # a job's
            out = frame_payloads(view, self.arm, path, self.frame_stats,
                                 self.control_stats, loop.frame_rate_hz, loop.control_rate_hz)
            self._payloads_last = (view, out)
            return out
