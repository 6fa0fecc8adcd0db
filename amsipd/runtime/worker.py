"""The optimizer side of the daemon: one :class:`FrameOptimizer` frame per request, in a thread
(:class:`ThreadWorker`) or in a child process (:class:`ProcessWorker`, ``optimizer.isolation:
process``) so that its Python work does not hold the control thread's GIL.

Both take a request (path time, the actual configuration, the newest workpiece) without waiting,
publish their newest :class:`OptimizerResult` in the slot of a :class:`ResultBoard` (which the
control loop reads itself, in whatever process it runs: ``result_board``), and show that they
are alive (:meth:`health`): the daemon never waits on them, and one that dies, fails or stalls
past its bound is reported in bounded time.

The process worker shares one anonymous memory region with its child (:mod:`amsipd.runtime.shm`:
request, workpiece, GA parameters, heartbeat and status slots, each a seqlock), the result
board's region, and a pipe: a byte per request wakes the child, and the pipe's end is the
child's lifeline (:mod:`amsipd.runtime.child`). The child asks the kernel for SIGKILL when its
parent dies and ignores SIGINT and SIGTERM, so a signal to the whole process group (Ctrl-C,
``systemctl stop``) is handled by the daemon alone, which then ends the child itself.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import threading
import time
from typing import Protocol

import numpy as np

from ..core.model import Workpiece
from ..core.world import World, load_world
from ..errors import AmsipError, OptimizerError
from ..preview.pipeline import FramePlan, FrameOptimizer
from ..schema.robot_scene import GAConfig
from . import shm
from .child import Child, argv, child_logging, die_with_parent, parse_args
from .codec import (WorkpieceCapacity, get_text, pack_workpiece, put_text, unpack_workpiece,
                    workpiece_capacity, workpiece_dtype)
from .reseed import reseed
from .results import OptimizerResult, ResultBoard

log = logging.getLogger("amsipd.optimizer")

POLL_S = 0.05  # a worker's idle wake-up, and so its heartbeat period (s)
SLOW_FRAME_S = 0.15  # a frame longer than this is logged (half the shipped supervisor.optimizer_s)
# liveness is a heartbeat (a thread of the child's, or the worker thread's loop); progress is a
# new result: none for max(PROGRESS_MIN_S, PROGRESS_STALLS x supervisor.optimizer_s) while
# requests come is a fault. A slow frame is neither: frames of a few tenths of a second happen on
# a loaded machine, and a heartbeat that waited for the frame would call them a fault
PROGRESS_MIN_S = 2.0
PROGRESS_STALLS = 5
SLOW_LOG_EVERY_S = 10.0  # slow frames are summed up in one line at most this often


class SlowFrames:
    """Frames longer than SLOW_FRAME_S, logged as one line at most every SLOW_LOG_EVERY_S: the
    first at once, then how many and the longest since the last line (a run near the planner's
    searches can have several per second: one line each would bury the log)."""

    def __init__(self, clock=time.monotonic):
        self.clock, self.n, self.worst, self.worst_at, self.last_line = clock, 0, 0.0, 0.0, None

    def note(self, took_s: float, t_path_s: float) -> None:
        self.n += 1
        if took_s > self.worst:
            self.worst, self.worst_at = took_s, t_path_s
        now = self.clock()
        if self.last_line is not None and now - self.last_line < SLOW_LOG_EVERY_S:
            return
        log.warning("%d optimizer frame%s over %.2f s since the last such line, the longest "
                    "%.3f s at path time %.2f s", self.n, "" if self.n == 1 else "s",
                    SLOW_FRAME_S, self.worst, self.worst_at)
        self.n, self.worst, self.last_line = 0, 0.0, now


# Fault injection for the tests and bench/bench_faults.py: with this environment variable set to
# S, a worker's frame raises RuntimeError S seconds after the worker became ready.
INJECT_RAISE_ENV = "AMSIPD_INJECT_OPTIMIZER_RAISE_S"
# ... and with this one set to S, every frame of the child takes S seconds more (a slow or, for a
# large S, a hung optimizer)
INJECT_SLOW_ENV = "AMSIPD_INJECT_OPTIMIZER_SLOW_S"
STATE_STARTING, STATE_READY, STATE_FAILED = 0, 1, 2
MESSAGE_BYTES = 1000
GA_JSON_BYTES = 2048


def result_of(plan: FramePlan, seq: int, t_path_s: float, workpiece_version: int) -> OptimizerResult:
    b = plan.best
    nan = float("nan")
    return OptimizerResult(seq, time.monotonic(), t_path_s, np.asarray(plan.q_target, float).copy(),
                           plan.S, plan.S_reachable, nan if b is None else b.E,
                           nan if b is None else b.U, 0 if b is None else b.generation,
                           nan if b is None else b.mean_S, plan.eval_time_s, plan.source,
                           workpiece_version, _best_q(plan, len(plan.q_target)))


def _best_q(plan: FramePlan, n: int) -> np.ndarray:
    """The GA's best configuration at t* (rad), NaN while there is none."""
    return np.full(n, np.nan) if plan.best is None else np.asarray(plan.best.q, float).copy()


class OptimizerWorker(Protocol):
    """What the daemon needs of an optimizer worker (thread or process)."""

    last: OptimizerResult | None
    result_board: ResultBoard  # where each result is published (the control loop reads it)

    def start(self, stop: threading.Event, timeout_s: float) -> None: ...

    def spawn(self) -> None: ...

    def wait_ready(self, stop: threading.Event, timeout_s: float) -> None: ...

    def request(self, t_path_s: float, q_rad: np.ndarray, workpiece: Workpiece,
                targets: np.ndarray | None = None, epoch: int = 0) -> None: ...

    def latest(self) -> OptimizerResult | None: ...

    def health(self, now_s: float) -> str | None: ...

    def retune(self, ga_cfg: GAConfig) -> None: ...

    def stop(self, timeout_s: float = 0.5) -> None: ...


class InjectedFault(RuntimeError):
    """The optimizer fault asked for by INJECT_RAISE_ENV."""


def injection_deadline() -> float | None:
    """The monotonic time after which a frame raises InjectedFault (None: never)."""
    value = os.environ.get(INJECT_RAISE_ENV)
    return None if not value else time.monotonic() + float(value)


def check_injection(deadline: float | None) -> None:
    if deadline is not None and time.monotonic() >= deadline:
        log.info("fault injection: the optimizer raises at monotonic %.6f s (%s)", time.monotonic(),
                 INJECT_RAISE_ENV)
        raise InjectedFault(f"injected optimizer fault ({INJECT_RAISE_ENV})")


def warm_up(opt: FrameOptimizer) -> None:
    """One frame at the path's start, so that every kernel the frames use is loaded (or
    compiled) now and not in the first real frame."""
    sc = opt.world.scene
    q0 = opt.fitness(opt.ga.genes[:1], sc.path.target(opt.world.arm, 0.0)).q[0]
    opt.step(0.0, q0)


# --------------------------------------------------------------------------- thread


class ThreadWorker:
    """The frame optimizer in a thread of the daemon."""

    def __init__(self, world: World, ga_cfg: GAConfig | None, seed: int = 0, stall_s: float = 0.5,
                 results: ResultBoard | None = None):
        self.world, self.ga_cfg, self.seed, self.stall_s = world, ga_cfg, seed, stall_s
        self._own_board = results is None  # closed with the worker; else its owner closes it
        self.result_board = ResultBoard(world.arm.n) if results is None else results
        self.opt: FrameOptimizer | None = None
        self.first_request_s: float | None = None  # monotonic s of the first request
        self.last: OptimizerResult | None = None
        self.error: str | None = None
        self.heartbeat_s = time.monotonic()
        self._request: tuple | None = None
        self._pending_cfg: GAConfig | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="optimizer", daemon=True)

    def spawn(self) -> None:
        """Nothing to start ahead in a thread: :meth:`wait_ready` builds and warms the optimizer."""

    def wait_ready(self, stop: threading.Event, timeout_s: float = 60.0) -> None:
        self.start(stop, timeout_s)

    def start(self, stop: threading.Event, timeout_s: float = 60.0) -> None:
        self.opt = FrameOptimizer(self.world, self.ga_cfg, self.seed)
        warm_up(self.opt)
        self.heartbeat_s = time.monotonic()
        self._inject = injection_deadline()
        self._thread.start()

    def request(self, t_path_s: float, q_rad: np.ndarray, workpiece: Workpiece,
                targets: np.ndarray | None = None, epoch: int = 0) -> None:
        """``epoch`` counts the paths followed from their start: a new one re-seeds the GA."""
        if self.first_request_s is None:
            self.first_request_s = time.monotonic()
        self._request = (t_path_s, np.array(q_rad, float), workpiece,
                         None if targets is None else np.array(targets, float), epoch)
        self._wake.set()

    def latest(self) -> OptimizerResult | None:
        return self.last

    def retune(self, ga_cfg: GAConfig) -> None:
        self._pending_cfg = ga_cfg
        self._wake.set()

    def health(self, now_s: float) -> str | None:
        if self.error is not None:
            return f"the optimizer raised {self.error}"
        if self._thread.ident is not None and not self._thread.is_alive() and not self._stop.is_set():
            return "the optimizer thread ended"
        return _no_progress(self, now_s)

    def _loop(self) -> None:
        seq = epoch_seen = 0
        done = None
        while not self._stop.is_set():
            self._wake.wait(POLL_S)
            self._wake.clear()
            self.heartbeat_s = time.monotonic()
            try:
                cfg, self._pending_cfg = self._pending_cfg, None
                if cfg is not None:
                    self.opt.retune(cfg)
                req = self._request
                if req is None or req is done or self._stop.is_set():
                    continue
                done = req
                t_path, q, wp, targets, epoch = req
                check_injection(self._inject)
                self.opt.use_workpiece(wp)
                if epoch != epoch_seen and targets is not None:
                    epoch_seen = epoch
                    reseed(self.opt, targets[1])
                seq += 1
                self.last = result_of(self.opt.step(t_path, q, targets), seq, t_path, wp.version)
                self.result_board.publish(self.last)
                self.heartbeat_s = time.monotonic()
            except Exception as e:  # reported through health(); the daemon stops the arm
                self.error = f"{type(e).__name__}: {e}"
                return

    def stop(self, timeout_s: float = 0.5) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.ident is not None:
            self._thread.join(timeout_s)
        if self._own_board and not self._thread.is_alive():
            self.result_board.close()


# --------------------------------------------------------------------------- process


def process_slots(n: int, m: int, cap: WorkpieceCapacity) -> shm.Slots:
    """The layout of the region a ProcessWorker shares with its child, written once: ``n``
    joints, task dimension ``m``, the workpiece's capacity (the result has a region of its own,
    :class:`ResultBoard`)."""
    f8 = "f8"
    return shm.Slots({
        "request": shm.record_dtype(("seq", "i8"), ("t_path_s", f8), ("q_rad", f8, (n,)),
                                    ("workpiece_version", "i8"), ("has_targets", "i8"),
                                    ("epoch", "i8"),
                                    ("targets_m", f8, (3, m))),
        "workpiece": workpiece_dtype(cap, field=False),  # the GA needs the band grid only
        "ga": shm.record_dtype(("length", "i8"), ("json", "u1", (GA_JSON_BYTES,))),
        "beat": shm.record_dtype(("heartbeat_s", f8)),  # the child's heartbeat thread only
        "status": shm.record_dtype(("state", "i8"), ("heartbeat_s", f8), ("length", "i8"),
                                   ("message", "u1", (MESSAGE_BYTES,))),
    })


class ProcessWorker:
    """The frame optimizer in a child process (``python -m amsipd.runtime.optimizer_process``).

    Parameters: ``scene`` the scene name or path the child loads; ``ga_cfg``; ``n`` the joint
    count; ``workpiece`` the first workpiece; ``capacity`` the shared memory's for workpieces
    (default: :func:`amsipd.runtime.codec.workpiece_capacity` of the first); ``stall_s`` how long
    the child may show no life before :meth:`health` reports it.
    """

    def __init__(self, scene: str, ga_cfg: GAConfig | None, n: int, workpiece: Workpiece,
                 seed: int = 0, stall_s: float = 0.5, capacity: WorkpieceCapacity | None = None,
                 m: int = 2, results: ResultBoard | None = None):
        self.scene, self.ga_cfg, self.n, self.seed, self.stall_s = scene, ga_cfg, n, seed, stall_s
        self.m = m
        self.capacity = capacity or workpiece_capacity(workpiece)
        self.slots = process_slots(n, m, self.capacity)
        self.region = shm.SharedRegion(self.slots.size)
        self._own_board = results is None  # closed with the worker; else its owner closes it
        self.result_board = ResultBoard(n) if results is None else results
        self._results = self.result_board.reader()
        self.req, self.wp, self.ga, self.status, self.beat = (
            self.slots.slot(self.region, k) for k in ("request", "workpiece", "ga", "status", "beat"))
        self._beat_out = np.zeros(1, self.beat.dtype)
        self._req_rec = np.zeros(1, self.req.dtype)
        self._wp_rec = np.zeros(1, self.wp.dtype)
        self._status_out = np.zeros(1, self.status.dtype)
        self._wp_version = -1
        self._workpiece = workpiece
        self._seq = 0
        self.first_request_s: float | None = None  # monotonic s of the first request
        self.last: OptimizerResult | None = None
        self.child = Child("the optimizer process", "amsipd.runtime.optimizer_process")
        self._stopping = False
        self._ready = False

    # -- start -----------------------------------------------------------------------------------
    def start(self, stop: threading.Event, timeout_s: float = 60.0) -> None:
        """Start the child and wait (at most ``timeout_s``, or until ``stop`` is set) until it has
        loaded its kernels. Raises OptimizerError naming what went wrong."""
        self.spawn()
        self.wait_ready(stop, timeout_s)

    def spawn(self) -> None:
        """Start the child and return at once; :meth:`wait_ready` waits for it to have loaded
        its kernels (the daemon starts its other parts meanwhile). Raises OptimizerError."""
        self._put_workpiece(self._workpiece)
        c = self.capacity
        args = argv(scene=self.scene, ga_json=self.ga_cfg.model_dump_json() if self.ga_cfg else "",
                    seed=self.seed, n=self.n, m=self.m, fd=self.region.fd, size=self.region.size,
                    results_fd=self.result_board.fd, results_size=self.result_board.size,
                    wake_fd=self.child.lifeline_fd(), caps=f"{c.polygon},{c.boxes},{c.cells}",
                    parent=os.getpid())
        try:
            self.child.start(args, (self.region.fd, self.result_board.fd))
        except OSError as e:
            raise OptimizerError(f"the optimizer process did not start: {e}") from None

    @property
    def proc(self):
        """The child's process (None before :meth:`spawn`)."""
        return self.child.proc

    def wait_ready(self, stop: threading.Event, timeout_s: float = 60.0) -> None:
        """Wait until the spawned child is READY, at most ``timeout_s`` from its spawn or until
        ``stop`` (see :meth:`start`)."""
        t_end = self.child.t_spawn_s + timeout_s
        while True:
            st = self.status.read(self._status_out)
            if st is not None and st["state"] == STATE_READY:
                self._ready = True
                return
            why = self._start_problem(st, t_end)
            if why is not None or stop.is_set():
                self.stop(0.5)
                raise OptimizerError(why or "start-up interrupted (stop requested)")
            stop.wait(0.02)

    def _start_problem(self, st, t_end: float) -> str | None:
        if st is not None and st["state"] == STATE_FAILED:
            return f"the optimizer process failed to start: {get_text(st)}"
        ended = self.child.ended()
        if ended is not None:
            return f"the optimizer process ended during start-up ({ended})"
        if time.monotonic() > t_end:
            return ("the optimizer process did not finish loading in time (a cold numba cache "
                    "compiles for a minute: run `amsipd warm-up` once, or raise "
                    "supervisor.start_timeout_s)")
        return None

    # -- requests and results --------------------------------------------------------------------
    def _put_workpiece(self, wp: Workpiece) -> None:
        try:
            pack_workpiece(wp, self._wp_rec, "the optimizer process")
        except AmsipError as e:
            raise OptimizerError(str(e)) from None
        self.wp.write(self._wp_rec)
        self._wp_version = wp.version

    def request(self, t_path_s: float, q_rad: np.ndarray, workpiece: Workpiece,
                targets: np.ndarray | None = None, epoch: int = 0) -> None:
        """Hand the child a new frame; never waits (a child that lags misses the wake-up byte
        and takes the newest request when it comes back). A new ``epoch`` re-seeds its GA."""
        if workpiece.version != self._wp_version:
            self._put_workpiece(workpiece)
        if self._seq == 0:
            self.first_request_s = time.monotonic()
        self._seq += 1
        r = self._req_rec[0]
        r["seq"], r["t_path_s"], r["q_rad"], r["workpiece_version"] = (
            self._seq, t_path_s, q_rad, workpiece.version)
        r["has_targets"], r["epoch"] = targets is not None, epoch
        if targets is not None:
            r["targets_m"] = targets
        self.req.write(self._req_rec)
        self.child.wake()

    def latest(self) -> OptimizerResult | None:
        """The newest result (for one polling thread: the frame loop's; other threads read
        ``last``, the control loop reads the result board itself)."""
        self.last = self._results()
        return self.last

    def retune(self, ga_cfg: GAConfig) -> None:
        """New GA parameters for the child, applied at its next frame."""
        data = ga_cfg.model_dump_json()
        if len(data.encode()) > GA_JSON_BYTES:
            raise OptimizerError(f"optimizer.ga is {len(data.encode())} bytes as JSON (at most "
                                 f"{GA_JSON_BYTES})")
        rec = np.zeros(1, self.ga.dtype)
        put_text(rec[0], data, "json")
        self.ga.write(rec)
        self.ga_cfg = ga_cfg

    # -- health and stop -------------------------------------------------------------------------
    def health(self, now_s: float) -> str | None:
        """None while the child runs and shows life; else what is wrong (one line)."""
        if self.child.proc is None:
            return "the optimizer process was not started"
        ended = self.child.ended()
        if ended is not None:
            return f"the optimizer process ended ({ended})"
        st = self.status.read(self._status_out)
        if st is None:
            return None
        if st["state"] == STATE_FAILED:
            return f"the optimizer process failed: {get_text(st)}"
        b = self.beat.read(self._beat_out)
        life = max(float(st["heartbeat_s"]), 0.0 if b is None else float(b["heartbeat_s"]))
        age = now_s - life
        if age > self.stall_s:
            return f"the optimizer process has shown no life for {age:.2f} s (limit {self.stall_s} s)"
        return _no_progress(self, now_s)

    def stop(self, timeout_s: float = 0.5, kill_wait_s: float = 1.0) -> None:
        """End the child: close its lifeline, wait ``timeout_s``, then SIGKILL and wait up to
        ``kill_wait_s``. Idempotent."""
        if self._stopping:
            return
        self._stopping = True
        self.child.close_lifeline()
        if not self._ready:
            # still loading (another part failed to start): it has computed nothing, holds only
            # our memory, and reads its lifeline only once loaded
            self.child.kill(kill_wait_s)
        self.child.stop(timeout_s, kill_wait_s)
        self.req = self.wp = self.ga = self.status = self.beat = None
        self.region.close()
        if self._own_board:
            self.result_board.close()


def _no_progress(worker, now_s: float) -> str | None:
    """A worker that shows life but has produced no result for progress_s while requests came:
    its frames take too long or it hangs in Python (a slow frame alone is not a fault: the
    control loop holds the shape once the result is older than loop.optimizer_stale_s)."""
    since = worker.first_request_s if worker.last is None else worker.last.t_done_s
    if since is None:
        return None
    limit = max(PROGRESS_MIN_S, PROGRESS_STALLS * worker.stall_s)
    age = now_s - since
    if age > limit:
        return (f"the optimizer has produced no result for {age:.2f} s while it was asked every "
                f"frame (limit {limit:g} s): its frames take too long, or it hangs")
    return None


def make_worker(isolation: str, world: World, scene: str, ga_cfg: GAConfig | None,
                workpiece: Workpiece | None = None, seed: int = 0, stall_s: float = 0.5,
                capacity: WorkpieceCapacity | None = None,
                results: ResultBoard | None = None) -> OptimizerWorker:
    """The worker for ``optimizer.isolation``; ``workpiece`` the first one it will get (default
    the scene's), ``capacity`` the shared memory's for workpieces (default: the first's),
    ``results`` the board its results go to (default: one of its own)."""
    if isolation == "process":
        wp = workpiece or world.scene.workpiece
        # the frames' targets are the task's x_d (arm.target_w wide: m for a position task)
        return ProcessWorker(scene, ga_cfg, world.arm.n, wp, seed, stall_s,
                             capacity or workpiece_capacity(wp, world.scene.workpiece), m=world.arm.target_w,
                             results=results)
    return ThreadWorker(world, ga_cfg, seed, stall_s, results)


# --------------------------------------------------------------------------- the child


def child_main(args: list[str]) -> int:
    """The child process of a ProcessWorker (``python -m amsipd.runtime.optimizer_process``)."""
    a = parse_args("amsipd.runtime.optimizer_process", args, ("--scene", "--ga-json", "--caps"),
                   ("--seed", "--n", "--m", "--fd", "--size", "--results-fd", "--results-size",
                    "--wake-fd", "--parent"))
    die_with_parent(a.parent, signal.SIGKILL)
    child_logging("amsipd.optimizer[child]")
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)  # the daemon ends this process, not the group's signal
    region = shm.SharedRegion.attach(a.fd, a.size)
    board = ResultBoard.attach(a.n, a.results_fd, a.results_size)
    slots = process_slots(a.n, a.m, WorkpieceCapacity(*(int(c) for c in a.caps.split(","))))
    status = slots.slot(region, "status")
    st = np.zeros(1, status.dtype)

    def tell(state: int, message: str = "") -> None:
        st[0]["state"], st[0]["heartbeat_s"] = state, time.monotonic()
        put_text(st[0], message)
        status.write(st)

    tell(STATE_STARTING)
    try:
        ga_cfg = GAConfig.model_validate_json(a.ga_json) if a.ga_json else None
        opt = FrameOptimizer(load_world(a.scene), ga_cfg, a.seed)
        _serve(opt, slots, region, board, a.wake_fd, tell)
    except Exception as e:
        tell(STATE_FAILED, f"{type(e).__name__}: {e}")
        import traceback

        traceback.print_exc()
        return 1
    return 0


def _start_heartbeat(beat: shm.Slot) -> None:
    """A thread that shows the process is alive every POLL_S, whatever a frame takes (it needs
    the interpreter lock for a moment only; a SIGSTOPped or dead process stops it)."""
    rec = np.zeros(1, beat.dtype)

    def run():
        while True:
            rec[0]["heartbeat_s"] = time.monotonic()
            beat.write(rec)
            time.sleep(POLL_S)

    threading.Thread(target=run, name="heartbeat", daemon=True).start()


def _serve(opt: FrameOptimizer, slots: shm.Slots, region: shm.SharedRegion, board: ResultBoard,
           wake_fd: int, tell) -> None:
    """The child's loop: wait for a wake-up byte (or POLL_S), show life, apply new GA
    parameters, and answer the newest request into the result board; end of file on the pipe
    ends it."""
    req, wps, gas = (slots.slot(region, k) for k in ("request", "workpiece", "ga"))
    req_out, wp_out, ga_out = (np.zeros(1, s.dtype) for s in (req, wps, gas))
    w = wps.read(wp_out)
    if w is not None:
        opt.use_workpiece(unpack_workpiece(w, copy=True))
    warm_up(opt)
    tell(STATE_READY)
    _start_heartbeat(slots.slot(region, "beat"))
    inject = injection_deadline()
    slow = float(os.environ.get(INJECT_SLOW_ENV) or 0.0)
    done_seq, ga_seen, out_seq, epoch_seen = 0, 0, 0, 0
    slow_frames = SlowFrames()
    while True:
        ready, _, _ = select.select([wake_fd], [], [], POLL_S)
        if ready and not os.read(wake_fd, 4096):
            return  # the daemon closed the pipe or is gone
        tell(STATE_READY)
        if gas.count != ga_seen:
            g = gas.read(ga_out)
            if g is not None:
                ga_seen = gas.count
                opt.retune(GAConfig.model_validate_json(get_text(g, "json")))
        r = req.read(req_out)
        if r is None or int(r["seq"]) == done_seq:
            continue
        version = int(r["workpiece_version"])
        if version != opt.workpiece.version:
            w = wps.read(wp_out)
            if w is None or int(w["version"]) != version:
                continue  # the workpiece is being written: take the request at the next wake-up
            opt.use_workpiece(unpack_workpiece(w, copy=True))
        done_seq = int(r["seq"])
        t_path, q = float(r["t_path_s"]), np.array(r["q_rad"])
        targets = np.array(r["targets_m"]) if r["has_targets"] else None
        if int(r["epoch"]) != epoch_seen and targets is not None:
            epoch_seen = int(r["epoch"])
            reseed(opt, targets[1])
        check_injection(inject)
        t_step = time.monotonic()
        if slow:
            time.sleep(slow)
        plan = opt.step(t_path, q, targets)
        took = time.monotonic() - t_step
        if took > SLOW_FRAME_S:  # the heartbeat waits for it: say what took the time
            slow_frames.note(took, t_path)
        out_seq += 1
        board.publish(result_of(plan, out_seq, t_path, version))
