"""The control loop in a process of its own (``loop.control_isolation: process``, issue 23): the
path clock, the compiled control step, the safety layer's check, the driver's read and write,
and nothing else, at SCHED_FIFO, sharing no interpreter lock with the frame loop, perception,
telemetry or the viewing.

The daemon side is :class:`ControlProcess`, which the frame loop and the supervisor use as they
use the thread's :class:`amsipd.runtime.control_loop.ControlLoop`. The two sides share one
anonymous memory region (:mod:`amsipd.runtime.shm`) of seqlock slots, one writer each:

- daemon -> control: ``inputs`` (run, stop, hold, the path clock's cap; read every cycle),
  ``target`` (the optimizer's newest q_d(t*) and its time; every cycle), ``workpiece`` (band
  grid and the safety layer's distance field), ``path`` (the camera's hand path) and
  ``control`` (the control law's configuration after a reload), each with a version;
- control -> daemon: ``arm`` (the sample the frame loop reads: q, qdot, command, path time,
  the driver's lifecycle, written every cycle: its time is the heartbeat) and ``status``
  (armed, running, failed with an exit code and the fault's line, stopped), and the loop's
  cycle statistics (:class:`amsipd.runtime.timing.CycleStats` in the region).

A pipe wakes the child's inbox thread when a workpiece, path or control configuration is new;
the inbox copies it into the one of two preallocated buffers the control thread is not using
(compiled, without the interpreter lock) and hands it over at the next cycle. The pipe is also
the child's lifeline: its end of file (the daemon is gone) stops the arm and ends the child, as
does SIGTERM, which the kernel also sends when the daemon dies (``PR_SET_PDEATHSIG``). A SIGTERM
or SIGINT to the whole process group stops the arm at once from this side too, then the child
waits for the daemon to end it. A child that dies or stops cycling is the supervisor's fault
like any other (exit 7): the daemon kills it, so that the driver's and the servo's watchdogs
stop the arm and nothing resumes later with an old command.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from hal import ArmDriver, Clocked, HalError, Lifecycle, Placeable, Summarized, load_driver

from ..core.model import HandPath, Workpiece
from ..errors import AmsipError
from . import shm
from .control_loop import TARGET_LATENCY_ENV, ArmSample
from .realtime import apply_process_settings, freeze_garbage_collector
from .exits import Exit
from .timing import CycleStats

log = logging.getLogger("amsipd")

STARTING, ARMED, RUNNING, FAILED, STOPPED = 0, 1, 2, 3, 4
LIFECYCLES = tuple(Lifecycle)
MESSAGE_BYTES = 2000
CONTROL_JSON_BYTES = 8192
DRIVER_JSON_BYTES = 16384  # the driver's own figures (hal.Summarized), as JSON, after its shutdown
STATS_EVENTS = 4096
# Fault injection for the tests and bench/bench_faults.py: with this set to S, the control
# process goes on cycling but stops updating its arm slot S s after it started.
INJECT_SILENT_ENV = "AMSIPD_INJECT_CONTROL_SILENT_S"
# The bench's GIL probe (bench/bench_loop.py): with this set to a rate (Hz), a thread in the
# control process wakes at that rate; how late it gets the interpreter lock is what the control
# thread held.
GIL_PROBE_ENV = "AMSIPD_GIL_PROBE"
PATH_CAPACITY = 20000  # vertices of a hand path (the camera's is stitched from its frames)


# --------------------------------------------------------------------------- the region


@dataclass(frozen=True)
class Layout:
    """The region's slots and the statistics' place: ``n`` joints, ``m`` task dimension, the
    workpiece's capacities (polygon vertices, boxes, grid cells), the statistics' capacity."""

    n: int
    m: int
    polygon_cap: int
    boxes_cap: int
    cells_cap: int
    stats_cap: int

    def slots(self) -> shm.Slots:
        n, m, f8 = self.n, self.m, "f8"
        return shm.Slots({
            "inputs": shm.record_dtype(("go", "i8"), ("stop", "i8"), ("hold", "i8"), ("cap", f8)),
            "target": shm.record_dtype(("seq", "i8"), ("t_done_s", f8), ("q_target", f8, (n,))),
            "workpiece": shm.record_dtype(
                ("version", "i8"), ("n_polygon", "i8"), ("n_boxes", "i8"), ("nx", "i8"), ("ny", "i8"),
                ("sdf_nx", "i8"), ("sdf_ny", "i8"), ("origin_m", f8, (2,)), ("h_m", f8), ("far_m", f8),
                ("polygon_m", f8, (self.polygon_cap, 2)), ("boxes_m", f8, (self.boxes_cap, 2, 3)),
                ("grid", "i1", (self.cells_cap,)), ("sdf_m", "f4", (self.cells_cap,))),
            "path": shm.record_dtype(("version", "i8"), ("count", "i8"), ("speed_m_s", f8),
                                     ("duration_s", f8), ("vertices_m", f8, (PATH_CAPACITY, m)),
                                     ("cum_s_m", f8, (PATH_CAPACITY,))),
            "control": shm.record_dtype(("version", "i8"), ("length", "i8"),
                                        ("json", "u1", (CONTROL_JSON_BYTES,))),
            "arm": shm.record_dtype(("t_mono", f8), ("t_path", f8), ("q", f8, (n,)), ("qdot", f8, (n,)),
                                    ("command", f8, (n,)), ("held", "i8"), ("rate", f8),
                                    ("error_m", f8), ("lifecycle", "i8"), ("unsafe_cycles", "i8"),
                                    ("stopped_at", f8), ("cycles", "i8")),
            "status": shm.record_dtype(("state", "i8"), ("code", "i8"), ("detected_s", f8),
                                       ("length", "i8"), ("message", "u1", (MESSAGE_BYTES,))),
            "driver": shm.record_dtype(("length", "i8"), ("json", "u1", (DRIVER_JSON_BYTES,))),
        })

    @property
    def stats_bytes(self) -> int:
        return CycleStats.nbytes(self.stats_cap, STATS_EVENTS)

    def size(self) -> int:
        return self.slots().size + 3 * self.stats_bytes + 8

    def stats(self, region: shm.SharedRegion, which: int = 0) -> CycleStats:
        """The control loop's statistics (0), the GIL probe's (1) or the target latency
        probe's (2), in the region."""
        at = (self.slots().size + 7) // 8 * 8 + which * self.stats_bytes
        return CycleStats(self.stats_cap, buffer=region.bytes[at: at + self.stats_bytes],
                          event_capacity=STATS_EVENTS)

    def args(self) -> str:
        return ",".join(map(str, (self.n, self.m, self.polygon_cap, self.boxes_cap, self.cells_cap,
                                  self.stats_cap)))

    @classmethod
    def parse(cls, text: str) -> "Layout":
        return cls(*(int(v) for v in text.split(",")))


def _text(r, field: str = "message") -> str:
    return bytes(r[field][: int(r["length"])]).decode("utf-8", "replace")


def _put_text(r, text: str, field: str = "message") -> None:
    data = text.encode("utf-8", "replace")[: r[field].shape[0]]
    r["length"] = len(data)
    r[field][: len(data)] = np.frombuffer(data, np.uint8)


def pack_workpiece(wp: Workpiece, rec: np.ndarray) -> None:
    """``wp`` into the one-record array ``rec`` of the ``workpiece`` slot; AmsipError naming the
    capacity when it does not fit."""
    r = rec[0]
    poly, boxes, grid, sdf = wp.polygon_m, wp.boxes_m, wp.grid, wp.sdf_m
    caps = (r["polygon_m"].shape[0], r["boxes_m"].shape[0], r["grid"].shape[0])
    if poly.shape[0] > caps[0] or boxes.shape[0] > caps[1] or max(grid.size, sdf.size) > caps[2]:
        raise AmsipError(f"the workpiece ({poly.shape[0]} vertices, {boxes.shape[0]} boxes, "
                         f"{max(grid.size, sdf.size)} cells) exceeds the control process's shared "
                         f"memory ({caps[0]}, {caps[1]}, {caps[2]})")
    r["version"], r["n_polygon"], r["n_boxes"] = wp.version, poly.shape[0], boxes.shape[0]
    r["nx"], r["ny"] = grid.shape
    r["sdf_nx"], r["sdf_ny"] = sdf.shape
    r["origin_m"], r["h_m"], r["far_m"] = wp.grid_origin_m, wp.grid_h_m, wp.sdf_far_m
    r["polygon_m"][: poly.shape[0]] = poly
    r["boxes_m"][: boxes.shape[0]] = boxes
    r["grid"][: grid.size] = grid.reshape(-1)
    r["sdf_m"][: sdf.size] = sdf.reshape(-1)


def workpiece_view(r) -> Workpiece:
    """A Workpiece whose arrays are views into the record ``r`` (no copy)."""
    nx, ny, sx, sy = (int(r[k]) for k in ("nx", "ny", "sdf_nx", "sdf_ny"))
    return Workpiece(r["polygon_m"][: int(r["n_polygon"])], r["boxes_m"][: int(r["n_boxes"])],
                     r["grid"][: nx * ny].reshape(nx, ny), (float(r["origin_m"][0]), float(r["origin_m"][1])),
                     float(r["h_m"]), int(r["version"]), r["sdf_m"][: sx * sy].reshape(sx, sy),
                     float(r["far_m"]))


def pack_path(path: HandPath, version: int, rec: np.ndarray) -> None:
    r = rec[0]
    k = path.vertices_m.shape[0]
    if k > r["vertices_m"].shape[0]:
        raise AmsipError(f"the hand path has {k} vertices (the control process takes at most "
                         f"{r['vertices_m'].shape[0]})")
    r["version"], r["count"], r["speed_m_s"], r["duration_s"] = version, k, path.speed_m_s, path.duration_s
    r["vertices_m"][:k] = path.vertices_m
    r["cum_s_m"][:k] = path.cum_s_m


def path_view(r) -> HandPath:
    k = int(r["count"])
    return HandPath(r["vertices_m"][:k], r["cum_s_m"][:k], float(r["speed_m_s"]), float(r["duration_s"]))


# --------------------------------------------------------------------------- the daemon's side


class _Event:
    """``first_cycle`` of the process, as the thread's threading.Event reads."""

    def __init__(self, test):
        self._test = test

    def is_set(self) -> bool:
        return self._test()


class _Clock:
    """The path clock's ``cap``, as the frame loop sets the thread's (``control.clock.cap``)."""

    def __init__(self, owner: "ControlProcess"):
        self._owner = owner

    @property
    def cap(self) -> float:
        return self._owner._cap

    @cap.setter
    def cap(self, value: float) -> None:
        self._owner._cap = float(value)
        self._owner._put_inputs()


class ControlProcess:
    """The control loop in a child process (``python -m amsipd.runtime.control_process``), seen
    from the daemon. Parameters: ``cfg`` the daemon's configuration (the child validates it
    again), ``world`` its scene, ``controller`` a daemon-side PreviewController (its scene is
    what the frame loop evaluates on; it never commands), ``q_start`` the start shape for a
    driver that can be placed, ``stats_capacity`` cycles of statistics kept."""

    def __init__(self, cfg, world, controller, q_start: np.ndarray, stats_capacity: int,
                 config_file: str = ""):
        self.cfg, self.world, self.controller = cfg, world, controller
        self.path = world.scene.path
        self.driver_name = cfg.driver.name
        wp = world.scene.workpiece
        cells = max(1 << 21, wp.grid.size, wp.sdf_m.size, _map_cells(cfg))
        self.layout = Layout(world.arm.n, world.arm.m, max(4096, wp.polygon_m.shape[0]),
                             max(64, wp.boxes_m.shape[0]), cells, int(stats_capacity))
        self.slots = self.layout.slots()
        self.region = shm.SharedRegion(self.layout.size())
        self._slot = {k: self.slots.slot(self.region, k) for k in self.slots.dtypes}
        self._rec = {k: np.zeros(1, s.dtype) for k, s in self._slot.items()}
        self.stats = self.layout.stats(self.region, 0)
        self.gil_stats = self.layout.stats(self.region, 1)
        self.latency_stats = self.layout.stats(self.region, 2)
        self.q_start = np.asarray(q_start, float)
        self.config_file = config_file
        self.proc: subprocess.Popen | None = None
        self._wake_w: int | None = None
        self._hold, self._cap, self._go, self._stop = True, 0.0, False, False
        # the inputs slot has one writer at a time: the frame thread (hold, cap), the main thread
        # (go, a stop) and the thread that judged a fault (its stop) each write it whole
        self._inputs_lock = threading.Lock()
        self.clock = _Clock(self)
        self.first_cycle = _Event(lambda: self._arm_read() is not None and int(self._arm["cycles"]) > 0)
        self._arm = None
        self._path_version = 0
        self._control_version = 0
        self._target_seq = 0
        self._stopping = False

    # -- start -------------------------------------------------------------------------------
    def start(self, stop: threading.Event, timeout_s: float) -> None:
        """Start the child and wait until it has configured and activated the driver and loaded
        its kernels (ARMED), at most ``timeout_s`` or until ``stop``. Raises AmsipError with the
        exit code to use in ``.code`` (3: the driver did not start) and the child's line."""
        self.spawn()
        self.wait_armed(stop, timeout_s)

    def spawn(self) -> None:
        """Start the child and return at once (the daemon starts its other parts while the child
        loads its kernels); :meth:`wait_armed` then waits for it. Raises AmsipError (.code)."""
        self.use_workpiece(self.world.scene.workpiece, force=True)
        self._put_inputs()
        wake_r, self._wake_w = os.pipe2(os.O_CLOEXEC)
        os.set_blocking(self._wake_w, False)
        cmd = [sys.executable, "-m", "amsipd.runtime.control_process",
               *child_argv(self.cfg.model_dump_json(), self.config_file, self.q_start,
                           self.layout.args(), self.region.fd, self.region.size, wake_r, os.getpid())]
        try:
            self.proc = subprocess.Popen(cmd, pass_fds=(self.region.fd, wake_r), stdin=subprocess.DEVNULL)
        except OSError as e:
            raise _StartError(Exit.LOOP, f"the control process did not start: {e}") from None
        finally:
            os.close(wake_r)
        self._t_spawn = time.monotonic()

    def wait_armed(self, stop: threading.Event, timeout_s: float) -> None:
        """Wait until the spawned child is ARMED, at most ``timeout_s`` from its spawn or until
        ``stop`` (see :meth:`start`)."""
        t_end = self._t_spawn + timeout_s
        while True:
            st = self._status()
            if st is not None and int(st["state"]) == ARMED:
                return
            if st is not None and int(st["state"]) in (FAILED, STOPPED):
                self.stop(0.5)
                raise _StartError(int(st["code"]) or Exit.DRIVER_START, _text(st))
            code = self.proc.poll()
            if code is not None:
                raise _StartError(Exit.LOOP, f"the control process ended during start-up ({_exit_text(code)})")
            if stop.is_set():
                self.stop(0.5)
                raise _StartError(Exit.OK, "start-up interrupted (stop requested)")
            if time.monotonic() > t_end:
                self.stop(0.5)
                raise _StartError(Exit.LOOP, "the control process did not arm in time (a cold numba "
                                  "cache compiles for a minute: run `amsipd warm-up` once)")
            stop.wait(0.02)

    def go(self) -> None:
        """Start cycling (after the daemon's own start-up): the child's first cycle follows."""
        self._go = True
        self._put_inputs()

    # -- what the frame loop hands over -------------------------------------------------------
    def _wake(self) -> None:
        if self._wake_w is not None:
            try:
                os.write(self._wake_w, b"\0")
            except (BlockingIOError, OSError):
                pass  # full (the child lags: it takes the newest) or gone (health says so)

    def _put_inputs(self) -> None:
        with self._inputs_lock:
            r = self._rec["inputs"][0]
            r["go"], r["stop"], r["hold"], r["cap"] = self._go, self._stop, self._hold, self._cap
            self._slot["inputs"].write(self._rec["inputs"])

    @property
    def hold_shape(self) -> bool:
        return self._hold

    @hold_shape.setter
    def hold_shape(self, value: bool) -> None:
        self._hold = bool(value)
        self._put_inputs()

    def hold(self, held: bool) -> None:
        """Hold the arm still (the shape held, the path clock capped at 0), or let it go."""
        self._hold, self._cap = bool(held), 0.0 if held else 1.0
        self._put_inputs()

    def use_workpiece(self, wp: Workpiece, force: bool = False) -> None:
        """The safety layer's workpiece from the next cycle on (the frame loop's copy too)."""
        if not force and wp.version == self.controller.scene.workpiece.version:
            return
        self.controller.use_workpiece(wp)
        pack_workpiece(wp, self._rec["workpiece"])
        self._slot["workpiece"].write(self._rec["workpiece"])
        self._wake()

    def use_path(self, path: HandPath) -> None:
        """Follow ``path`` from the next cycle on (a new path from the camera)."""
        self._path_version += 1
        pack_path(path, self._path_version, self._rec["path"])
        self._slot["path"].write(self._rec["path"])
        self.path = path
        self._wake()

    def set_controller(self, controller) -> None:
        """A reload's control law (gains, margins) from the next cycle on."""
        self.controller = controller
        data = controller.cfg.model_dump_json().encode()
        if len(data) > CONTROL_JSON_BYTES:
            raise AmsipError(f"the control section is {len(data)} bytes as JSON (at most {CONTROL_JSON_BYTES})")
        self._control_version += 1
        r = self._rec["control"][0]
        r["version"] = self._control_version
        _put_text(r, data.decode(), "json")
        self._slot["control"].write(self._rec["control"])
        self._wake()

    def offer_target(self, res) -> None:
        """The optimizer's newest result (the frame loop hands each one over once)."""
        if res is None or res.seq == self._target_seq:
            return
        self._target_seq = res.seq
        r = self._rec["target"][0]
        r["seq"], r["t_done_s"], r["q_target"] = res.seq, res.t_done_s, res.q_target
        self._slot["target"].write(self._rec["target"])

    # -- what the control process hands back ---------------------------------------------------
    def _arm_read(self):
        if self._slot.get("arm") is None:
            return None
        a = self._slot["arm"].read(self._rec["arm"])
        if a is not None:
            self._arm = a
        return self._arm

    def _status(self):
        s = self._slot.get("status")
        return None if s is None else s.read(self._rec["status"])

    @property
    def sample(self):
        """The newest ArmSample (None before the first cycle)."""
        a = self._arm_read()
        if a is None or int(a["cycles"]) == 0:
            return None
        return ArmSample(float(a["t_mono"]), float(a["t_path"]), np.array(a["q"]), np.array(a["qdot"]),
                         np.array(a["command"]), bool(a["held"]), float(a["rate"]), float(a["error_m"]))

    def armed_q(self) -> np.ndarray | None:
        """The arm's configuration the child read when it armed (rad)."""
        a = self._arm_read()
        return None if a is None else np.array(a["q"])

    @property
    def lifecycle(self) -> str:
        a = self._arm_read()
        return "?" if a is None else LIFECYCLES[int(a["lifecycle"])].value

    @property
    def stopped_at(self) -> float | None:
        a = self._arm_read()
        return None if a is None or not a["stopped_at"] > 0 else float(a["stopped_at"])

    @property
    def unsafe_cycles(self) -> int:
        a = self._arm_read()
        return 0 if a is None else int(a["unsafe_cycles"])

    def failure(self) -> tuple[int, str, float] | None:
        """(exit code, the fault's line, monotonic time of its detection) of a fault the child
        detected (a driver fault, a stale state, the path tolerance); None otherwise."""
        st = self._status()
        if st is None or int(st["state"]) != FAILED:
            return None
        return int(st["code"]), _text(st), float(st["detected_s"])

    def driver_summary(self) -> dict:
        """The driver's own figures (:class:`hal.Summarized`), which the child writes after the
        driver's shutdown; {} for a driver without them, or before."""
        import json

        r = self._slot["driver"].read(self._rec["driver"])
        if r is None or int(r["length"]) == 0:
            return {}
        try:
            out = json.loads(_text(r, "json"))
        except ValueError as e:
            log.error("driver %s: its summary did not read back: %s", self.driver_name, e)
            return {}
        return out if isinstance(out, dict) else {}

    def stopped_by_signal(self) -> str | None:
        """The child's line when a signal to it alone stopped the arm (a stop request)."""
        st = self._status()
        return _text(st) if st is not None and int(st["state"]) == STOPPED and not self._stop else None

    def health(self, now_s: float, stall_s: float) -> str | None:
        """None while the child runs and cycles; else what is wrong (one line). A child that no
        longer cycles is killed at once: it cannot stop the arm, and must not resume."""
        if self.proc is None:
            return "the control process was not started"
        code = self.proc.poll()
        if code is not None:
            return (f"the control process ended ({_exit_text(code)}); the arm is stopped by its "
                    f"driver's and servo's watchdogs")
        a = self._arm_read()
        if a is None or int(a["cycles"]) == 0 or self.stopped_at is not None:
            return None
        age = now_s - float(a["t_mono"])
        if age > stall_s:
            # a child that still cycles but stopped telling (its slot not updated) takes the stop
            # at its next cycle; a stopped one (SIGSTOP) cannot, and is killed now, so that the
            # driver's and the servo's watchdogs stop the arm and it never resumes
            self.request_stop()
            stopped = _stopped(self.proc.pid)
            if stopped:
                self.kill()
            return (f"the control process has not reported a cycle for {age:.2f} s (limit "
                    f"supervisor.control_s = {stall_s:g} s): "
                    + ("it is stopped (SIGSTOP?): killed, the arm is stopped by its driver's and "
                       "servo's watchdogs" if stopped else "told to stop the arm"))
        return None

    def healthy(self, now_s: float, stall_s: float) -> bool:
        """Cycling within ``stall_s`` (what WATCHDOG=1 stands for)."""
        a = self._arm_read()
        return a is not None and self.proc is not None and self.proc.poll() is None and \
            int(a["cycles"]) > 0 and now_s - float(a["t_mono"]) <= stall_s

    # -- stop ---------------------------------------------------------------------------------
    def request_stop(self) -> None:
        """Zero velocity at the child's next cycle, then its driver's shutdown and its exit."""
        self._stop = True
        self._put_inputs()
        self._wake()

    def wait_stopped(self, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        while self.stopped_at is None and time.monotonic() < t_end:
            if self.proc is None or self.proc.poll() is not None:
                return False
            time.sleep(0.002)
        return self.stopped_at is not None

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()

    def stop(self, timeout_s: float = 1.5, kill_wait_s: float = 1.0) -> None:
        """Ask the child to stop the arm and leave, wait ``timeout_s`` (its driver's shutdown),
        then SIGKILL. Idempotent."""
        if self._stopping:
            return
        self._stopping = True
        self.request_stop()
        if self.proc is not None and self.proc.poll() is None:
            try:
                if _stopped(self.proc.pid):  # SIGSTOPped: it cannot leave by itself
                    raise subprocess.TimeoutExpired(self.proc.args, 0)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                log.warning("the control process did not leave within %.1f s: killing it", timeout_s)
                self.proc.kill()
                try:
                    self.proc.wait(kill_wait_s)
                except subprocess.TimeoutExpired:
                    log.error("the control process (pid %d) survived SIGKILL for %.1f s", self.proc.pid,
                              kill_wait_s)
        if self._wake_w is not None:
            os.close(self._wake_w)
            self._wake_w = None


class _StartError(AmsipError):
    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = int(code)


def _map_cells(cfg) -> int:
    """The object map's cells (0 without images): the workpiece's grid and field have its shape."""
    if cfg.camera.calibration is None:
        return 0
    m = cfg.camera.map
    return int(np.ceil(m.size_m[0] / m.cell_m - 1e-9)) * int(np.ceil(m.size_m[1] / m.cell_m - 1e-9))


def _stopped(pid: int) -> bool:
    """The process is stopped (SIGSTOP, a debugger): state T or t in /proc."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except OSError:
        return False


def _exit_text(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


# --------------------------------------------------------------------------- the child


class _Flag:
    """A stop flag that a signal handler may set: ``threading.Event.set`` takes a lock, and a
    handler that runs while the same thread is inside it deadlocks (a SIGTERM to the group and
    the kernel's PDEATHSIG in a row did, here). Readers poll it once a cycle."""

    def __init__(self):
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout_s: float) -> bool:
        if not self._set:
            time.sleep(timeout_s)
        return self._set


class _Inbox:
    """The child's second thread: it sleeps in read() on the wake pipe (holding no lock), and on
    a wake-up copies a new workpiece, path or control configuration into the buffer the control
    thread is not using; the control thread takes it at its next cycle (:meth:`take`). End of
    file on the pipe (the daemon is gone) sets ``stop``."""

    def __init__(self, slots: dict, wake_fd: int, stop: _Flag, realtime=None):
        self.slots, self.wake_fd, self.stop, self.realtime = slots, wake_fd, stop, realtime
        self.buffers = {k: [np.zeros(1, slots[k].dtype), np.zeros(1, slots[k].dtype)]
                        for k in ("workpiece", "path", "control")}
        self.active = {k: 1 for k in self.buffers}  # the buffer the control thread uses
        self.ready: dict[str, object] = {}  # kind -> the new value, for the control thread
        self.seen = {k: 0 for k in self.buffers}
        self.thread = threading.Thread(target=self._run, name="inbox", daemon=True)

    def _run(self) -> None:
        if self.realtime is not None:
            # SCHED_FIFO below the control thread: under the normal scheduler this thread could be
            # descheduled while it holds the interpreter lock (copying a workpiece), and the
            # control thread would wait for the lock until the kernel ran it again
            from .realtime import sched_fifo

            sched_fifo(self.realtime, "control process inbox", below=2)
        while not self.stop.is_set():
            try:
                data = os.read(self.wake_fd, 4096)
            except OSError:
                data = b""
            if not data:
                log.info("control process: the daemon closed the lifeline: stopping the arm")
                self.stop.set()
                return
            self.pull()

    def pull(self) -> None:
        for kind, make in (("workpiece", workpiece_view), ("path", path_view), ("control", _control_json)):
            if kind in self.ready:  # the control thread has not taken the last one yet
                continue
            slot = self.slots[kind]
            if slot.count == self.seen[kind]:
                continue
            spare = self.buffers[kind][1 - self.active[kind]]
            r = slot.read(spare)
            if r is None:
                continue
            self.seen[kind] = slot.count
            self.ready[kind] = make(r)

    def take(self, kind: str):
        """The new value of ``kind`` (the control thread, once per cycle), or None."""
        value = self.ready.get(kind)
        if value is not None:
            self.active[kind] = 1 - self.active[kind]
            del self.ready[kind]
        return value


def _control_json(r):
    from ..schema.models import ControlConfig

    return ControlConfig.model_validate_json(_text(r, "json"))


class _Target:
    """The optimizer's newest result as the control loop reads it: ``t_done_s`` and
    ``q_target``, updated in place (no allocation per cycle)."""

    def __init__(self, slot: shm.Slot, n: int):
        self.slot, self.out = slot, np.zeros(1, slot.dtype)
        self.q_target = np.zeros(n)
        self.t_done_s = 0.0
        self.seq = 0

    def __call__(self):
        r = self.slot.read(self.out)
        if r is None or int(r["seq"]) == 0:
            return None if self.seq == 0 else self
        if int(r["seq"]) != self.seq:
            self.seq = int(r["seq"])
            self.t_done_s = float(r["t_done_s"])
            self.q_target[:] = r["q_target"]
        return self



def child_argv(config_json: str, config_file: str, q_start, layout: str, fd: int, size: int,
               wake_fd: int, parent: int) -> list[str]:
    """The control process's arguments. Values go as ``--name=value``: a start shape whose first
    angle is negative ("-0.5,...") would otherwise be read as an option, and the child would
    not start (found with the LBR iiwa 14's start shape, issue 18)."""
    return [f"--config-json={config_json}", f"--config-file={config_file}",
            "--q-start=" + ",".join(repr(float(v)) for v in q_start), f"--layout={layout}",
            f"--fd={fd}", f"--size={size}", f"--wake-fd={wake_fd}", f"--parent={parent}"]


def parse_child_args(argv):
    """The control process's arguments (:func:`child_argv`)."""
    import argparse

    ap = argparse.ArgumentParser(prog="amsipd.runtime.control_process")
    for name in ("--config-json", "--config-file", "--q-start", "--layout"):
        ap.add_argument(name, required=True)
    for name in ("--fd", "--size", "--wake-fd", "--parent"):
        ap.add_argument(name, type=int, required=True)
    return ap.parse_args(argv)


def child_main(argv: list[str]) -> int:
    """The control process (``python -m amsipd.runtime.control_process``, started by
    :class:`ControlProcess`, never by hand)."""
    a = parse_child_args(argv)
    _die_with_parent(a.parent)
    logging.basicConfig(stream=sys.stderr, level=logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s[control]: %(message)s")
    layout = Layout.parse(a.layout)
    region = shm.SharedRegion.attach(a.fd, a.size)
    slots = {k: layout.slots().slot(region, k) for k in layout.slots().dtypes}
    child = _Child(a, layout, region, slots)
    return child.main()


class _Child:
    def __init__(self, a, layout: Layout, region, slots: dict):
        self.a, self.layout, self.region, self.slots = a, layout, region, slots
        self.status_rec = np.zeros(1, slots["status"].dtype)
        self.arm_rec = np.zeros(1, slots["arm"].dtype)
        self.inputs_rec = np.zeros(1, slots["inputs"].dtype)
        self.stop = _Flag()
        self.signalled: str | None = None
        self.driver: ArmDriver | None = None
        self.loop = None
        self.cycles = 0
        after = os.environ.get(INJECT_SILENT_ENV)  # counted from the first cycle
        self.silent_after = None if not after else float(after)
        self.silent_at: float | None = None
        self.silent_told = False

    def tell(self, state: int, code: int = 0, message: str = "", detected_s: float = 0.0) -> None:
        r = self.status_rec[0]
        r["state"], r["code"], r["detected_s"] = state, code, detected_s
        _put_text(r, message)
        self.slots["status"].write(self.status_rec)

    def main(self) -> int:
        from ..core.world import load_world
        from ..schema.daemon import DaemonConfig

        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)  # a reload is the daemon's
        self.tell(STARTING)
        try:
            cfg = DaemonConfig.model_validate_json(self.a.config_json)
            world = load_world(cfg.scene)
        except Exception as e:  # the daemon validated the same: a broken installation
            self.tell(FAILED, Exit.CONFIG, f"control process: {type(e).__name__}: {e}", time.monotonic())
            return Exit.CONFIG
        if not self._start_driver(cfg, world):
            return Exit.DRIVER_START
        try:
            self._build(cfg, world)
            self._wait_for_go()
            if not self.stop.is_set():
                self.loop.run()
        finally:
            self._shutdown(cfg)
        st = self.slots["status"].read(np.zeros(1, self.slots["status"].dtype))
        if st is not None and int(st["state"]) == FAILED:
            return int(st["code"])
        self.tell(STOPPED, 0, f"control process: stopped by {self.signalled}" if self.signalled else "")
        return 0

    def _on_signal(self, signum, _frame) -> None:
        self.signalled = signal.Signals(signum).name
        self.stop.set()  # the control loop's next cycle zeroes the arm

    def _start_driver(self, cfg, world) -> bool:
        name = cfg.driver.name
        try:
            self.driver = load_driver(name, ArmDriver)(world.arm, dict(cfg.driver.config))
            if isinstance(self.driver, Clocked):
                self.driver.set_control_rate(cfg.loop.control_rate_hz)
            if isinstance(self.driver, Placeable) and "initial_q_rad" not in cfg.driver.config:
                self.driver.set_initial(np.array([float(v) for v in self.a.q_start.split(",")]))
            self.driver.configure()
            self.driver.activate()
        except (HalError, AmsipError) as e:
            self.tell(FAILED, Exit.DRIVER_START, f"driver {name} did not start: {e}", time.monotonic())
            return False
        return True

    def _build(self, cfg, world) -> None:
        from ..preview.control import PreviewController
        from .control_loop import ControlLoop
        from .sdnotify import Notifier

        inbox = _Inbox(self.slots, self.a.wake_fd, self.stop, cfg.realtime)
        inbox.pull()  # the first workpiece (written before the child started)
        first = inbox.take("workpiece")
        scene = world.scene if first is None else world.scene.with_workpiece(first)
        ctl = PreviewController(world.arm, scene, cfg.control or world.config.scene.control)
        stats = self.layout.stats(self.region, 0)
        self.loop = ControlLoop(self.driver, cfg.driver.name, world.scene.path, ctl, cfg.loop,
                                cfg.realtime, cfg.tracking, _Target(self.slots["target"], world.arm.n),
                                Notifier({}), stats, self._fail, self.stop, cpu=True)
        self.loop.hold_shape, self.loop.clock.cap, self.loop.clock.rate = True, 0.0, 0.0
        if os.environ.get(TARGET_LATENCY_ENV):
            self.loop.target_latency = self.layout.stats(self.region, 2)
        self.loop.before_cycle = lambda: self._sync(inbox, world)
        self.loop.after_cycle = self._publish
        q = self.driver.read().q_rad
        self.loop.warm(q)  # every kernel the cycle calls, before the first timed one
        apply_process_settings(cfg.realtime)  # the switch interval, mlockall where configured
        if cfg.realtime.gc_freeze:
            freeze_garbage_collector()  # no full collection while the loop runs
        self._publish_state(q)
        inbox.thread.start()
        if os.environ.get(GIL_PROBE_ENV):
            threading.Thread(target=self._gil_probe, args=(cfg,), name="gil-probe", daemon=True).start()
        self.tell(ARMED)

    def _gil_probe(self, cfg) -> None:
        """Wake at GIL_PROBE_ENV's rate at SCHED_FIFO one below the control thread; the
        wake-up's lateness is the machine's plus the time the control thread held the
        interpreter lock."""
        from .realtime import sched_fifo, tight_timer_slack
        from .timing import Metronome

        sched_fifo(cfg.realtime, "GIL probe", below=1)
        tight_timer_slack()
        metro = Metronome(float(os.environ.get(GIL_PROBE_ENV) or 1000.0), self.layout.stats(self.region, 1))
        while not self.stop.is_set():
            metro.wait(self.stop)

    def _wait_for_go(self) -> None:
        """ARMED: the driver is active; cycling starts when the daemon says go."""
        while not self.stop.is_set():
            r = self.slots["inputs"].read(self.inputs_rec)
            if r is not None and (r["stop"] or r["go"]):
                if r["stop"]:
                    self.stop.set()
                return
            self.stop.wait(0.002)

    def _sync(self, inbox: _Inbox, world) -> None:
        """Before each cycle: the daemon's inputs, and a new workpiece, path or control law."""
        r = self.slots["inputs"].read(self.inputs_rec)
        loop = self.loop
        if r is not None:
            if r["stop"]:
                self.stop.set()
            loop.hold_shape = bool(r["hold"])
            loop.clock.cap = float(r["cap"])
        wp = inbox.take("workpiece")
        if wp is not None:
            loop.controller.use_workpiece(wp)
        path = inbox.take("path")
        if path is not None:
            loop.use_path(path)
        cc = inbox.take("control")
        if cc is not None:
            from ..preview.control import PreviewController

            loop.controller = PreviewController(world.arm, loop.controller.scene, cc)
            log.info("control process: the reloaded control law is in effect (kp %g /s, kv %g /s)",
                     cc.kp_per_s, cc.kv_per_s)

    def _publish(self) -> None:
        """After each cycle: the sample and the heartbeat, for the frame loop and the supervisor."""
        s = self.loop.sample
        self.cycles += 1
        if self.silent_after is not None:
            if self.silent_at is None:
                self.silent_at = s.t_mono + self.silent_after
            elif s.t_mono >= self.silent_at:
                if not self.silent_told:
                    self.silent_told = True
                    log.info("fault injection: the control process stops updating its arm slot "
                             "at monotonic %.6f s (%s)", s.t_mono, INJECT_SILENT_ENV)
                return
        r = self.arm_rec[0]
        r["t_mono"], r["t_path"], r["q"], r["qdot"], r["command"] = s.t_mono, s.t_path, s.q, s.qdot, s.command
        r["held"], r["rate"], r["error_m"] = s.held, s.rate, s.error_m
        r["lifecycle"] = LIFECYCLES.index(self.driver.state)
        r["unsafe_cycles"], r["cycles"] = self.loop.unsafe_cycles, self.cycles
        self.slots["arm"].write(self.arm_rec)

    def _publish_state(self, q, stopped_at: float = 0.0) -> None:
        r = self.arm_rec[0]
        r["t_mono"], r["q"] = time.monotonic(), q
        r["lifecycle"] = LIFECYCLES.index(self.driver.state)
        r["stopped_at"] = stopped_at
        self.slots["arm"].write(self.arm_rec)

    def _fail(self, code: int, message: str) -> None:
        log.error("%s (detected at monotonic %.6f s)", message, time.monotonic())
        self.tell(FAILED, int(code), message, time.monotonic())
        self.stop.set()

    def _shutdown(self, cfg) -> None:
        """The arm stopped (the loop's last act; again here if it never ran), the stop's time
        published, then the driver's deactivate and shutdown."""
        d = self.driver
        if d is None:
            return
        stopped = self.loop.stopped_at if self.loop is not None else None
        if stopped is None:
            try:
                d.stop()
            except HalError as e:
                log.error("driver %s: stop failed: %s", cfg.driver.name, e)
            stopped = time.monotonic()
        r = self.arm_rec[0]
        r["stopped_at"] = stopped
        r["lifecycle"] = LIFECYCLES.index(d.state)
        self.slots["arm"].write(self.arm_rec)
        for step in ("deactivate", "shutdown"):
            try:
                if step != "deactivate" or d.state is Lifecycle.ACTIVE:
                    getattr(d, step)()
            except HalError as e:
                log.error("driver %s: %s failed: %s", cfg.driver.name, step, e)
        if isinstance(d, Summarized):
            self._publish_summary(d, cfg.driver.name)

    def _publish_summary(self, d, name: str) -> None:
        """The driver's own figures into the ``driver`` slot, for the daemon's summary.json."""
        import json

        try:
            text = json.dumps(d.summary(), allow_nan=False)
        except (TypeError, ValueError) as e:
            log.error("driver %s: its summary is not JSON: %s", name, e)
            return
        rec = np.zeros(1, self.slots["driver"].dtype)
        if len(text.encode()) > DRIVER_JSON_BYTES:
            log.error("driver %s: its summary is %d bytes as JSON (at most %d): left out", name,
                      len(text.encode()), DRIVER_JSON_BYTES)
            return
        _put_text(rec[0], text, "json")
        self.slots["driver"].write(rec)


def _die_with_parent(parent_pid: int) -> None:
    """SIGTERM from the kernel when the daemon dies (Linux): the handler stops the arm; and
    leave now if it already has."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(0)


if __name__ == "__main__":
    code = child_main(sys.argv[1:])
    logging.shutdown()  # and leave without the interpreter's finalization (as the optimizer's)
    sys.stderr.flush()
    os._exit(code)
