"""``amsipd run``: the service. One master clock at the frame rate (33 Hz, the camera's video rate)
on absolute deadlines: each frame, perception -> one GA generation for the imaginary arm at t*
(optimizer worker) -> telemetry; the control thread runs at its own rate (e.g. 100 or 500 Hz)
and commands the arm through the HAL with the newest optimizer result.

Threads share latest-value snapshots (an attribute assignment is atomic). Failure rules: a stale
optimizer result holds the shape (hand tracking only); a stale or faulted arm state stops the arm;
an optimizer exception or a driver fault stops the arm and ends the daemon with a non-zero code;
SIGTERM/SIGINT command zero velocity within one control cycle, deactivate and shut down, exit 0.
"""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import ControlConfig
from .control import PreviewController
from .daemon_config import LIVE_FIELDS, DaemonConfig, load_daemon_config
from .errors import AmsipError, ConfigError
from .index import evaluate
from .kinematics import hand
from .model import load_world
from .sdnotify import Notifier
from .timing import CycleStats, Metronome, tight_timer_slack
from .worker import make_worker

log = logging.getLogger("amsipd")

EXIT_OK, EXIT_CONFIG, EXIT_DRIVER_START, EXIT_OPTIMIZER, EXIT_DRIVER_FAULT = 0, 2, 3, 4, 5
GC_GEN2_NEVER = 1_000_000_000  # generation-1 collections before a full one: in effect never


@dataclass(frozen=True)
class ArmSample:
    """What the control thread last saw and sent (a snapshot for the frame loop)."""

    t_mono: float
    t_path: float
    q: np.ndarray
    qdot: np.ndarray
    command: np.ndarray
    held: bool  # True: the optimizer result was stale, the shape was held


class Daemon:
    def __init__(self, cfg: DaemonConfig, config_file: Path, sets: list[str],
                 duration_s: float | None = None, notifier: Notifier | None = None,
                 telemetry_factory=None, out_dir: Path | None = None, progress: bool = False,
                 keep_samples_s: float = 600.0, install_signals: bool = True):
        self.cfg = cfg
        self.config_file, self.sets = config_file, sets
        self.duration_s = duration_s
        self.notify = notifier or Notifier()
        self.telemetry_factory = telemetry_factory
        self.out_dir = out_dir
        self.progress = progress
        self.stop_event = threading.Event()
        self.reload_flag = threading.Event()
        self.exit_code = EXIT_OK
        self.fault: str | None = None
        self.world = load_world(cfg.scene)
        self.arm = self.world.arm
        self.control_cfg: ControlConfig = cfg.control or self.world.config.scene.control
        self.controller = PreviewController(self.arm, self.world.scene, self.control_cfg)
        self.sample: ArmSample | None = None
        # the statistics keep the last keep_samples_s of cycles (preallocated ring buffers)
        self.control_stats = CycleStats(int(cfg.loop.control_rate_hz * keep_samples_s))
        self.frame_stats = CycleStats(int(cfg.loop.frame_rate_hz * keep_samples_s))
        self.first_cycle = threading.Event()
        # time per stage of the frame (s), in the lateness slot of a CycleStats ring buffer
        self.stage_stats = {k: CycleStats(8192) for k in ("perception", "optimizer_io", "telemetry")}
        self.driver = None
        self.camera = None
        self.worker = None
        self.telemetry = None
        self.t0 = 0.0
        self.records: list[tuple] = []
        self.install_signals = install_signals

    # ------------------------------------------------------------------ start-up

    def _start_driver(self) -> None:
        from hal import ArmDriver, CameraDriver, load_driver

        from .simulate import start_configuration

        cls = load_driver(self.cfg.driver.name, ArmDriver)
        self.driver = cls(self.arm, dict(self.cfg.driver.config))
        if hasattr(self.driver, "set_initial") and "initial_q_rad" not in self.cfg.driver.config:
            self.driver.set_initial(start_configuration(self.world, 0))
        self.driver.configure()
        self.driver.activate()
        cam = load_driver(self.cfg.camera.name, CameraDriver)
        self.camera = cam({"scene": self.world.scene, **self.cfg.camera.config})
        self.camera.start()

    def _realtime(self) -> None:
        rt = self.cfg.realtime
        sys.setswitchinterval(rt.switch_interval_s)
        if rt.mlockall:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(3) != 0:  # MCL_CURRENT | MCL_FUTURE
                log.warning("mlockall failed (%s): memory stays pageable; raise LimitMEMLOCK or set "
                            "realtime.mlockall: false", os.strerror(ctypes.get_errno()))

    def _sched_fifo(self, which: str, below: int = 0) -> None:
        """SCHED_FIFO for the calling thread (the control thread at the configured priority, the
        frame loop one below) where permitted; a clear warning where not."""
        prio = self.cfg.realtime.sched_fifo_priority - below
        if self.cfg.realtime.sched_fifo_priority <= 0 or prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            log.info("%s thread runs SCHED_FIFO priority %d", which, prio)
        except (PermissionError, OSError) as e:
            log.warning("SCHED_FIFO priority %d not permitted for the %s thread (%s): it runs under "
                        "the normal scheduler; grant LimitRTPRIO or CAP_SYS_NICE", prio, which, e)

    # ------------------------------------------------------------------ control thread

    def _control_loop(self) -> None:
        from hal import DriverFault

        self._sched_fifo("control")
        tight_timer_slack()
        cfg = self.cfg.loop
        dt = 1.0 / cfg.control_rate_hz
        path = self.world.scene.path
        metro = Metronome(cfg.control_rate_hz, self.control_stats)
        last_ping = 0.0
        ts = np.empty(2)  # the two path times of a cycle (s)
        try:
            while True:
                metro.wait(self.stop_event)
                if self.stop_event.is_set():
                    break
                now = time.monotonic()
                state = self.driver.read()
                if state.faults or state.state.value == "error":
                    self._fail(EXIT_DRIVER_FAULT, f"driver {self.cfg.driver.name} faulted: "
                               f"{'; '.join(state.faults) or state.state.value}")
                    break
                if now - state.t_s > cfg.state_stale_s:
                    self._fail(EXIT_DRIVER_FAULT, f"arm state from {self.cfg.driver.name} is "
                               f"{now - state.t_s:.3f} s old (limit loop.state_stale_s = "
                               f"{cfg.state_stale_s} s): stopping the arm")
                    break
                t_path = now - self.t0
                res = self.worker.latest if self.worker is not None else None
                held = res is None or now - res.t_done_s > cfg.optimizer_stale_s
                q_target = state.q_rad if held else res.q_target
                ts[0], ts[1] = t_path, t_path + dt
                r = path.position(ts)  # r_d now and one cycle ahead, in one call
                r_d = r[0]
                rdot = (r[1] - r_d) / dt
                cmd = self.controller.command(state.q_rad, r_d, rdot, q_target, dt)
                self.driver.write(cmd.qdot)
                self.sample = ArmSample(now, t_path, state.q_rad, state.qdot_rad_s, cmd.qdot, held)
                self.first_cycle.set()
                wd = self.notify.watchdog_s
                if wd and now - last_ping >= wd / 2:
                    self.notify.watchdog()  # only from here: only while this loop is healthy
                    last_ping = now
        except DriverFault as e:  # raised by write() when the fault comes up between calls
            self._fail(EXIT_DRIVER_FAULT, f"driver {self.cfg.driver.name} faulted: {e}")
        except Exception as e:
            self._fail(EXIT_DRIVER_FAULT, f"control loop: {type(e).__name__}: {e}")
        finally:
            self._stop_arm()
            log.info("control loop ended: zero velocity commanded, arm stopped")

    def _stop_arm(self) -> None:
        try:
            if self.driver is not None:
                self.driver.stop()
        except Exception as e:  # the driver's own stop failing is logged, never hidden
            log.error("stopping the arm failed: %s: %s", type(e).__name__, e)

    def _fail(self, code: int, message: str) -> None:
        if self.fault is None:
            self.fault, self.exit_code = message, code
            log.error("%s", message)
        self._stop_arm()
        self.stop_event.set()

    # ------------------------------------------------------------------ frame loop

    def _frame(self, k: int) -> None:
        s = self.sample
        if s is None:
            return
        if self.worker.error:
            self._fail(EXIT_OPTIMIZER, f"optimizer failed: {self.worker.error}; the arm is stopped")
            return
        clock = time.perf_counter
        t0 = clock()
        self.camera.grab()  # perception (the scene's workpiece until the camera pipeline lands)
        t1 = clock()
        self.worker.request(s.t_path, s.q)
        res = self.worker.latest
        idx = evaluate(self.arm, self.world.scene, s.q)
        t2 = clock()
        if self.telemetry is not None and k % self.cfg.telemetry.every_n_frames == 0:
            self._publish(s, res, idx)
        t3 = clock()
        st = self.stage_stats
        st["perception"].add(t1 - t0, 0.0)
        st["optimizer_io"].add(t2 - t1, 0.0)
        st["telemetry"].add(t3 - t2, 0.0)
        if self.out_dir is not None:
            self.records.append((s.t_path, s.q.copy(), float(idx.E), float(idx.U), float(idx.S),
                                 float("nan") if res is None else res.S,
                                 s.q.copy() if res is None else res.q_target.copy()))

    def _publish(self, s: ArmSample, res, idx) -> None:
        path = self.world.scene.path
        tel = self.telemetry
        tel.publish("state", {"t": s.t_path, "q": s.q.tolist(), "qdot": s.qdot.tolist(),
                              "command": s.command.tolist(), "hand": hand(self.arm, s.q).tolist(),
                              "hand_desired": path.position(s.t_path).tolist(), "held": s.held})
        imag = {} if res is None else {"S": res.S, "E": res.E, "U": res.U}
        tel.publish("index", {"t": s.t_path, "actual": {"E": float(idx.E), "U": float(idx.U),
                                                         "S": float(idx.S)}, "imaginary": imag})
        if res is not None:
            tel.publish("optimizer", {"t": s.t_path, "generation": res.generation, "best": res.S,
                                      "mean": res.mean_S, "reachable": res.S_reachable,
                                      "q_target": res.q_target.tolist(),
                                      "eval_time_s": res.eval_time_s})
        fs, cs = self.frame_stats, self.control_stats
        last = (fs.n - 1) % fs.late.shape[0]
        f_sum, c_sum = self._recent_summaries(2.0)
        tel.publish("timing", {
            "t": s.t_path, "period_s": 1.0 / self.cfg.loop.frame_rate_hz,
            "lateness_s": float(fs.late[last]) if fs.n else 0.0,
            "lateness_p99_s": f_sum.get("lateness_p99_s", 0.0),
            "lateness_max_s": f_sum.get("lateness_max_s", 0.0), "overruns": fs.overruns,
            "stage_s": {"frame_work": float(fs.work[last]) if fs.n else 0.0,
                        "optimizer": None if res is None else res.eval_time_s,
                        "control_work_p99": c_sum.get("work_p99_s", 0.0)},
            "control": c_sum, "frame": f_sum})
        tel.publish("status", {"t": s.t_path, "lifecycle": self.driver.state.value,
                               "faults": [] if self.fault is None else [self.fault],
                               "message": "holding the shape (optimizer result stale)" if s.held
                               else "running"})

    def _recent_summaries(self, seconds: float) -> tuple[dict, dict]:
        """Frame and control statistics over the last ``seconds`` (cheap enough per frame)."""
        loop = self.cfg.loop
        return (self.frame_stats.summary(int(seconds * loop.frame_rate_hz) + 1),
                self.control_stats.summary(int(seconds * loop.control_rate_hz) + 1))

    def _summary_line(self, seconds: float | None = None) -> str:
        """One line: path time, S, and lateness over the last ``seconds`` (default: one stats
        interval)."""
        f, c = self._recent_summaries(seconds or self.cfg.loop.stats_interval_s)
        s = self.sample
        S = float(evaluate(self.arm, self.world.scene, s.q).S) if s is not None else float("nan")
        ms = lambda v: f"{1e3 * v:.2f}ms"  # noqa: E731
        return (f"t={s.t_path if s else 0:.1f}s S={S:.3f} frame late p99={ms(f.get('lateness_p99_s', 0))} "
                f"max={ms(f.get('lateness_max_s', 0))} overruns={f['overruns']}; control "
                f"{self.cfg.loop.control_rate_hz:g}Hz late p99={ms(c.get('lateness_p99_s', 0))} "
                f"max={ms(c.get('lateness_max_s', 0))} overruns={c['overruns']}")

    # ------------------------------------------------------------------ reload

    def _reload(self) -> None:
        self.notify.reloading()
        try:
            new = load_daemon_config(self.config_file, self.sets)
        except ConfigError as e:
            log.error("reload refused, the configuration is invalid: %s", "; ".join(e.problems))
            self.notify.ready(self._summary_line())
            return
        old_d, new_d = self.cfg.model_dump(), new.model_dump()
        changed = [k for k in _diff_keys(old_d, new_d)]
        live = [k for k in changed if k.startswith(LIVE_FIELDS)]
        refused = [k for k in changed if k not in live]
        if refused:
            log.warning("reload: %s cannot change while running (restart the service); kept",
                        ", ".join(refused))
        if any(k.startswith("control") for k in live):
            self.control_cfg = new.control or self.world.config.scene.control
            self.controller = PreviewController(self.arm, self.world.scene, self.control_cfg)
        if any(k.startswith("optimizer.ga") for k in live) and new.optimizer.ga is not None:
            try:
                self.worker.retune(new.optimizer.ga)
            except AmsipError as e:
                log.warning("reload: %s", e)
        keep = self.cfg.model_copy(update={
            "control": new.control,
            "optimizer": self.cfg.optimizer.model_copy(update={"ga": new.optimizer.ga}),
            "telemetry": self.cfg.telemetry.model_copy(update={"every_n_frames": new.telemetry.every_n_frames}),
            "loop": self.cfg.loop.model_copy(update={"stats_interval_s": new.loop.stats_interval_s}),
        })
        self.cfg = keep
        log.info("reload: applied %s", ", ".join(live) or "nothing (no live field changed)")
        self.notify.ready(self._summary_line())

    # ------------------------------------------------------------------ run

    def run(self) -> int:
        cfg = self.cfg
        self._install_signals()
        self._realtime()
        try:
            self._start_driver()
        except AmsipError as e:
            log.error("driver %s did not start: %s", cfg.driver.name, e)
            self._shutdown()
            return EXIT_DRIVER_START
        try:
            self.worker = make_worker(cfg.optimizer.isolation, cfg.scene, cfg.optimizer.ga, self.arm.n)
            self.worker.start()
        except AmsipError as e:
            log.error("%s", e)
            self._shutdown()
            return EXIT_OPTIMIZER
        if cfg.telemetry.enabled and self.telemetry_factory is not None:
            try:
                self.telemetry = self.telemetry_factory(cfg, self.effective_config())
            except AmsipError as e:
                log.error("telemetry did not start: %s", e)
                self._shutdown()
                return EXIT_CONFIG
        self._warm_up()
        if cfg.realtime.gc_freeze:
            gc.collect()
            gc.freeze()  # start-up objects leave the collector's view: shorter pauses later
            # a full (generation 2) collection holds the GIL for 30-40 ms here (measured with
            # gc.callbacks during bench_loop): keep the young generations, never the full one
            g0, g1, _ = gc.get_threshold()
            gc.set_threshold(g0, g1, GC_GEN2_NEVER)
        self.t0 = time.monotonic()
        control = threading.Thread(target=self._control_loop, name="control", daemon=True)
        control.start()
        if not self.first_cycle.wait(5.0) and not self.stop_event.is_set():
            self._fail(EXIT_DRIVER_FAULT, "the control loop did not complete a cycle in 5 s")
        if not self.stop_event.is_set():
            self.notify.ready(f"running {cfg.robot_id} on {cfg.driver.name}")
            log.info("ready: %s, driver %s active, control %g Hz, frames %g Hz, optimizer in a %s",
                     cfg.robot_id, cfg.driver.name, cfg.loop.control_rate_hz,
                     cfg.loop.frame_rate_hz, cfg.optimizer.isolation)
        tight_timer_slack()
        self._sched_fifo("frame", below=1)
        metro = Metronome(cfg.loop.frame_rate_hz, self.frame_stats)
        next_stats = time.monotonic() + cfg.loop.stats_interval_s
        k = 0
        while not self.stop_event.is_set():
            metro.wait(self.stop_event)
            if self.stop_event.is_set():
                break
            if self.reload_flag.is_set():
                self.reload_flag.clear()
                self._reload()
            self._frame(k)
            k += 1
            now = time.monotonic()
            if self.progress and k % 8 == 0:
                sys.stderr.write(f"\r{self._summary_line(2.0)}   ")
            if now >= next_stats:
                line = self._summary_line()
                log.info("%s", line)
                self.notify.status(line)
                next_stats = now + self.cfg.loop.stats_interval_s
            if self.duration_s is not None and now - self.t0 >= self.duration_s:
                break
        if self.progress:
            sys.stderr.write("\n")
        self.stop_event.set()
        self.notify.stopping()
        control.join(timeout=1.0)
        self._shutdown()
        log.info("stopped: %s", self._summary_line())
        if self.out_dir is not None:
            self._write_outputs()
        return self.exit_code

    def _shutdown(self) -> None:
        self._stop_arm()
        for step in ("deactivate", "shutdown"):
            try:
                if self.driver is not None and (step != "deactivate" or self.driver.state.value == "active"):
                    getattr(self.driver, step)()
            except AmsipError as e:
                log.error("driver %s: %s failed: %s", self.cfg.driver.name, step, e)
        for part in (self.camera, self.worker, self.telemetry):
            try:
                if part is not None:
                    (part.close if hasattr(part, "close") else part.stop)()
            except Exception as e:
                log.error("shutting down %s: %s", type(part).__name__, e)
        self.camera = self.worker = self.telemetry = None
        self.notify.close()

    def _warm_up(self) -> None:
        """Call every compiled kernel the loops use once before they start: the first call of a
        kernel loads it from numba's cache (or compiles it, holding the GIL for a second or
        more on a cold cache), which must not land in a timed cycle. The control law, the path,
        the index and the hand of the telemetry; the optimizer warms up its own when it starts.
        tests/test_daemon.py checks that no kernel is first called once the loops run."""
        q = self.driver.read().q_rad
        path = self.world.scene.path
        self.controller.command(q, path.position(0.0), np.zeros(self.arm.m), q, 0.01)
        path.position(np.zeros(2))
        evaluate(self.arm, self.world.scene, q)
        hand(self.arm, q)

    def _install_signals(self) -> None:
        if not self.install_signals or threading.current_thread() is not threading.main_thread():
            return
        def stop(signum, _frame):
            log.info("%s: stopping", signal.Signals(signum).name)
            self.stop_event.set()  # the control loop wakes at once and commands zero velocity
        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGHUP, lambda *_: self.reload_flag.set())

    def effective_config(self) -> dict:
        return {"daemon": self.cfg.model_dump(mode="json"),
                "scene": self.world.config.scene.model_dump(mode="json"),
                "robot": self.world.config.robot.model_dump(mode="json"),
                "config_file": str(self.config_file)}

    def _write_outputs(self) -> None:
        """The run's trace and figures, and the timing summary (for the README's main job)."""
        import json

        from . import figures
        from .simulate import Trace, summarize, write_log

        out = Path(self.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if not self.records:
            return
        t = np.array([r[0] for r in self.records])
        q = np.array([r[1] for r in self.records])
        sc, arm = self.world.scene, self.arm
        from .index import clearance

        body, handc = clearance(arm, sc, q)
        nan = np.full(len(t), np.nan)
        tr = Trace(t, q, hand(arm, q), sc.path.position(t), np.array([r[2] for r in self.records]),
                   np.array([r[3] for r in self.records]), np.array([r[4] for r in self.records]),
                   np.array([r[5] for r in self.records]), nan.copy(),
                   np.array([r[6] for r in self.records]), body, handc, nan.copy(), nan.copy())
        write_log(tr, out / "log.csv", arm.m)
        summary = summarize(tr, 0, float(t[-1]))
        summary.update({"frame": self.frame_stats.summary(), "control": self.control_stats.summary()})
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        figures.fig_tracking(self.world, tr, out)
        figures.fig_shapes(self.world, tr, out)
        f, c = summary["frame"], summary["control"]
        print(f"run of {self.cfg.robot_id} ({self.world.scene.name}), {t[-1]:.1f} s: S of the actual "
              f"arm min {summary['S_actual_min']:.3f}, collisions {summary['collisions']}, "
              f"tracking error max {1e3 * summary['tracking_error_max_m']:.2f} mm")
        for name, st, hz in (("frame", f, self.cfg.loop.frame_rate_hz),
                             ("control", c, self.cfg.loop.control_rate_hz)):
            print(f"  {name:7} {hz:5g} Hz: lateness p99 {1e3 * st.get('lateness_p99_s', 0):.3f} ms, "
                  f"max {1e3 * st.get('lateness_max_s', 0):.3f} ms, overruns {st['overruns']}")
        print(f"  wrote {out}/log.csv, summary.json, fig_tracking.png, fig_shapes.png")


def _diff_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    keys = []
    for k in sorted(set(a) | set(b)):
        da, db = a.get(k), b.get(k)
        path = f"{prefix}{k}"
        if isinstance(da, dict) and isinstance(db, dict):
            keys += _diff_keys(da, db, path + ".")
        elif da != db:
            keys.append(path)
    return keys


def setup_logging(level: str = "INFO") -> None:
    """Log to stderr, one line per event; journald adds its own timestamps."""
    fmt = "%(levelname)s %(name)s: %(message)s" if os.environ.get("JOURNAL_STREAM") else \
        "%(asctime)s %(levelname)s %(name)s: %(message)s"
    logging.basicConfig(stream=sys.stderr, level=getattr(logging, level.upper(), logging.INFO),
                        format=fmt)


def run_daemon(config: str, sets: list[str], duration_s: float | None, out: str | None = None,
               progress: bool = False) -> int:
    """Entry of ``amsipd run``: 0 on a clean stop, 2 bad config, 3 driver did not start,
    4 optimizer failed, 5 driver fault while active."""
    setup_logging()
    try:
        cfg = load_daemon_config(config, sets)
    except ConfigError as e:
        for line in e.problems:
            log.error("%s", line)
        return EXIT_CONFIG
    try:
        daemon = Daemon(cfg, Path(config), sets, duration_s, telemetry_factory=_telemetry_factory,
                        out_dir=Path(out) if out else None, progress=progress)
    except ConfigError as e:
        for line in e.problems:
            log.error("%s", line)
        return EXIT_CONFIG
    except AmsipError as e:
        log.error("%s", e)
        return EXIT_CONFIG
    return daemon.run()


def _telemetry_factory(cfg: DaemonConfig, effective: dict):
    from .telemetry import Telemetry, TelemetrySettings

    t = cfg.telemetry
    return Telemetry(TelemetrySettings(mode=t.mode, listen=tuple(t.listen), connect=tuple(t.connect),
                                       every_n_frames=t.every_n_frames), cfg.robot_id, effective)


__all__ = ["Daemon", "run_daemon"]
