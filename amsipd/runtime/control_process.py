"""The control loop in a process of its own (``loop.control_isolation: process``): the path
clock, the compiled control step, the safety layer's check, the driver's read and write, and
nothing else, at SCHED_FIFO, sharing no interpreter lock with the frame loop, perception,
telemetry or the viewing.

This is the daemon's side, :class:`ControlProcess` (a
:class:`amsipd.runtime.control_worker.ControlWorker`); the child's is
:mod:`amsipd.runtime.control_child`. The two share one anonymous memory region
(:mod:`amsipd.runtime.shm`) of seqlock slots, one writer each:

- daemon -> control: ``inputs`` (go, stop, hold, the path clock's cap; read every cycle),
  ``workpiece`` (band grid and the safety layer's distance field), ``path`` (the camera's hand
  path) and ``control`` (the control law's configuration after a reload), each with a version;
- control -> daemon: ``arm`` (the sample the frame loop reads: q, qdot, command, path time,
  the driver's lifecycle, written every cycle: its time is the heartbeat), ``status`` (armed,
  running, failed with an exit code and the fault's line, stopped), ``driver`` (the driver's
  own figures after its shutdown) and the loop's cycle statistics
  (:class:`amsipd.runtime.timing.CycleStats` in the region).

The child also maps the optimizer's result board (:class:`amsipd.runtime.results.ResultBoard`)
and reads the newest result itself, every cycle: nothing in the daemon relays it.

The lifeline pipe (:class:`amsipd.runtime.child.Child`) wakes the child's inbox thread when a
workpiece, path or control configuration is new; its end of file (the daemon is gone) stops the
arm and ends the child, as does SIGTERM, which the kernel also sends when the daemon dies. A
SIGTERM or SIGINT to the whole process group stops the arm at once from the child's side too,
then the child waits for the daemon to end it. A child that dies or stops cycling is the
supervisor's fault like any other (exit 7): the daemon kills it, so that the driver's and the
servo's watchdogs stop the arm and nothing resumes later with an old command.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
import time

import numpy as np

from ..core.model import HandPath, Workpiece
from ..errors import AmsipError
from . import shm
from .child import Child, leave
from .codec import WorkpieceCapacity, get_text, pack_path, pack_workpiece, put_text
from .control_common import StartError
from .control_loop import ArmSample
from .control_shm import (ARMED, CONTROL_JSON_BYTES, FAILED, INJECT_SILENT_ENV, LIFECYCLES,  # noqa: F401
                          STOPPED, Layout, arm_codec, child_argv, parse_child_args)
from .exits import Exit
from .results import ResultBoard
from .timing import GIL_PROBE_ENV  # noqa: F401  (the bench's name for it, here since it began)

log = logging.getLogger("amsipd")

# --------------------------------------------------------------------------- the daemon's side


class _Event:
    """``first_cycle`` of the process, as a threading.Event reads."""

    def __init__(self, test):
        self._test = test

    def is_set(self) -> bool:
        return self._test()


class ControlProcess:
    """The control loop in a child process, seen from the daemon. Parameters: ``cfg`` the
    daemon's configuration (the child validates it again), ``world`` its scene, ``controller``
    a daemon-side PreviewController (its scene is what the frame loop evaluates on; it never
    commands), ``q_start`` the start shape for a driver that can be placed, ``stats_capacity``
    cycles of statistics kept, ``results`` the optimizer's result board (the child reads it),
    ``capacity`` the shared memory's for workpieces."""

    shutdown_s = 3.0  # the child's driver shutdown (1.5 s), then SIGKILL and its wait
    driver = None  # the driver lives in the child

    def __init__(self, cfg, world, controller, q_start: np.ndarray, stats_capacity: int,
                 config_file: str, results: ResultBoard, capacity: WorkpieceCapacity):
        self.cfg, self.world, self.controller = cfg, world, controller
        self.path = world.scene.path
        self.driver_name = cfg.driver.name
        self.results = results
        self.layout = Layout(world.arm.n, world.arm.m, capacity.polygon, capacity.boxes,
                             capacity.cells, int(stats_capacity))
        self.slots = self.layout.slots()
        self.region = shm.SharedRegion(self.layout.size())
        self._slot = {k: self.slots.slot(self.region, k) for k in self.slots.dtypes}
        self._rec = {k: np.zeros(1, s.dtype) for k, s in self._slot.items()}
        self._arm_codec = arm_codec(world.arm.n)
        self.stats = self.layout.stats(self.region, 0)
        self.gil_stats = self.layout.stats(self.region, 1)
        self.latency_stats = self.layout.stats(self.region, 2)
        self.q_start = np.asarray(q_start, float)
        self.config_file = config_file
        self.child = Child("the control process", "amsipd.runtime.control_process")
        self._hold, self._cap, self._go, self._stop = True, 0.0, False, False
        # the inputs slot has one writer at a time: the frame thread (hold, cap), the main thread
        # (go, a stop) and the thread that judged a fault (its stop) each write it whole
        self._inputs_lock = threading.Lock()
        self.first_cycle = _Event(lambda: self._arm_read() is not None and int(self._arm["cycles"]) > 0)
        self._arm = None
        self._path_version = 0
        self._control_version = 0
        self._stopping = False

    @property
    def proc(self):
        return self.child.proc

    # -- start -------------------------------------------------------------------------------
    def spawn(self) -> None:
        """Start the child and return at once (the daemon starts its other parts while the child
        loads its kernels); :meth:`wait_armed` then waits for it. Raises StartError (.code)."""
        self.use_workpiece(self.world.scene.workpiece, force=True)
        self._put_inputs()
        args = child_argv(self.cfg.model_dump_json(), self.config_file, self.q_start,
                          self.layout.args(), self.region.fd, self.region.size,
                          self.child.lifeline_fd(), os.getpid(),
                          f"{self.results.fd},{self.results.size}")
        try:
            self.child.start(args, (self.region.fd, self.results.fd))
        except OSError as e:
            raise StartError(Exit.LOOP, f"the control process did not start: {e}") from None

    def wait_armed(self, stop: threading.Event, timeout_s: float) -> None:
        """Wait until the spawned child is ARMED (the driver configured and activated, the
        kernels loaded), at most ``timeout_s`` from its spawn or until ``stop``. Raises
        StartError with the exit code to use (3: the driver did not start) and the child's
        line."""
        t_end = self.child.t_spawn_s + timeout_s
        while True:
            st = self._status()
            if st is not None and int(st["state"]) == ARMED:
                return
            if st is not None and int(st["state"]) in (FAILED, STOPPED):
                self._end(0.5)
                raise StartError(int(st["code"]) or Exit.DRIVER_START, get_text(st))
            ended = self.child.ended()
            if ended is not None:
                raise StartError(Exit.LOOP, f"the control process ended during start-up ({ended})")
            if stop.is_set():
                self._end(0.5)
                raise StartError(Exit.OK, "start-up interrupted (stop requested)")
            if time.monotonic() > t_end:
                self._end(0.5)
                raise StartError(Exit.LOOP, "the control process did not arm in time (a cold numba "
                                 "cache compiles for a minute: run `amsipd warm-up` once, or raise "
                                 "supervisor.start_timeout_s)")
            stop.wait(0.02)

    def go(self) -> None:
        """Start cycling (after the daemon's own start-up): the child's first cycle follows."""
        self._go = True
        self._put_inputs()

    def armed_q(self) -> np.ndarray | None:
        """The arm's configuration the child read when it armed (rad)."""
        a = self._arm_read()
        return None if a is None else np.array(a["q"])

    # -- what the frame loop hands over -------------------------------------------------------
    def _put_inputs(self) -> None:
        with self._inputs_lock:
            r = self._rec["inputs"][0]
            r["go"], r["stop"], r["hold"], r["cap"] = self._go, self._stop, self._hold, self._cap
            self._slot["inputs"].write(self._rec["inputs"])

    def hold(self, held: bool) -> None:
        """Hold the arm still (the shape held, the path clock capped at 0), or let it go."""
        self._hold, self._cap = bool(held), 0.0 if held else 1.0
        self._put_inputs()

    def use_workpiece(self, wp: Workpiece, force: bool = False) -> None:
        """The safety layer's workpiece from the next cycle on (the frame loop's copy too)."""
        if not force and wp.version == self.controller.scene.workpiece.version:
            return
        self.controller.use_workpiece(wp)
        pack_workpiece(wp, self._rec["workpiece"], "the control process")
        self._slot["workpiece"].write(self._rec["workpiece"])
        self.child.wake()

    def use_path(self, path: HandPath | None, restart: bool = False) -> int:
        """Follow ``path`` from the next cycle on (None: idle; ``restart``: from path time 0,
        see :meth:`ControlLoop.use_path`); the order's version, which the samples carry."""
        self._path_version += 1
        pack_path(path, self._path_version, self._rec["path"], restart)
        self._slot["path"].write(self._rec["path"])
        if path is not None:
            self.path = path
        self.child.wake()
        return self._path_version

    def set_controller(self, controller) -> None:
        """A reload's control law (gains, margins) from the next cycle on."""
        self.controller = controller
        data = controller.cfg.model_dump_json()
        if len(data.encode()) > CONTROL_JSON_BYTES:
            raise AmsipError(f"the control section is {len(data.encode())} bytes as JSON (at most "
                             f"{CONTROL_JSON_BYTES})")
        self._control_version += 1
        r = self._rec["control"][0]
        r["version"] = self._control_version
        put_text(r, data, "json")
        self._slot["control"].write(self._rec["control"])
        self.child.wake()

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
    def sample(self) -> ArmSample | None:
        """The newest ArmSample (None before the first cycle)."""
        a = self._arm_read()
        if a is None or int(a["cycles"]) == 0:
            return None
        return self._arm_codec.unpack(a)

    @property
    def lifecycle(self) -> str:
        a = self._arm_read()
        return "?" if a is None else LIFECYCLES[int(a["lifecycle"])].value

    @property
    def stopped_at(self) -> float | None:
        a = self._arm_read()
        return None if a is None or not a["stopped_at"] > 0 else float(a["stopped_at"])

    def failure(self) -> tuple[int, str, float] | None:
        """(exit code, the fault's line, monotonic time of its detection) of a fault the child
        detected (a driver fault, a stale state, the path tolerance); None otherwise."""
        st = self._status()
        if st is None or int(st["state"]) != FAILED:
            return None
        return int(st["code"]), get_text(st), float(st["detected_s"])

    def driver_summary(self) -> dict:
        """The driver's own figures (:class:`hal.Summarized`), which the child writes after the
        driver's shutdown; {} for a driver without them, or before."""
        r = self._slot["driver"].read(self._rec["driver"])
        if r is None or int(r["length"]) == 0:
            return {}
        try:
            out = json.loads(get_text(r, "json"))
        except ValueError as e:
            log.error("driver %s: its summary did not read back: %s", self.driver_name, e)
            return {}
        return out if isinstance(out, dict) else {}

    def stopped_by_signal(self) -> str | None:
        """The child's line when a signal to it alone stopped the arm (a stop request)."""
        st = self._status()
        return get_text(st) if st is not None and int(st["state"]) == STOPPED and not self._stop else None

    def health(self, now_s: float, stall_s: float) -> str | None:
        """None while the child runs and cycles; else what is wrong (one line). A child that no
        longer cycles is killed at once: it cannot stop the arm, and must not resume."""
        if self.child.proc is None:
            return "the control process was not started"
        ended = self.child.ended()
        if ended is not None:
            return (f"the control process ended ({ended}); the arm is stopped by its driver's and "
                    "servo's watchdogs")
        a = self._arm_read()
        if a is None or int(a["cycles"]) == 0 or self.stopped_at is not None:
            return None
        age = now_s - float(a["t_mono"])
        if age > stall_s:
            # a child that still cycles but stopped telling (its slot not updated) takes the stop
            # at its next cycle; a stopped one (SIGSTOP) cannot, and is killed now, so that the
            # driver's and the servo's watchdogs stop the arm and it never resumes
            self.request_stop()
            stopped = self.child.stopped()
            if stopped:
                self.child.kill()
            return (f"the control process has not reported a cycle for {age:.2f} s (limit "
                    f"supervisor.control_s = {stall_s:g} s): "
                    + ("it is stopped (SIGSTOP?): killed, the arm is stopped by its driver's and "
                       "servo's watchdogs" if stopped else "told to stop the arm"))
        return None

    def healthy(self, now_s: float, stall_s: float) -> bool:
        """Cycling within ``stall_s`` (what WATCHDOG=1 stands for)."""
        a = self._arm_read()
        return a is not None and self.child.running() and int(a["cycles"]) > 0 and \
            now_s - float(a["t_mono"]) <= stall_s

    # -- stop ---------------------------------------------------------------------------------
    def request_stop(self) -> None:
        """Zero velocity at the child's next cycle, then its driver's shutdown and its exit."""
        self._stop = True
        self._put_inputs()
        self.child.wake()

    def wait_stopped(self, timeout_s: float) -> None:
        """Until the child reports the arm stopped, at most ``timeout_s`` (a line past it)."""
        if not self.first_cycle.is_set():
            return
        t_end = time.monotonic() + timeout_s
        while self.stopped_at is None and time.monotonic() < t_end:
            if not self.child.running():
                break
            time.sleep(0.002)
        if self.stopped_at is None:
            log.error("the control process did not report the arm stopped within %.1f s", timeout_s)

    def threads_left(self) -> list[str]:
        return []  # its threads are the child's

    def stop(self) -> None:
        """Ask the child to stop the arm and leave, wait 1.5 s (its driver's shutdown), then
        SIGKILL. Idempotent."""
        self._end(1.5)

    def _end(self, timeout_s: float) -> None:
        if self._stopping:
            return
        self._stopping = True
        self.request_stop()
        self.child.stop(timeout_s, kill_wait_s=1.0)


if __name__ == "__main__":  # the child: python -m amsipd.runtime.control_process
    from amsipd.runtime.control_child import child_main

    leave(child_main(sys.argv[1:]))
