"""``amsipd run``: the service's composition. It builds the parts (driver, camera, optimizer
worker, telemetry, the control and frame loops), starts them in order, tells systemd READY=1 once
every kernel of every process is loaded and the first control cycle ran, then supervises from the
main thread: signals, reloads, the health of every part, progress and the stats line.

The supervisor's one rule: each part shows that it is alive (a heartbeat, or a child process that
answers); one that dies, raises or stalls past its bound (``supervisor:``) is named in a log line,
the arm gets its zero command within one control cycle (the control thread's next cycle; the main
thread's own stop if the control thread is the part that stalled), and the daemon exits with the
part's code (:class:`Exit`) in bounded time. No wait anywhere without a timeout.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from functools import cached_property
from pathlib import Path

import numpy as np

from hal import ArmDriver, CameraDriver, Clocked, HalError, Lifecycle, Placeable, Summarized, load_driver

from ..core.checks import path_problems
from ..core.index import clearance, evaluate
from ..core.jit import CACHE_DIR, COLD_AT_IMPORT
from ..core.kinematics import hand
from ..core.world import load_world
from ..errors import AmsipError, ConfigError
from ..preview.control import PreviewController, desired
from ..preview.pipeline import frame_targets, start_configuration
from ..schema.daemon import DaemonConfig
from .camera import CameraThread
from .control_loop import ControlLoop
from .control_process import GIL_PROBE_ENV, ControlProcess
from .exits import Exit
from .frame_loop import FrameLoop, FrameRecords
from .payloads import frame_payloads, pose_state
from .perception import Perception
from .realtime import apply_process_settings, freeze_garbage_collector, sched_fifo
from .reload import Reloader, live_config
from .sdnotify import Notifier
from .telemetry import TelemetryStage
from .viewing import ViewerChild, ViewingStage
from .timing import CycleStats, Metronome
from .worker import make_worker

log = logging.getLogger("amsipd")

SUPERVISE_S = 0.02  # the main thread's period: signals, health, progress (s)
JOIN_S = 0.3  # how long the loop threads may take, together, to end after a stop (s)
SHUTDOWN_S = 0.5  # how long each part's shutdown may take (s); the optimizer's is bounded itself
KILL_WAIT_S = 1.0  # how long a SIGKILLed optimizer process may take to go (s)
VIEWING_STOP_S = 1.5  # how long the viewer process may take to finish its MCAP file (s)
CONTROL_STOP_S = 3.0  # the control process's driver shutdown (1.5 s), then SIGKILL and its wait
FIRST_CYCLE_S = 5.0


def warm_kernels(cfg: DaemonConfig) -> float:
    """Load (and on an empty cache compile) every kernel the daemon's processes call for ``cfg``:
    the control step, the path, the index, the hand, the frame optimizer's and the shared-memory
    slots', the band codes and distances of the object map and the viewer. Returns the seconds
    it took. A set-up step can run it (``amsipd warm-up``) so that the first start does not
    compile before READY."""
    from ..core import bands
    from ..preview.pipeline import FrameOptimizer
    from . import shm
    from .worker import warm_up

    t0 = time.perf_counter()
    world = load_world(cfg.scene)
    arm, path = world.arm, world.scene.path
    q = start_configuration(world, 0)
    q.setflags(write=False)  # the driver's samples are read-only arrays
    ctl = PreviewController(arm, world.scene, cfg.control or world.config.scene.control)
    ctl.command(q, *desired(arm, path, np.zeros(2), 0.01), q, 0.01)
    path.position(np.zeros(2))
    evaluate(arm, world.scene, q)
    clearance(arm, world.scene, q)
    hand(arm, q)
    pose_state(arm, path, q, 0.0)  # the telemetry's TCP orientation and its error
    warm_up(FrameOptimizer(world, cfg.optimizer.ga))
    bands.warm()  # the object map's grid, the viewer process's points
    slots = shm.Slots({"x": shm.record_dtype(("v", "f8", (4,)))})
    region = shm.SharedRegion(slots.size)
    slot = slots.slot(region, "x")
    slot.write(np.zeros(1, slot.dtype))
    slot.read()
    del slot
    region.close()
    return time.perf_counter() - t0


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
        driver = load_driver(cfg.driver.name, ArmDriver)(arm, dict(cfg.driver.config))
        if isinstance(driver, Clocked):
            driver.set_control_rate(cfg.loop.control_rate_hz)
    except (HalError, AmsipError) as e:
        problems.append(f"{config_file}: driver.config: {e}")
    try:
        load_driver(cfg.camera.name, CameraDriver)({"scene": cfg.scene, **cfg.camera.config})
    except (HalError, AmsipError) as e:
        problems.append(f"{config_file}: camera.config: {e}")
    if cfg.camera.calibration is not None:
        calib = Path(cfg.camera.calibration)
        try:
            Calibration.load(calib if calib.is_absolute() else Path(config_file).parent / calib)
        except AmsipError as e:
            problems.append(f"{config_file}: camera.calibration: {e}")
    return problems


def bounded(what: str, fn, timeout_s: float) -> None:
    """Run ``fn`` in a thread of its own and wait at most ``timeout_s``: a part that hangs in its
    shutdown is logged and left behind (a daemon thread), never waited for."""
    def run():
        try:
            fn()
        except Exception as e:  # logged, never raised: the other parts still get shut down
            log.error("%s: %s: %s", what, type(e).__name__, e)

    t = threading.Thread(target=run, name=what, daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        log.error("%s did not finish within %.1f s: left behind", what, timeout_s)


class Service:
    """One daemon run. ``telemetry_factory(cfg, effective_config)`` opens the telemetry (None:
    no telemetry); ``keep_records`` keeps per-frame records for a report (:attr:`records`)."""

    def __init__(self, cfg: DaemonConfig, config_file: Path, sets: list[str],
                 duration_s: float | None = None, notifier: Notifier | None = None,
                 telemetry_factory=None, keep_records: bool = False, progress: bool = False,
                 keep_samples_s: float = 600.0, install_signals: bool = True,
                 mcap_path: str | None = None):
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
        problems = path_problems(self.world, str(cfg.scene))
        if problems:
            raise ConfigError(problems)
        self.arm = self.world.arm
        self.control_stats = CycleStats(int(cfg.loop.control_rate_hz * keep_samples_s))
        self.frame_stats = CycleStats(int(cfg.loop.frame_rate_hz * keep_samples_s))
        self.gil_stats: CycleStats | None = None  # the bench's GIL probe (GIL_PROBE_ENV)
        self.records = FrameRecords() if keep_records else None
        self.driver: ArmDriver | None = None
        self.camera: CameraDriver | None = None
        self.perception: Perception | None = None
        self.cam_thread: CameraThread | None = None
        self.worker = None
        self.telemetry = None
        self.stage: TelemetryStage | None = None
        self.mcap_path = mcap_path  # the run's MCAP file (amsipd run --out DIR: DIR/run.mcap)
        self.viewing: ViewingStage | None = None
        self._viewer_child: ViewerChild | None = None  # spawned ahead, until the stage has it
        self.control: ControlLoop | None = None
        self.frames: FrameLoop | None = None
        self.t_ready: float | None = None
        self.reloader = Reloader(self.config_file, self.sets, lambda: self.cfg, self.apply_live,
                                 self.notify, self.summary_line)
        self._threads: dict[str, threading.Thread] = {}
        # threads still running after the stop (a camera thread inside a device read that does
        # not return): the process must then leave without Python's finalization, which would
        # free the device under the read (the CLI does, after the report)
        self.left_behind: list[str] = []
        self._payloads_lock = threading.Lock()
        self._payloads_last: tuple | None = None

    # ------------------------------------------------------------------ faults and stops

    def fail(self, code: int, message: str, detected_s: float | None = None) -> None:
        """Record the first fault (its message, exit code and monotonic time: ``detected_s``
        where another process detected it) and ask every part to stop: the control loop
        commands zero velocity at its next cycle."""
        first = self.fault is None
        if first:
            self.fault_t = time.monotonic() if detected_s is None else detected_s
            self.fault, self.exit_code = message, Exit(code)
            # the control process takes the stop from the thread that judged the fault, before
            # the line is written and the main thread wakes (it runs under the normal scheduler:
            # both cost up to a cycle, seen as 15-17 ms from detection to zero at 100 Hz)
            if self.control_in_process and self.control is not None:
                self.control.request_stop()
        self.stop_event.set()
        if first:
            log.error("%s (detected at monotonic %.6f s)", message, self.fault_t)

    @cached_property
    def q_start(self) -> np.ndarray:
        """The arm's start shape (rad, read-only): the simulated driver's initial configuration,
        the control process's, the run log's warm-up; once per run (a quick global exploration
        and the path followed from its best shapes, 0.1 s)."""
        q = start_configuration(self.world, 0)
        q.setflags(write=False)
        return q

    @property
    def control_in_process(self) -> bool:
        """``loop.control_isolation: process``: the control loop and the driver in a child."""
        return self.cfg.loop.control_isolation == "process"

    def request_stop(self, reason: str) -> None:
        """A clean stop (SIGTERM, SIGINT): the same path as a fault, with exit code 0."""
        log.info("%s: stopping", reason)
        self.stop_event.set()

    # ------------------------------------------------------------------ start-up

    def controller(self) -> PreviewController:
        """The control law around the newest workpiece."""
        ctl = PreviewController(self.arm, self.world.scene,
                                self.cfg.control or self.world.config.scene.control)
        wp = self.frames.workpiece if self.frames is not None else \
            self.perception.workpiece if self.perception is not None else None
        if wp is not None:
            ctl.use_workpiece(wp)
        return ctl

    def _start_driver(self) -> None:
        cls = load_driver(self.cfg.driver.name, ArmDriver)
        self.driver = cls(self.arm, dict(self.cfg.driver.config))
        if isinstance(self.driver, Clocked):
            self.driver.set_control_rate(self.cfg.loop.control_rate_hz)
        if isinstance(self.driver, Placeable) and "initial_q_rad" not in self.cfg.driver.config:
            self.driver.set_initial(self.q_start.copy())
        self.driver.configure()
        self.driver.activate()

    def _spawn_control_process(self) -> int | None:
        """The control process, spawned: it loads its kernels while the daemon starts the camera
        and the optimizer (:meth:`_wait_control_process`); an exit code if it did not start."""
        cfg = self.cfg
        self.control = ControlProcess(cfg, self.world, self.controller(), self.q_start,
                                      self.control_stats.late.shape[0], str(self.config_file))
        self.control_stats = self.control.stats
        self.gil_stats = self.control.gil_stats
        return self._control_start_step(self.control.spawn)

    def _wait_control_process(self) -> int | None:
        """Until the control process has configured and activated the driver and armed; an exit
        code if it did not."""
        return self._control_start_step(
            lambda: self.control.wait_armed(self.stop_event, self.cfg.supervisor.start_timeout_s))

    @staticmethod
    def _control_start_step(step) -> int | None:
        try:
            step()
        except AmsipError as e:
            code = getattr(e, "code", Exit.LOOP)
            if code != Exit.OK:
                log.error("%s", e)
            return code
        return None

    def _start_camera(self) -> None:
        cam = self.cfg.camera
        self.perception = Perception(self.world.scene, cam, self.config_file.parent)
        cls = load_driver(cam.name, CameraDriver)
        self.camera = cls({"scene": self.cfg.scene, **cam.config})
        self.camera.start()

    def _start_parts(self) -> int | None:
        """Driver, camera, optimizer, telemetry in that order; an exit code if one failed. The
        control and optimizer processes load their kernels side by side (each a second or two
        of imports and numba's cache): spawned first, waited for after the camera started."""
        cfg = self.cfg
        t = cfg.telemetry
        if t.foxglove.enabled or self.mcap_path or t.mcap.path:
            try:  # its imports beside the control and optimizer processes' (ViewingStage below)
                self._viewer_child = ViewerChild()
            except OSError as e:
                log.error("viewing did not start: the viewer process: %s", e)
                return Exit.CONFIG
        if self.control_in_process:
            code = self._spawn_control_process()
            if code is not None:
                return code
        else:
            try:
                self._start_driver()
            except (HalError, AmsipError) as e:
                log.error("driver %s did not start: %s", cfg.driver.name, e)
                return Exit.DRIVER_START
        try:
            self._start_camera()
        except (HalError, AmsipError) as e:
            log.error("camera %s did not start: %s", cfg.camera.name, e)
            return Exit.CAMERA
        try:
            self.worker = make_worker(cfg.optimizer.isolation, self.world, cfg.scene,
                                      cfg.optimizer.ga, self.perception.workpiece,
                                      stall_s=cfg.supervisor.optimizer_s)
            self.worker.spawn()
        except AmsipError as e:
            log.error("%s", e)
            return Exit.OPTIMIZER
        if self.control_in_process:  # the driver armed before the optimizer is waited for
            code = self._wait_control_process()
            if code is not None:
                return code
        try:
            self.worker.wait_ready(self.stop_event, cfg.supervisor.start_timeout_s)
        except AmsipError as e:
            if self.stop_event.is_set():
                return Exit.OK  # a stop came during the start-up
            log.error("%s", e)
            return Exit.OPTIMIZER
        if cfg.telemetry.enabled and self.telemetry_factory is not None:
            try:
                self.telemetry = self.telemetry_factory(cfg, self.effective_config())
            except AmsipError as e:
                log.error("telemetry did not start: %s", e)
                return Exit.CONFIG
        if t.foxglove.enabled or t.ros2.enabled or self.mcap_path or t.mcap.path:
            try:  # the child is the stage's once it is built (until then ours to end)
                self.viewing = ViewingStage(cfg, self.arm, self.world.scene, self._payloads,
                                            session=getattr(self.telemetry, "session", None),
                                            zid=getattr(self.telemetry, "zid", "0"),
                                            mcap_path=self.mcap_path, child=self._viewer_child)
                self._viewer_child = None
            except ConfigError as e:
                for line in e.problems:
                    log.error("viewing did not start: %s", line)
                return Exit.CONFIG
            except Exception as e:  # AmsipError, or the SDK's own: the arm has not moved yet
                log.error("viewing did not start: %s", e)
                return Exit.CONFIG
            port = self.viewing.port
            parts = [f"Foxglove on ws://{t.foxglove.listen.rsplit(':', 1)[0]}:{port}" if port else "",
                     f"MCAP to {self.mcap_path or t.mcap.path}" if (self.mcap_path or t.mcap.path) else "",
                     f"ROS 2 (domain {t.ros2.domain_id})" if t.ros2.enabled else ""]
            log.info("viewing: %s", ", ".join(p for p in parts if p))
        return None

    def _build_loops(self) -> None:
        cfg = self.cfg
        if self.control_in_process:  # started first (it armed the driver): the camera's workpiece now
            self.control.use_workpiece(self.perception.workpiece)
        else:
            self.control = ControlLoop(self.driver, cfg.driver.name, self.world.scene.path,
                                       self.controller(), cfg.loop, cfg.realtime, cfg.tracking,
                                       self.worker.latest, self.notify, self.control_stats,
                                       self.fail, self.stop_event)
        self.cam_thread = CameraThread(self.camera, self.perception, self.arm,
                                       self.world.scene.path, cfg.loop.frame_rate_hz,
                                       cfg.supervisor.camera_s, cfg.camera.lookahead_s,
                                       lambda: self.control.sample)
        if self.telemetry is not None:
            self.stage = TelemetryStage(self._payloads, [self.telemetry], cfg.supervisor.telemetry_s)
        preview_s = self.world.scene.preview_s
        self.frames = FrameLoop(lambda: self.cfg, self.arm, self.world.scene, self.cam_thread,
                                self.worker, self.control, self.frame_stats, self.stage,
                                self.records, lambda: self.fault, lambda: self.control.lifecycle,
                                lambda t, path: frame_targets(path, t, preview_s, self.arm),
                                viewing=self.viewing, fail=self.fail,
                                poll_optimizer=self.control_in_process)

    def _payloads(self, view) -> dict[str, dict]:
        """The frame's payloads, built once for the telemetry and the viewing stage (whichever
        asks first builds them; the other, in its own thread, takes them: the stamps copy)."""
        with self._payloads_lock:
            last = self._payloads_last
            if last is not None and last[0] is view:
                return last[1]
            loop = self.cfg.loop
            out = frame_payloads(view, self.arm, self.world.scene.path, self.frame_stats,
                                 self.control_stats, loop.frame_rate_hz, loop.control_rate_hz)
            self._payloads_last = (view, out)
            return out

    def _warm_up(self) -> None:
        """Call every compiled kernel the loops use once before they start: the first call of a
        kernel with an array type loads it from numba's cache (or compiles it, holding the GIL
        for a second or more on a cold cache), which must not land in a timed cycle. The control
        law, the path, the index, the telemetry's hand and the process worker's slot reads; the
        optimizer warms up its own (in its own process) before it reports ready.
        tests/daemon/test_daemon.py checks that no kernel signature is first compiled later."""
        q = self.control.armed_q() if self.control_in_process else self.driver.read().q_rad
        path = self.world.scene.path
        ctl = self.control.controller  # around the perception's first workpiece (an object map)
        ctl.command(q, *desired(self.arm, path, np.zeros(2), 0.01), q, 0.01)
        path.position(np.zeros(2))
        evaluate(self.arm, self.world.scene, q)
        evaluate(self.arm, ctl.scene, q)
        clearance(self.arm, ctl.scene, q)  # the frame loop's never-seen check
        hand(self.arm, q)
        pose_state(self.arm, path, q, 0.0)
        if self.viewing is not None:
            self.viewing.warm(q)
        self.worker.latest()  # a process worker's seqlock read kernel
        if self.control_in_process:
            self.control.sample  # the arm slot's read  # noqa: B018

    # ------------------------------------------------------------------ run

    def run(self) -> int:
        cfg = self.cfg
        self._install_signals()
        apply_process_settings(cfg.realtime)
        if COLD_AT_IMPORT:  # say why READY takes a while, once, before the long silence
            log.info("numba cache %s is empty: compiling the kernels before READY (about 25 s on "
                     "2 cores; `amsipd warm-up --config FILE` builds it ahead)", CACHE_DIR)
        try:
            code = self._start_parts()
            if code is not None or self.stop_event.is_set():
                return self.exit_code if code is None else code
            self._build_loops()
            self._warm_up()
            if cfg.realtime.gc_freeze:
                freeze_garbage_collector()
            if self.control_in_process:
                self.control.go()
            else:
                self._start_thread("control", self.control.run)
                if os.environ.get(GIL_PROBE_ENV):
                    self.gil_stats = CycleStats(int(1000 * 600))
                    self._start_thread("gil-probe", self._gil_probe)
            if not self._wait_first_cycle(FIRST_CYCLE_S):
                return self.exit_code
            self.t_ready = time.monotonic()
            self.notify.ready(f"running {cfg.robot_id} on {cfg.driver.name}")
            log.info("ready: %s, driver %s active, control %g Hz in a %s, frames %g Hz, optimizer "
                     "in a %s", cfg.robot_id, cfg.driver.name, cfg.loop.control_rate_hz,
                     cfg.loop.control_isolation, cfg.loop.frame_rate_hz, cfg.optimizer.isolation)
            # the camera thread stays under the normal scheduler: OpenCV's worker threads inherit
            # its policy, and with it at SCHED_FIFO bench_camera's control p99 rose from 0.9-1.1 ms
            # to 1.7-2.5 ms (our reading: they take the CPUs from GIL holders of normal priority)
            self._start_thread("camera", lambda: self.cam_thread.run(self.stop_event))
            if self.stage is not None:
                self._start_thread("telemetry", lambda: self._below_loops("telemetry", 3, self.stage.run))
            if self.viewing is not None:
                self._start_thread("viewing", lambda: self.viewing.run(self.stop_event))
            self._start_thread("frames", lambda: self.frames.run(self.stop_event))
            self._supervise()
            return self.exit_code
        finally:
            self._stop_everything()

    def _gil_probe(self) -> None:
        """The bench's GIL probe beside the control thread (as the control process has one)."""
        from .realtime import tight_timer_slack

        sched_fifo(self.cfg.realtime, "GIL probe", below=1)
        tight_timer_slack()
        metro = Metronome(float(os.environ.get(GIL_PROBE_ENV) or 1000.0), self.gil_stats)
        while not self.stop_event.is_set():
            metro.wait(self.stop_event)

    def _below_loops(self, which: str, below: int, run) -> None:
        """A thread that takes the GIL for its Python work at SCHED_FIFO below the loops, so that
        no ordinary process preempts it while it holds the GIL the control thread waits for."""
        sched_fifo(self.cfg.realtime, which, below=below)
        run(self.stop_event)

    def _start_thread(self, name: str, target) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads[name] = t
        t.start()

    def _wait_first_cycle(self, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        while not self.control.first_cycle.is_set():
            if self.stop_event.is_set():
                return False
            if self.control_in_process:  # it may fault (its driver) or die before its first cycle
                failed = self.control.failure()
                why = None if failed is not None else self.control.health(time.monotonic(), timeout_s)
                if failed is not None or why is not None:
                    self.fail(*failed) if failed is not None else \
                        self.fail(Exit.LOOP, f"control loop failed: {why}; stopping the arm")
                    return False
            if time.monotonic() > t_end:
                self.fail(Exit.LOOP, f"the control loop did not complete a cycle in {timeout_s:g} s")
                return False
            self.stop_event.wait(SUPERVISE_S)
        return True

    def _supervise(self) -> None:
        """The main thread until a stop: signals (handled between these waits), reloads, the
        parts' health, the progress and stats lines, and --duration (counted from READY)."""
        next_stats = self.t_ready + self.cfg.loop.stats_interval_s
        next_progress = self.t_ready
        last_ping = 0.0
        while not self.stop_event.wait(SUPERVISE_S):
            now = time.monotonic()
            self._check_health(now)
            wd = self.notify.watchdog_s
            if wd and self.control_in_process and now - last_ping >= wd / 2 and \
                    self.control.healthy(now, self.cfg.supervisor.control_s):
                self.notify.watchdog()  # only while the control process cycles
                last_ping = now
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
            if self.duration_s is not None and now - self.t_ready >= self.duration_s:
                break
        if self.progress:
            sys.stderr.write("\n")

    def _check_health(self, now: float) -> None:
        """The supervisor's rule: the first part that is dead, failed or stalled past its bound
        stops the arm and names itself."""
        sup = self.cfg.supervisor
        if self.control_in_process:
            failed = self.control.failure()
            if failed is not None:  # the control process's own line, with its detection time
                self.fail(*failed)
                return
            by_signal = self.control.stopped_by_signal()
            if by_signal:
                self.request_stop(by_signal)
                return
        parts = [("optimizer", lambda: self.worker.health(now), Exit.OPTIMIZER),
                 ("camera", lambda: self.cam_thread.health(now), Exit.CAMERA),
                 ("frame loop", lambda: self.frames.health(now, sup.frames_s), Exit.LOOP),
                 ("control loop", lambda: self.control.health(now, sup.control_s), Exit.LOOP)]
        if self.stage is not None:
            parts.append(("telemetry", lambda: self.stage.health(now), Exit.LOOP))
        for name, health, code in parts:
            why = health()
            if why is not None:
                # detected at ``now``, the time the part was judged at: the control process's
                # health() has already told it to stop, and its zero may come before this line
                self.fail(code, f"{name} failed: {why}; stopping the arm", detected_s=now)
                if name == "control loop" and not self.control_in_process:  # it cannot stop the arm itself
                    threading.Thread(target=self._emergency_stop, name="stop", daemon=True).start()
                return

    def _emergency_stop(self) -> None:
        try:
            self.driver.stop()
            log.error("the arm was stopped from the main thread (the control loop stalled)")
        except HalError as e:
            log.error("driver %s: emergency stop failed: %s", self.cfg.driver.name, e)

    # ------------------------------------------------------------------ stop

    def _stop_everything(self) -> None:
        """End the loops (the control thread's last act is the zero command), then shut every
        part down, each step bounded in time. Should the control thread not have stopped the arm
        (it died or hangs), the arm is stopped from here, with an error line."""
        self.stop_event.set()
        self.notify.stopping()
        if self.stage is not None:
            self.stage.wake()
        if self.viewing is not None:
            self.viewing.wake()
        if self.control_in_process and self.control is not None:
            self.control.request_stop()  # zero velocity at the control process's next cycle
        if self.camera is not None:  # a grab() that hangs returns once the camera is stopped
            bounded("camera stop", self.camera.stop, SHUTDOWN_S)
        t_end = time.monotonic() + JOIN_S
        for t in self._threads.values():
            t.join(max(0.0, t_end - time.monotonic()))
        log.debug("stop: threads joined %.3f s after the stop", time.monotonic() - t_end + JOIN_S)
        self.left_behind = [name for name, t in self._threads.items() if t.is_alive()]
        if "camera" in self.left_behind and self.camera is not None and self.camera.grabbing:
            log.error("camera %s: its thread is still inside grab() after the stop; the device is "
                      "released by that thread when the read returns, never under it",
                      self.cfg.camera.name)
        if self.control_in_process and self.control is not None:
            if self.control.first_cycle.is_set() and not self.control.wait_stopped(JOIN_S):
                log.error("the control process did not report the arm stopped within %.1f s",
                          JOIN_S)
            t = time.monotonic()
            bounded("control process shutdown", self.control.stop, CONTROL_STOP_S)
            log.debug("stop: control process shut down in %.3f s", time.monotonic() - t)
        if self.driver is not None and (self.control is None or self.control.stopped_at is None):
            if self.control is not None and self.control.first_cycle.is_set():
                log.error("the control thread did not stop the arm: stopping it from the main thread")
            try:
                self.driver.stop()
            except HalError as e:
                log.error("driver %s: stop failed: %s", self.cfg.driver.name, e)
        if self.driver is not None:
            bounded("driver shutdown", self._shutdown_driver, SHUTDOWN_S)
        # the optimizer process gets SHUTDOWN_S to leave, then SIGKILL and up to KILL_WAIT_S to go:
        # waiting less would log it "left behind" while it is being killed. The viewing before the
        # telemetry: its ROS 2 node lives on the telemetry's session; its viewer process finishes
        # run.mcap (VIEWING_STOP_S; past it, the process finishes it alone when our socket closes)
        for name, part, how, limit_s in (("optimizer", self.worker, "stop", SHUTDOWN_S + KILL_WAIT_S + 0.2),
                                         ("viewer process", self._viewer_child, "close", 2.5),
                                         ("viewing", self.viewing, "close", VIEWING_STOP_S),
                                         ("telemetry", self.telemetry, "close", SHUTDOWN_S)):
            if part is not None:
                t = time.monotonic()
                bounded(f"{name} shutdown", getattr(part, how), limit_s)
                log.debug("stop: %s shut down in %.3f s", name, time.monotonic() - t)
        log.info("stopped: %s", self.summary_line())
        self.notify.close()

    def driver_summary(self) -> dict:
        """The driver's own figures for summary.json (:class:`hal.Summarized`: a simulator's
        physics), asked after its shutdown: from the control process, or from the driver here;
        {} for a driver without them."""
        if self.control_in_process:
            return self.control.driver_summary() if self.control is not None else {}
        if isinstance(self.driver, Summarized):
            try:
                return dict(self.driver.summary())
            except Exception as e:  # noqa: BLE001 - the report goes on without them
                log.error("driver %s: its summary failed: %s", self.cfg.driver.name, e)
        return {}

    def _shutdown_driver(self) -> None:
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
