"""Jobs: a hand path submitted to a running daemon, and what the daemon answers about it.

Wire (a robot ``<id>``, keys of :func:`amsipd.schema.telemetry.key`)::

    amsip/<id>/jobs              queryable: a query's payload is a :class:`Job` (UTF-8 JSON, or
                                 YAML text); the reply is a :class:`SubmitReply`
    amsip/<id>/jobs/<job id>     queryable: the reply is that job's :class:`JobStatus`;
                                 ``jobs/*`` replies one per known job, each on its own key
    amsip/<id>/jobs/<job id>/cancel
                                 queryable (any payload): the :class:`JobStatus` after the cancel
    amsip/<id>/job               topic, every published frame: the running job's status, stamped
                                 as the telemetry is (state ``idle`` and id null with no job)

An unknown job id gets an error reply (``query.reply_err``) whose payload is an
:class:`ErrorReply`. A job is checked whole before it is accepted; every problem is one line
``job: dotted.field: what is wrong (allowed: ...)`` as in a configuration error
(:func:`parse_job` for the document, the daemon for its robot: reach, orientation, the approach).
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, TypedDict

from pydantic import Field, ValidationError

from ..errors import ConfigError
from .fields import F, Strict, number
from .loading import format_error, parse_yaml
from .paths import PathConfig
from .robot_scene import SceneObject

WHERE = "job"  # the first word of each problem line
MAX_JOB_BYTES = 1 << 20  # a submitted job's payload (the YAML limit of a configuration file)
MAX_WAYPOINTS = 10_000  # points of a job's path (waypoints, or a polyline's points_m)
MAX_NAME_CHARS = 64
MAX_SPEED_SCALE = 2.0
ENDED_KEPT = 32  # ended jobs a daemon still answers about
STATES = ("queued", "approaching", "tracking", "done", "cancelled", "failed")
ENDED = ("done", "cancelled", "failed")
IDLE = "idle"  # the job topic's state with no job


class Job(Strict):
    """A job: a hand path of any kind a scene's ``path:`` takes, run once at ``speed_scale``
    times its own speed, optionally with its own workpiece."""

    name: Annotated[str, Field(min_length=1, max_length=MAX_NAME_CHARS)] = Field(
        description=f"the job's name, 1 to {MAX_NAME_CHARS} characters (shown by status and "
                    "watch; need not be unique)")
    path: PathConfig = Field(description="the hand (TCP) path, as a scene's path: (with the "
                             "orientation or axis its task needs); at most "
                             f"{MAX_WAYPOINTS} points")
    speed_scale: number(gt=0, le=MAX_SPEED_SCALE) = Field(
        1.0, description="the path's speeds multiplied (its times divided) by this")
    object: SceneObject | None = Field(None, description="the workpiece for this job, as a "
                                       "scene's object: (null: the scene's)")

    def scaled_path(self) -> PathConfig:
        """The path at ``speed_scale``: speeds times it, times divided by it."""
        s = self.speed_scale
        p = self.path
        if s == 1.0:
            return p
        if p.kind == "polyline":
            return p.model_copy(update={"speed_m_s": p.speed_m_s * s})
        if p.kind == "line":
            return p.model_copy(update={"velocity_m_s": [v * s for v in p.velocity_m_s],
                                        "duration_s": p.duration_s / s})
        if p.speed_m_s is not None:
            return p.model_copy(update={"speed_m_s": p.speed_m_s * s})
        return p.model_copy(update={"waypoints": [
            w.model_copy(update={"t_s": w.t_s / s}) for w in p.waypoints]})


class JobsConfig(Strict):
    """The daemon's jobs: the queue and the approach to each path's start (daemon config
    ``jobs:``)."""

    approach_speed_m_s: number(gt=0, le=1) = Field(
        0.05, description="the hand's speed on the straight approach from where it is to the "
        "next path's start (the TCP's orientation turned by slerp on the way)")
    queue: Annotated[int, Field(ge=1, le=64)] = Field(
        4, description="jobs that may wait behind the running one; a submit beyond is refused")


class JobStatus(TypedDict):
    """A job's state: the reply of ``jobs/<id>`` and ``jobs/<id>/cancel``, and the ``job``
    topic's payload every published frame (the running job's; with no job, id and name null and
    state idle)."""

    id: Annotated[str | None, F("", "the job's id (j0001, j0002, ... in submission order); "
                                    "null on the topic with no job")]
    name: Annotated[str | None, F("", "the job's name as submitted (null with no job)")]
    state: Annotated[str, F("", "queued, approaching (the straight way to the path's start), "
                                "tracking, done, cancelled or failed; idle on the topic with "
                                "no job")]
    progress_m: Annotated[float, F("m", "the path length done (0 while queued or approaching)")]
    length_m: Annotated[float, F("m", "the path's length (0 with no job)")]
    time_left_s: Annotated[float | None, F("s", "the path time left at the path's speed, "
                                                "approach included (null once ended)")]
    queue_position: Annotated[int | None, F("", "0: running (approaching or tracking), k: k-th "
                                                "waiting; null once ended or with no job")]
    submitted_t: Annotated[float | None, F("s", "when it was accepted, the daemon's clock "
                                                "(time.monotonic)")]
    started_t: Annotated[float | None, F("s", "when its approach began (null before)")]
    ended_t: Annotated[float | None, F("s", "when it ended (null before)")]
    exit_code: Annotated[int | None, F("", "0 done; the fault's exit code when failed; null "
                                           "before it ends and when cancelled")]
    reason: Annotated[str | None, F("", "why it ended, one line (null before)")]
    cancel_requested: Annotated[bool, F("", "a cancel was taken: the hand decelerates along the "
                                            "path")]


class SubmitReply(TypedDict):
    """The reply to a query on ``jobs``: accepted with its id, or refused with every problem."""

    accepted: Annotated[bool, F("", "true: queued (or started)")]
    id: Annotated[str | None, F("", "the new job's id (null when refused)")]
    errors: Annotated[list[str], F("", "one line per problem, 'job: field: what (allowed: "
                                       "...)' (empty when accepted)")]


class ErrorReply(TypedDict):
    """An error reply (``query.reply_err``): an unknown job id, or a query the daemon cannot
    answer."""

    error: Annotated[str, F("", "what is wrong, one line")]


def idle_status() -> JobStatus:
    """The ``job`` topic's payload with no job."""
    return JobStatus(id=None, name=None, state=IDLE, progress_m=0.0, length_m=0.0,
                     time_left_s=None, queue_position=None, submitted_t=None, started_t=None,
                     ended_t=None, exit_code=None, reason=None, cancel_requested=False)


def _points_count(data: dict) -> list[str]:
    """The size limit on the path's points, checked before validation (which would take long
    over a huge list)."""
    path = data.get("path")
    if not isinstance(path, dict):
        return []
    out = []
    for field in ("waypoints", "points_m"):
        v = path.get(field)
        if isinstance(v, list) and len(v) > MAX_WAYPOINTS:
            out.append(f"{WHERE}: path.{field}: {len(v)} items (allowed: at most "
                       f"{MAX_WAYPOINTS} items)")
    return out


def _document(text: str) -> tuple[Any, list[str]]:
    """JSON (a text starting with ``{``) or YAML text to data, or the problem."""
    if text.lstrip().startswith("{"):
        try:
            return json.loads(text), []
        except json.JSONDecodeError as e:
            return None, [f"{WHERE}: <document>: bad JSON at line {e.lineno} column {e.colno}: "
                          f"{e.msg} (allowed: a JSON object)"]
        except RecursionError:
            return None, [f"{WHERE}: <document>: nested too deep (allowed: a JSON object)"]
    try:
        return parse_yaml(text, WHERE), []
    except ConfigError as e:
        return None, list(e.problems)
    except RecursionError:
        return None, [f"{WHERE}: <document>: nested too deep (allowed: a YAML mapping)"]


def parse_job(payload: bytes) -> tuple[Job | None, list[str]]:
    """A submitted payload to a :class:`Job`, or None and one line per problem, each naming the
    field. Checks the size limits before anything is parsed or validated."""
    if len(payload) > MAX_JOB_BYTES:
        return None, [f"{WHERE}: <payload>: {len(payload)} bytes (allowed: at most "
                      f"{MAX_JOB_BYTES} bytes)"]
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as e:
        return None, [f"{WHERE}: <payload>: not UTF-8 text at byte {e.start} (allowed: a JSON "
                      "object in UTF-8)"]
    data, problems = _document(text)
    if problems:
        return None, problems
    if not isinstance(data, dict):
        return None, [f"{WHERE}: <document>: top level is {type(data).__name__} (allowed: a "
                      "mapping with name, path, speed_scale, object)"]
    problems = _points_count(data)
    if problems:
        return None, problems
    try:
        return Job.model_validate(data), []
    except ValidationError as e:
        return None, [format_error(WHERE, Job, err) for err in e.errors()]


def path_length_m(points) -> float:
    """The length of a polyline given as a sequence of points."""
    return float(sum(math.dist(a, b) for a, b in zip(points, points[1:])))
