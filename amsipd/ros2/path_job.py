"""A ``nav_msgs/msg/Path`` on ``/amsip/<robot>/path`` as a job (:mod:`amsipd.schema.job`), and
the answer on ``/amsip/<robot>/job_state``.

The poses become the waypoints of a timed waypoint path: the poses' header stamps give the
times (``t_s`` from the first pose's stamp), their positions the TCP's, their orientations what
the scene's task needs: ``position`` ignores them, ``axis`` takes the pose's z axis, ``pose`` the
whole quaternion, a planar arm's ``pose`` the angle about z (the planar arm's z must be 0).
The Path's frame and every pose's (an empty one: the Path's) must be the daemon's own frame
(``world``, the frame of its ``hand_pose``). What this module finds wrong is one line each,
``<topic>: poses.<i>.<field>: what (allowed: ...)``; the daemon's job check
(:meth:`amsipd.runtime.jobs.JobManager.submit`, handed in as a callable: this layer does not
import the runtime) then checks the job as any submitted one (reach, limits, the approach).

Every answer, accepted or refused, is the job submission's reply (a
:class:`amsipd.schema.job.SubmitReply`) as JSON on ``job_state`` and a log line; every frame
``job_state`` carries the job topic's JSON (:class:`amsipd.schema.job.JobStatus`), and once
a job has left the topic (it ended), its final status, once (:class:`JobStateFeed`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from typing import Callable

import numpy as np

import ros2_zenoh as R

from ..schema.job import MAX_WAYPOINTS, SubmitReply, idle_status
from ..schema.telemetry import dumps

log = logging.getLogger("amsipd.ros2")

QUAT_NORM_TOL = 1e-3  # a quaternion this near unit length is normalised; further off: refused
PLANAR_Z_TOL_M = 1e-6
REFUSAL_LOGS = 5  # refusals logged per REFUSAL_WINDOW_S; beyond, counted and said once after
REFUSAL_WINDOW_S = 10.0
JOB_NAME = "ros2 path"

Submit = Callable[[bytes, Callable[[dict], None]], None]


def _z_axis(q: np.ndarray) -> list[float]:
    """The rotated z axis of the unit quaternion q = [x, y, z, w] (the third column of R)."""
    x, y, z, w = q
    return [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)]


def _yaw_deg(q: np.ndarray) -> float:
    """The angle about z of the unit quaternion q = [x, y, z, w], degrees."""
    x, y, z, w = q
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def poses_problem(topic: str, k: int) -> str:
    return f"{topic}: poses: {k} poses (allowed: 2 to {MAX_WAYPOINTS})"


def path_job(stamps_ns, positions_m, quats_xyzw, frame_id: str, frames, *, task: str, m: int,
             topic: str, own_frame: str = "world", name: str = JOB_NAME
             ) -> tuple[dict | None, list[str]]:
    """The job (a dict for :func:`amsipd.schema.job.parse_job`) of a Path's poses: stamps (k,)
    ns, positions (k, 3) m, orientations (k, 4) [x, y, z, w], the Path's ``frame_id`` and the
    poses' ``frames``; for an arm of task ``task`` in ``m`` (2: planar, 3) coordinates. None and
    one line per problem when the Path cannot be a job."""
    stamps = np.asarray(stamps_ns, np.int64).ravel()
    pos = np.asarray(positions_m, float).reshape(-1, 3)
    quat = np.asarray(quats_xyzw, float).reshape(-1, 4)
    k = pos.shape[0]
    problems: list[str] = []
    if not 2 <= k <= MAX_WAYPOINTS:
        return None, [poses_problem(topic, k)]
    if frame_id not in ("", own_frame):
        problems.append(f"{topic}: header.frame_id: {frame_id!r} (allowed: {own_frame!r}, the "
                        "daemon's frame, or empty)")
    for i, f in enumerate(frames):
        if f not in ("", own_frame):
            problems.append(f"{topic}: poses.{i}.header.frame_id: {f!r} (allowed: "
                            f"{own_frame!r} or empty)")
    waypoints = []
    for i in range(k):
        p, q = pos[i], quat[i]
        if not np.all(np.isfinite(p)):
            problems.append(f"{topic}: poses.{i}.pose.position: {p.tolist()} (allowed: finite "
                            "numbers, m)")
            continue
        if i and stamps[i] <= stamps[i - 1]:
            problems.append(f"{topic}: poses.{i}.header.stamp: {int(stamps[i])} ns, not after "
                            f"poses.{i - 1}'s {int(stamps[i - 1])} ns (allowed: increasing "
                            "stamps: they give the path's times)")
        if m == 2 and abs(p[2]) > PLANAR_Z_TOL_M:
            problems.append(f"{topic}: poses.{i}.pose.position.z: {float(p[2])!r} (allowed: 0, the arm "
                            "is planar)")
        w = {"position_m": p[:m].tolist(), "t_s": (int(stamps[i]) - int(stamps[0])) * 1e-9}
        if task != "position":
            norm = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else float("nan")
            if not abs(norm - 1.0) <= QUAT_NORM_TOL:
                problems.append(f"{topic}: poses.{i}.pose.orientation: {q.tolist()} has norm "
                                f"{norm:.6g} (allowed: a unit quaternion [x, y, z, w], within "
                                f"{QUAT_NORM_TOL:g}: the task {task} takes the orientation)")
                continue
            q = q / norm
            if m == 2:
                w["angle_deg"] = _yaw_deg(q)
            elif task == "axis":
                w["axis"] = _z_axis(q)
            else:
                w["quat_xyzw"] = q.tolist()
        waypoints.append(w)
    if problems:
        return None, problems
    return {"name": name, "path": {"kind": "waypoints", "waypoints": waypoints}}, []


class JobStateFeed:
    """The job_state texts of one frame: the job topic's JSON, after the final status of the job
    that was running at the previous frame and is not any more (``status(id)``: the daemon's
    ``JobManager.status``, None until the jobs run). Called from the publishing thread only."""

    def __init__(self):
        self.status: Callable[[str], dict | None] | None = None
        self._running: str | None = None

    def frame(self, job) -> list[str]:
        job = idle_status() if job is None else job
        out = []
        was, self._running = self._running, job.get("id")
        if was is not None and was != self._running and self.status is not None:
            try:
                ended = self.status(was)
            except Exception as e:  # the jobs' lock or a bug: the frame goes on
                log.debug("ros2: the status of job %s: %s", was, e)
                ended = None
            if ended is not None:
                out.append(dumps(ended))
        out.append(dumps(job))
        return out


class PathIntake:
    """Paths to jobs for one daemon: :meth:`take_cdr` (rmw_zenoh's payload) or :meth:`take`
    (the fields, from rclpy) from a subscriber's thread; ``submit(payload, reply)`` is the
    daemon's job submission (``JobManager.submit``; None until the jobs run: refused);
    ``answer(text)`` publishes a JSON text on ``job_state``. Never raises."""

    def __init__(self, topic: str, task: str, m: int, answer: Callable[[str], None], *,
                 submit: Submit | None = None, own_frame: str = "world",
                 clock=time.monotonic):
        self.topic, self.task, self.m, self.own_frame = topic, task, m, own_frame
        self.submit, self.answer, self.clock = submit, answer, clock
        self.taken = self.refused = self.accepted = 0
        self._window_t = -float("inf")
        self._window_n = self._unlogged = 0

    def take_cdr(self, data) -> None:
        try:
            stamp, frame, stamps, pos, quat, frames = R.read_path(data)
        except R.CdrError as e:
            self.taken += 1
            self._answer({"accepted": False, "id": None,
                          "errors": [f"{self.topic}: <payload>: not a nav_msgs/msg/Path ({e})"]})
            return
        self.take(stamps, pos, quat, frame, frames)

    def too_many(self, k: int) -> None:
        """A Path of ``k`` > MAX_WAYPOINTS poses, refused before its poses are read."""
        self.taken += 1
        self._answer({"accepted": False, "id": None, "errors": [poses_problem(self.topic, k)]})

    def take(self, stamps_ns, positions_m, quats_xyzw, frame_id: str, frames) -> None:
        self.taken += 1
        try:
            job, problems = path_job(stamps_ns, positions_m, quats_xyzw, frame_id, frames,
                                     task=self.task, m=self.m, topic=self.topic,
                                     own_frame=self.own_frame)
            if job is None:
                return self._answer({"accepted": False, "id": None, "errors": problems})
            submit = self.submit
            if submit is None:
                return self._answer({"accepted": False, "id": None, "errors": [
                    f"{self.topic}: <daemon>: the jobs do not run yet (allowed: a Path once the "
                    "daemon is READY)"]})
            submit(json.dumps(job, allow_nan=False).encode("utf-8"), self._answer)
        except Exception as e:  # a subscriber's thread: never let it escape
            self._answer({"accepted": False, "id": None, "errors": [
                f"{self.topic}: <daemon>: the Path could not be handed over "
                f"({type(e).__name__}: {e})"]})

    def _answer(self, reply: SubmitReply | dict) -> None:
        """The submission's reply (from the job thread, or here): logged, and on job_state."""
        try:
            if reply.get("accepted"):
                self.accepted += 1
                log.info("ros2: a Path on %s submitted as job %s", self.topic, reply.get("id"))
            else:
                self.refused += 1
                self._log_refusal(reply.get("errors") or ["(no reason given)"])
            self.answer(json.dumps(reply, separators=(",", ":")))
        except Exception as e:
            log.warning("ros2: answering a Path on %s: %s: %s", self.topic, type(e).__name__, e)

    def _log_refusal(self, errors: list[str]) -> None:
        now = self.clock()
        if now - self._window_t >= REFUSAL_WINDOW_S:
            if self._unlogged:
                log.warning("ros2: %d more Paths on %s refused (not logged)", self._unlogged,
                            self.topic)
            self._window_t, self._window_n, self._unlogged = now, 0, 0
        if self._window_n < REFUSAL_LOGS:
            self._window_n += 1
            log.warning("ros2: a Path on %s refused: %s", self.topic, "; ".join(errors))
        else:
            self._unlogged += 1
