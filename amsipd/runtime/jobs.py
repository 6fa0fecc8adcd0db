"""Jobs while the daemon runs: the queue, one job at a time, and each job's lifecycle

    queued -> approaching -> tracking -> done | cancelled | failed

- A submit (the wire's thread, :mod:`amsipd.runtime.job_wire`) is parsed and checked whole in
  this module's own thread (:mod:`amsipd.runtime.job_checks`, tenths of a second), never in a
  loop; an accepted job waits in the queue (``jobs.queue`` at most).
- The frame loop calls :meth:`JobManager.frame` every frame (cheap: no check, no I/O but a
  log line at a change): with no job running it starts the next one, the approach first (a
  straight segment from where the TCP is to the path's start at ``jobs.approach_speed_m_s``,
  :mod:`amsipd.runtime.job_paths`), then the path itself, each a path order to the control loop
  from path time 0; a phase ends once the control loop has followed its order to the end. With
  nothing to do it orders idle: the control loop commands zero velocity, its safety checks and
  the supervisor's watch go on.
- A cancel brakes the hand along the path it follows (the path cut where a braking at the path
  clock's corner deceleration stops it: its corner braking slows the hand into the new end),
  then the job ends cancelled and the next one starts, or the arm idles.
- A fault ends the service as without jobs: :meth:`JobManager.finish` marks the running job
  failed with the fault's exit code and line.

Every status is a :class:`amsipd.schema.job.JobStatus`; times are ``time.monotonic()``.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from ..core.model import HandPath, Workpiece
from ..errors import AmsipError
from ..schema.job import ENDED_KEPT, WHERE, JobsConfig, JobStatus, idle_status, parse_job
from .exits import Exit
from .job_checks import Checked, approach_problems, check_job
from .job_paths import approach_path, brake_time, cut_path, hand_pose, path_pose

log = logging.getLogger("amsipd")

SETTLE_S = 0.15  # a phase ends this long (path time) after its path's end: the hand has stopped
# ... and an approach once the hand is this near the path's start (the path then starts on it),
# or at the latest SETTLE_MAX_S after its end
SETTLE_M = 0.1e-3
SETTLE_MAX_S = 2.0
SUBMITS_WAITING = 16  # submits waiting for the check thread; beyond, refused at once
RECHECK_M = 0.005  # a hand this far from where a job's approach was checked: checked again


@dataclasses.dataclass(eq=False)
class Entry:
    """One job as the daemon keeps it."""

    id: str
    name: str
    checked: Checked | None  # None: the scene's own path, adopted as the first job
    path: HandPath
    submitted_t: float
    state: str = "queued"
    started_t: float | None = None
    tracking_t: float | None = None  # when the path itself began (after the approach)
    ended_t: float | None = None
    exit_code: int | None = None
    reason: str | None = None
    cancel_requested: bool = False
    approach: HandPath | None = None
    phase: HandPath | None = None  # the path followed now (the approach, the path, a cut one)
    version: int = -1  # the control loop's order of ``phase``
    cut: bool = False  # the phase was cut short by a cancel
    t_s: float = 0.0  # the newest sample's path time in this phase
    S_min: float = float("inf")  # the daemon's own S of the actual arm over the job
    approach_S_min: float = float("inf")
    recorder: object = None  # the job's records (amsipd.runtime.job_records), with --out
    checked_from: object = None  # where its approach was checked from (position m)
    rechecking: bool = False  # its approach is being checked again from where the hand is


class JobManager:
    """The daemon's jobs. ``world`` the scene (its arm and first workpiece), ``control`` the
    control side (:class:`amsipd.runtime.control_worker.ControlWorker`: ``use_path`` and
    ``sample``), ``cfg`` the ``jobs:`` section, ``accel_m_s2`` the cancel's braking
    (tracking.corner_accel_m_s2), ``workpiece`` a callable giving the workpiece in use,
    ``recorder`` a callable (entry) -> the job's records or None, ``on_end`` called with the
    entry when a job ends (``--exit-after-job``), ``use_workpiece(wp | None)`` puts a job's own
    workpiece in use while it runs (None: the camera's again)."""

    def __init__(self, world, control, cfg: JobsConfig, accel_m_s2: float,
                 workpiece: Callable[[], Workpiece], recorder=None, on_end=None,
                 clock=time.monotonic, use_workpiece=None):
        self.world, self.control, self.cfg = world, control, cfg
        self.use_workpiece = use_workpiece
        self.accel_m_s2 = accel_m_s2
        self.workpiece, self.recorder, self.on_end, self.clock = workpiece, recorder, on_end, clock
        self._lock = threading.Lock()
        self.running: Entry | None = None
        self.queue: collections.deque[Entry] = collections.deque()
        self.ended: collections.deque[Entry] = collections.deque(maxlen=ENDED_KEPT)
        self.counts = {"done": 0, "cancelled": 0, "failed": 0, "refused": 0}
        self._next_id = 1
        self._idle_version: int | None = None  # the idle order in force (None: none)
        self._submits: queue.Queue = queue.Queue(SUBMITS_WAITING)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._check_loop, name="jobs", daemon=True)
        self.error: str | None = None  # the check thread raised (a bug): said by health()
        self.closing: list = []  # the ended jobs' records, writing their last rows
        self.epoch = 0  # paths ordered from their start: the optimizer re-seeds at a new one

    # ------------------------------------------------------------------ start and stop
    def start(self, first_path: HandPath | None) -> None:
        """Before the loops run: the scene's path as the first job (already the control loop's
        path, order 0), or idle (None: ``--idle``)."""
        if first_path is None:
            self._idle_version = self.control.use_path(None)
        else:
            now = self.clock()
            e = self._new(self.world.config.scene.name, None, first_path, now)
            e.state, e.started_t, e.tracking_t = "tracking", now, now
            e.phase, e.version = first_path, 0
            self.running = e
            self._open_records(e)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        try:
            self._submits.put_nowait(None)
        except queue.Full:
            pass

    def health(self) -> str | None:
        return None if self.error is None else f"the job thread raised {self.error}"

    def finish(self, exit_code: int, fault: str | None, why: str) -> None:
        """At the service's end: the running job failed with ``exit_code`` and the ``fault``'s
        line (None: a clean stop, ``why``: it is cancelled), the queued ones cancelled."""
        self.stop()
        with self._lock:
            e = self.running
            if e is not None:
                if fault is not None:
                    self._end(e, "failed", fault, int(exit_code))
                else:
                    self._end(e, "cancelled", f"the service stopped ({why})", None)
            while self.queue:
                self._end(self.queue.popleft(), "cancelled", f"the service stopped ({why})", None)
            closing = list(self.closing)
        for r in closing:  # their last rows and summary.json, bounded
            r.join(5.0)

    # ------------------------------------------------------------------ the wire's side
    def submit(self, payload: bytes, reply: Callable[[dict], None]) -> None:
        """Take a submit: ``reply`` is called with the SubmitReply from the check thread (at
        once when too many submits wait)."""
        try:
            self._submits.put_nowait((bytes(payload), reply))
        except queue.Full:
            self.refuse(reply, [f"{WHERE}: <payload>: {SUBMITS_WAITING} submits wait for their "
                                 "check already (allowed: one at a time; try again)"])

    def status(self, job_id: str) -> JobStatus | None:
        with self._lock:
            e = self._find(job_id)
            return None if e is None else self._status(e)

    def statuses(self) -> list[JobStatus]:
        """Every known job: the running one, the queued ones, the last ENDED_KEPT ended ones."""
        with self._lock:
            run = [] if self.running is None else [self.running]
            return [self._status(e) for e in [*self.ended, *run, *self.queue]]

    def cancel(self, job_id: str) -> JobStatus | None:
        """Cancel a job (None: unknown id). A queued one ends at once; the running one brakes
        along its path at the next frame; an ended one is as it was."""
        with self._lock:
            e = self._find(job_id)
            if e is None:
                return None
            if e.state == "queued":
                self.queue.remove(e)
                e.cancel_requested = True
                self._end(e, "cancelled", "cancelled while queued", None)
            elif e.state in ("approaching", "tracking") and not e.cancel_requested:
                e.cancel_requested = True
                log.info("job %s (%s): cancel taken: braking along the path", e.id, e.name)
            return self._status(e)

    def topic(self) -> JobStatus:
        """The ``job`` topic's payload: the running job's status, or the idle one."""
        with self._lock:
            return idle_status() if self.running is None else self._status(self.running)

    def totals(self) -> dict:
        """The jobs counted by how they ended (and how many were refused), for summary.json."""
        with self._lock:
            return {**self.counts, "queued": len(self.queue),
                    "running": 0 if self.running is None else 1}

    # ------------------------------------------------------------------ the check thread
    def refuse(self, reply, errors: list[str]) -> None:
        """Answer a submit refused (counted)."""
        with self._lock:
            self.counts["refused"] += 1
        reply({"accepted": False, "id": None, "errors": errors})

    def _check_loop(self) -> None:
        while not self._stop.is_set():
            item = self._submits.get()
            if item is None:
                return
            payload, reply = item
            try:
                if isinstance(payload, Entry):
                    self._recheck(payload, reply)
                    continue
                self._check_one(payload, reply)
            except Exception as e:  # a bug: the submit is refused, the thread goes on
                log.exception("job check failed")
                self.error = self.error or f"{type(e).__name__}: {e}"
                self.refuse(reply, [f"{WHERE}: <document>: the daemon could not check it "
                                     f"({type(e).__name__}: {e})"])

    def _full(self) -> list[str]:
        n = self.cfg.queue
        if len(self.queue) >= n:
            return [f"{WHERE}: <queue>: {len(self.queue)} jobs wait already (allowed: at most "
                    f"jobs.queue = {n} waiting behind the running one)"]
        return []

    def _check_one(self, payload: bytes, reply) -> None:
        job, errors = parse_job(payload)
        if job is None:
            return self.refuse(reply, errors)
        with self._lock:
            errors = self._full()
            start = self._start_pose()
        if errors:
            return self.refuse(reply, errors)
        if start is None:
            return self.refuse(reply, [f"{WHERE}: <daemon>: the arm's state is not known yet "
                                        "(allowed: a submit once the daemon is READY)"])
        pose, where = start
        checked, errors = check_job(self.world, job, self.workpiece(), pose, where,
                                    self.cfg.approach_speed_m_s)
        if checked is None:
            return self.refuse(reply, errors)
        with self._lock:
            errors = self._full()
            if not errors:
                e = self._new(job.name, checked, checked.path, self.clock())
                e.checked_from = pose[0]
                self.queue.append(e)
        if errors:
            return self.refuse(reply, errors)
        log.info("job %s (%s) accepted: %.3f m of path, queue position %d", e.id, e.name,
                 e.path.length_m, len(self.queue) if self.running is not None else 0)
        reply({"accepted": True, "id": e.id, "errors": []})

    def _recheck(self, e: Entry, pose: tuple) -> None:
        """A queued job's approach checked again from where the hand stopped (a cancel, a
        fault's hold): it starts when it passes, else it fails with the problem as its reason."""
        problems = approach_problems(e.checked.world, pose, e.path, self.cfg.approach_speed_m_s,
                                     "where the hand stopped")
        with self._lock:
            e.rechecking = False
            e.checked_from = pose[0]
            if problems and e in self.queue:
                self.queue.remove(e)
                self._end(e, "failed", problems[0].removeprefix(f"{WHERE}: "), int(Exit.CONFIG))

    def _start_pose(self) -> tuple[tuple, str] | None:
        """Where the hand will be when a job accepted now starts: the end of the last queued
        or running job's path, or where the TCP is now; with how to say it."""
        last = self.queue[-1] if self.queue else self.running
        if last is not None:
            return path_pose(last.path, last.path.duration_s), f"the end of job {last.id}'s path"
        s = self.control.sample
        if s is None:
            return None
        return hand_pose(self.world.arm, s.q), "the hand's position"

    # ------------------------------------------------------------------ the frame loop's side
    def frame(self, s, idx, res=None) -> None:
        """One frame with the control loop's newest sample ``s``, the daemon's own index of the
        actual arm ``idx`` and the optimizer's newest result ``res``: advance the running job,
        start the next, or order idle."""
        if s is None:
            return
        with self._lock:
            e = self.running
            if e is not None:
                self._advance(e, s, idx, res)
            if self.running is None:
                if self.queue and self._may_begin(self.queue[0], s):
                    self._begin(self.queue.popleft(), s)
                elif self._idle_version is None:
                    self._idle_version = self.control.use_path(None)

    def _may_begin(self, e: Entry, s) -> bool:
        """Whether the next job may start now: its approach was checked from about where the
        hand is (else the check thread checks it again, and it waits, the arm idle)."""
        if e.rechecking:
            return False
        pose = hand_pose(self.world.arm, s.q)
        if e.checked is None or np.linalg.norm(pose[0] - e.checked_from) <= RECHECK_M:
            return True
        try:
            self._submits.put_nowait((e, pose))
            e.rechecking = True
        except queue.Full:
            pass  # the next frame tries again
        return False

    def path_time(self, s) -> float:
        """The path time of the control loop's path order in force: the sample's, or 0 for an
        order from the path's start that its samples do not follow yet."""
        e = self.running
        return 0.0 if e is not None and s.path_seq != e.version else s.t_path

    def camera_path(self, path: HandPath) -> None:
        """A newer path from the camera: followed while the scene's own first job runs."""
        with self._lock:
            e = self.running
            if e is not None and e.checked is None and not e.cut:
                e.phase, e.path = path, path
                e.version = self.control.use_path(path)

    def _begin(self, e: Entry, s) -> None:
        now = self.clock()
        e.started_t = now
        self._idle_version = None
        if e.checked is not None and e.checked.workpiece is not None and self.use_workpiece:
            self.use_workpiece(e.checked.workpiece)  # the job's own object, approach included
        a = approach_path(self.world.arm, s.q, e.path, self.cfg.approach_speed_m_s)
        e.approach = a
        if a is None:
            self._track(e, now)
        else:
            e.state, e.phase = "approaching", a
            e.version = self.control.use_path(a, restart=True)
            self.epoch += 1
            log.info("job %s (%s): approaching the path's start, %.3f m in %.1f s (at monotonic "
                     "%.6f s)", e.id, e.name, a.length_m, a.duration_s, now)
        self.running = e

    def _track(self, e: Entry, now: float) -> None:
        e.state, e.phase, e.tracking_t, e.t_s = "tracking", e.path, now, 0.0
        e.version = self.control.use_path(e.path, restart=True)
        self.epoch += 1  # t* jumps from the approach's end into the path: seeded again
        self._open_records(e)
        log.info("job %s (%s): tracking its path, %.3f m in %.1f s (at monotonic %.6f s)", e.id,
                 e.name, e.path.length_m, e.path.duration_s, now)

    def _advance(self, e: Entry, s, idx, res) -> None:
        if s.path_seq != e.version:
            return  # the control loop has not taken the order yet
        e.t_s = s.t_path
        S = float(idx.S)
        if e.state == "approaching":
            e.approach_S_min = min(e.approach_S_min, S)
        e.S_min = min(e.S_min, S)
        if e.cancel_requested and not e.cut:
            t_stop = brake_time(e.phase, s.t_path, s.rate, self.accel_m_s2)
            e.cut = True
            if t_stop is not None:
                cut = cut_path(e.phase, t_stop)
                if e.state == "tracking":
                    e.path = cut
                e.phase = cut
                e.version = self.control.use_path(cut)
                return
        if e.state == "tracking" and e.recorder is not None:
            e.recorder.row(s, idx, res)
        if s.t_path < e.phase.duration_s + SETTLE_S:
            return
        if e.state == "approaching" and not e.cut:
            if s.error_m > SETTLE_M and s.t_path < e.phase.duration_s + SETTLE_MAX_S:
                return  # the hand still closes on the path's start
            self._track(e, self.clock())
        elif e.cut:
            self._end(e, "cancelled", "cancelled: the hand braked to a stop on the path", None)
        else:
            self._end(e, "done", "the path's end reached", 0)

    def _end(self, e: Entry, state: str, reason: str, exit_code: int | None) -> None:
        e.state, e.reason, e.exit_code, e.ended_t = state, reason, exit_code, self.clock()
        self.counts[state] += 1
        self.ended.append(e)
        if e is self.running:
            self.running = None
            if e.checked is not None and e.checked.workpiece is not None and self.use_workpiece:
                self.use_workpiece(None)
        log.info("job %s (%s) %s: %s (at monotonic %.6f s)", e.id, e.name, state, reason,
                 e.ended_t)
        if e.recorder is not None:
            e.recorder.close(self._status(e), self._figures(e))
            self.closing.append(e.recorder)
            e.recorder = None
        if self.on_end is not None:
            self.on_end(e)

    # ------------------------------------------------------------------ helpers
    def _new(self, name: str, checked, path: HandPath, now: float) -> Entry:
        e = Entry(f"j{self._next_id:04d}", name, checked, path, now)
        self._next_id += 1
        return e

    def _open_records(self, e: Entry) -> None:
        if self.recorder is None:
            return
        try:
            e.recorder = self.recorder(e)
        except (OSError, AmsipError) as err:
            log.error("job %s: its records cannot be written: %s", e.id, err)

    def _find(self, job_id: str) -> Entry | None:
        for e in [*self.ended, *self.queue] + ([self.running] if self.running else []):
            if e.id == job_id:
                return e
        return None

    def _figures(self, e: Entry) -> dict:
        inf = float("inf")
        return {"S_seen_min": None if e.S_min == inf else e.S_min,
                "approach_S_seen_min": None if e.approach_S_min == inf else e.approach_S_min,
                "approach_m": 0.0 if e.approach is None else e.approach.length_m,
                "approach_s": None if e.tracking_t is None or e.started_t is None
                else e.tracking_t - e.started_t}

    def _status(self, e: Entry) -> JobStatus:
        ended = e.state in ("done", "cancelled", "failed")
        path = e.path
        if e.state == "tracking":
            progress = path.arclength_at(e.t_s)
            left = max(path.duration_s - e.t_s, 0.0)
        elif e.state == "done":
            progress, left = path.length_m, None
        elif e.state in ("cancelled", "failed"):
            progress = path.arclength_at(e.t_s) if e.tracking_t is not None else 0.0
            left = None
        else:
            progress = 0.0
            left = path.duration_s
            if e.state == "approaching" and e.phase is not None:
                left += max(e.phase.duration_s - e.t_s, 0.0)
        if e.state == "queued":
            pos = list(self.queue).index(e) + 1 if e in self.queue else None
        else:
            pos = None if ended else 0
        return JobStatus(id=e.id, name=e.name, state=e.state, progress_m=float(progress),
                         length_m=float(path.length_m) if e.checked is None
                         else float(e.checked.path.length_m),
                         time_left_s=None if left is None else float(left),
                         queue_position=pos, submitted_t=e.submitted_t, started_t=e.started_t,
                         ended_t=e.ended_t, exit_code=e.exit_code, reason=e.reason,
                         cancel_requested=e.cancel_requested)

