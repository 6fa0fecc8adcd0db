"""The telemetry's wire format: key space, topics and payloads, declared once and shared by the
daemon (publisher), the viewing (Foxglove JSON channels, MCAP) and the clients (subscribers).
The sessions follow :mod:`amsipd.schema.network`.

Key space, for a robot ``<id>``::

    amsip/<id>/<topic>     one per topic of :data:`PAYLOADS` (state, index, optimizer, timing,
                           status, job)
    amsip/<id>/alive/<zid> liveliness token (present while the daemon runs), <zid> its session's
                           Zenoh id
    amsip/<id>/config      queryable: the effective configuration as JSON
    amsip/<id>/jobs/**     queryables: submit, status, cancel (:mod:`amsipd.schema.job`)

Every sample is a UTF-8 JSON object (encoding ``application/json``): its topic's payload, a
:class:`typing.TypedDict` below that names every field with its unit and meaning, plus the
stamp (:class:`Stamp`: ``schema`` (:data:`SCHEMA`), ``robot_id``, ``zid`` (the publishing
daemon's Zenoh id) and ``seq`` (a per-topic counter from 0, so a gap shows a lost sample)).
From that one declaration come the topic list (:data:`TOPICS`), a JSON schema per topic that
admits no unknown field (:func:`json_schema`) and the table of docs/telemetry.md
(``python -m amsipd.schema.telemetry --markdown > docs/telemetry.md``; a test fails when the
page is stale). A subscriber keeps to one daemon: the zid of its liveliness token, or of its
first valid sample (:func:`payload_problem`); a query keeps to the reply whose ``replier_id``
is that zid. Nothing here authenticates a peer: on the loopback any local process can publish
under ``amsip/**``. ``t`` is the controller's clock in seconds.
"""

from __future__ import annotations

import json
import re
import sys
import types
import typing
from dataclasses import asdict
from typing import Annotated, Any, NotRequired, TypedDict

from .fields import F
from .job import JobStatus
from .jobs_wire import section as jobs_section

SCHEMA = "amsipd.telemetry/1"
KEY_PREFIX = "amsip"
ALIVE = "alive"
CONFIG = "config"
ROBOT_ID_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


# --------------------------------------------------------------------------- the payloads
class Stamp(TypedDict):
    """What the publisher adds to every payload."""

    schema: Annotated[str, F("", f"the wire format's name and version, {SCHEMA!r}")]
    robot_id: Annotated[str, F("", "the robot's id, the key's second segment")]
    zid: Annotated[str, F("", "the publishing daemon's Zenoh session id")]
    seq: Annotated[int, F("", "a counter per topic from 0: a gap is a lost sample")]


class State(TypedDict):
    """The actual arm, every published frame."""

    t: Annotated[float, F("s", "path time: the controller's clock")]
    q: Annotated[list[float], F("rad", "joint angles of the actual arm")]
    qdot: Annotated[list[float], F("rad/s", "joint velocities of the actual arm")]
    command: Annotated[list[float], F("rad/s", "the joint velocity command sent last")]
    hand: Annotated[list[float], F("m", "the hand's position: the TCP's (the scene's tool)")]
    hand_desired: Annotated[list[float], F("m", "the desired hand position r_d(t) on the path")]
    hand_orientation: Annotated[list[float], F("", "the TCP's orientation in the base frame, a "
                                                   "unit quaternion [x, y, z, w] (w >= 0)")]
    hand_orientation_desired: NotRequired[Annotated[list[float], F(
        "", "the path's desired orientation R_d(t), [x, y, z, w] (a path with an orientation or "
            "an axis; an axis path's roll about the tool axis is not tracked)")]]
    held: Annotated[bool, F("", "true: the optimizer's result was stale and the shape is held")]


_EUS = {  # AMSIP's index of one arm (eqs. 6-19)
    "E": Annotated[float, F("", "AMSI E = sum of V_i a_i: avoidance manipulability (eqs. 13-18)")],
    "U": Annotated[float, F("", "U = sum of the band potentials a(s_ij) of the specified points "
                                "(eqs. 9-10; <= 0)")],
    "S": Annotated[float, F("", "AMSIP S = E + U (eq. 19)")],
}
EUS = TypedDict("EUS", _EUS)
MaybeEUS = TypedDict("MaybeEUS", _EUS, total=False)  # all three, or none before a result


class Index(TypedDict):
    """The index of the actual arm and of the imaginary arm at t*, every published frame."""

    t: Annotated[float, F("s", "path time")]
    actual: Annotated[EUS, F("", "the actual arm's E, U, S")]
    imaginary: Annotated[MaybeEUS, F("", "the imaginary arm's at t* ({} before a result)")]


class Optimizer(TypedDict):
    """The 1-step GA's last result at t*: published only once the optimizer has one."""

    t: Annotated[float, F("s", "path time of the frame")]
    generation: Annotated[int, F("", "the GA's generation count")]
    best: Annotated[float, F("", "the best S of the generation at t*")]
    mean: Annotated[float, F("", "the generation's mean S")]
    reachable: Annotated[float, F("", "S at t* of the peak the selector chose (NaN: held, or "
                                      "no selector)")]
    q_target: Annotated[list[float], F("rad", "q_d(t*): the configuration the arm is pulled to")]
    eval_time_s: Annotated[float, F("s", "time the optimizer took for this result")]
    workpiece_version: Annotated[int, F("", "the workpiece the result was computed for")]


class Stages(TypedDict):
    """Where one frame's time went."""

    frame_work: Annotated[float, F("s", "the frame loop's work in its last cycle")]
    optimizer: Annotated[float | None, F("s", "the optimizer's time for its last result, null "
                                              "before one")]
    control_work_p99: Annotated[float, F("s", "the control loop's work, 99th percentile over 2 s")]


class LoopSummary(TypedDict):
    """One loop's last 2 s (percentiles absent before its first cycle, CPU where measured)."""

    cycles: Annotated[int, F("", "cycles run since the start")]
    overruns: Annotated[int, F("", "deadlines missed since the start")]
    lateness_p50_s: NotRequired[Annotated[float, F("s", "wake-up lateness, median")]]
    lateness_p99_s: NotRequired[Annotated[float, F("s", "wake-up lateness, 99th percentile")]]
    lateness_max_s: NotRequired[Annotated[float, F("s", "wake-up lateness, maximum since the "
                                                        "start")]]
    work_p50_s: NotRequired[Annotated[float, F("s", "a cycle's work, median")]]
    work_p99_s: NotRequired[Annotated[float, F("s", "a cycle's work, 99th percentile")]]
    work_max_s: NotRequired[Annotated[float, F("s", "a cycle's work, maximum")]]
    cpu_p50_s: NotRequired[Annotated[float, F("s", "a cycle's CPU (thread) time, median")]]
    cpu_p99_s: NotRequired[Annotated[float, F("s", "a cycle's CPU time, 99th percentile")]]
    cpu_mean_s: NotRequired[Annotated[float, F("s", "a cycle's CPU time, mean")]]


class Timing(TypedDict):
    """The frame loop's lateness and overruns, with 2 s summaries of both loops."""

    t: Annotated[float, F("s", "path time")]
    period_s: Annotated[float, F("s", "the frame loop's period")]
    lateness_s: Annotated[float, F("s", "the frame loop's lateness in its last cycle")]
    lateness_p99_s: Annotated[float, F("s", "the frame loop's lateness, 99th percentile over 2 s")]
    lateness_max_s: Annotated[float, F("s", "the frame loop's lateness, maximum since the start")]
    overruns: Annotated[int, F("", "the frame loop's missed deadlines since the start")]
    stage_s: Annotated[Stages, F("", "where the frame's time went")]
    control: Annotated[LoopSummary, F("", "the control loop over the last 2 s")]
    frame: Annotated[LoopSummary, F("", "the frame loop over the last 2 s")]


class Gains(TypedDict):
    """The control law's gains in use (a reload changes them)."""

    kp_per_s: Annotated[float, F("1/s", "K_p: the task-space feedback on r_d - r")]
    kv_per_s: Annotated[float, F("1/s", "K_v: the null-space pull towards q_d(t*) (eq. 12)")]


class Status(TypedDict):
    """The daemon's lifecycle, faults and what it is doing, every published frame."""

    t: Annotated[float, F("s", "path time")]
    lifecycle: Annotated[str, F("", "the arm driver's state: unconfigured, inactive, active, "
                                    "finalized, error (? unknown)")]
    faults: Annotated[list[str], F("", "the fault that stops the run, one line (empty: none)")]
    message: Annotated[str, F("", "what the daemon does now (running, holding, slowing to a "
                                  "stop ...)")]
    gains: Annotated[Gains, F("", "the control law's gains in use")]
    workpiece_version: Annotated[int, F("", "the workpiece in use, counted from 0")]
    camera: Annotated[str, F("", "the camera's last frame: ok, waiting, or why it was not "
                                 "usable")]
    camera_message: Annotated[str, F("", "the camera's status in words")]
    path_rate: Annotated[float, F("", "the path clock's rate: 1 real time, 0 waiting for the "
                                      "arm")]
    tracking_error_m: Annotated[float, F("m", "the hand's distance from r_d(t)")]
    tracking_error_deg: Annotated[float | None, F("deg", "the TCP's orientation error from the "
                                                         "path's R_d(t): the rotation angle (the "
                                                         "tool axis's angle for an axis task); "
                                                         "null for a position task")]


PAYLOADS: dict[str, type] = {"state": State, "index": Index, "optimizer": Optimizer,
                             "timing": Timing, "status": Status, "job": JobStatus}


def _hints(td: type) -> dict[str, Any]:
    return typing.get_type_hints(td, include_extras=True)


def _required(td: type) -> set[str]:
    """The fields always sent: NotRequired read from the hints themselves (with postponed
    annotations Python 3.11's ``__required_keys__`` does not see it)."""
    return {name for name, hint in _hints(td).items()
            if name in td.__required_keys__ and typing.get_origin(hint) is not NotRequired}


def _unwrap(hint) -> tuple[Any, F | None]:
    """(the type, its F) of a hint, NotRequired and Annotated taken off."""
    if typing.get_origin(hint) is NotRequired:
        hint = typing.get_args(hint)[0]
    if typing.get_origin(hint) is Annotated:
        tp, *meta = typing.get_args(hint)
        return tp, next((m for m in meta if isinstance(m, F)), None)
    return hint, None


def _is_typeddict(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, dict) and hasattr(tp, "__required_keys__")


_SCALARS = {float: "number", int: "integer", bool: "boolean", str: "string"}


def _type_schema(tp) -> dict:
    if _is_typeddict(tp):
        return _object_schema(tp)
    if tp in _SCALARS:
        return {"type": _SCALARS[tp]}
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is list:
        return {"type": "array", "items": _type_schema(args[0])}
    if origin in (typing.Union, types.UnionType):
        kinds = [a for a in args if a is not type(None)]
        if len(kinds) == 1 and kinds[0] in _SCALARS and len(args) == 2:
            return {"type": [_SCALARS[kinds[0]], "null"]}
    raise TypeError(f"no JSON schema for the type {tp!r}")  # a declaration this cannot say


def _object_schema(td: type, extra: type | None = None) -> dict:
    props, required = {}, []
    for t in ([td] if extra is None else [td, extra]):
        for name, hint in _hints(t).items():
            tp, f = _unwrap(hint)
            props[name] = dict(_type_schema(tp))
            if f is not None:
                props[name]["description"] = f"{f.meaning} ({f.unit})" if f.unit else f.meaning
            if name in _required(t):
                required.append(name)
    return {"type": "object", "properties": props, "required": required,
            "additionalProperties": False}


def json_schema(topic: str, title: str | None = None) -> dict:
    """The JSON schema (draft 2020-12) of a stamped sample of ``topic``: every field declared,
    none other admitted."""
    td = PAYLOADS[topic]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title or f"amsipd.{topic}", "description": typing.cast(str, td.__doc__),
            **_object_schema(td, Stamp)}


def fields(td: type, prefix: str = "") -> list[tuple[str, str, str, str, bool]]:
    """(dotted name, JSON type, unit, meaning, always sent) of every field of ``td``, nested
    objects' fields after their own row."""
    rows = []
    for name, hint in _hints(td).items():
        tp, f = _unwrap(hint)
        s = _type_schema(tp)
        kind = s["type"] if isinstance(s["type"], str) else " or ".join(s["type"])
        if kind == "array":
            kind = f"array of {s['items']['type']}"
        rows.append((prefix + name, kind, f.unit if f else "", f.meaning if f else "",
                     name in _required(td)))
        if _is_typeddict(tp):
            rows += fields(tp, prefix + name + ".")
    return rows


TOPICS: dict[str, tuple[str, ...]] = {t: tuple(_hints(td)) for t, td in PAYLOADS.items()}


def _md(text: str) -> str:
    """Text for a Markdown table cell outside code spans: no emphasis, tag or cell break."""
    parts = text.split("`")
    for i in range(0, len(parts), 2):  # the even parts are outside backticks
        for c, e in (("\\", "\\\\"), ("*", "\\*"), ("_", "\\_"), ("<", "&lt;"), ("|", "\\|")):
            parts[i] = parts[i].replace(c, e)
    return "`".join(parts)


def markdown() -> str:
    """docs/telemetry.md: the key space, the stamp, a table per topic, and the jobs' section
    (:func:`amsipd.schema.jobs_wire.section`, drawn with this page's table helpers)."""
    out = ["# Telemetry", "",
           "<!-- generated by `python -m amsipd.schema.telemetry --markdown > docs/telemetry.md`"
           " from amsipd/schema/telemetry.py: edit that, not this page -->", "",
           f"The daemon publishes over Zenoh (loopback only) one JSON object per sample, wire "
           f"format `{SCHEMA}`, under these keys for a robot `<id>`:", "",
           "| key | what |", "| --- | --- |"]
    out += [f"| `{KEY_PREFIX}/<id>/{t}` | {_md(' '.join(td.__doc__.split()))} |"
            for t, td in PAYLOADS.items()]
    out += [f"| `{KEY_PREFIX}/<id>/{ALIVE}/<zid>` | liveliness token, present while the daemon "
            f"runs; `<zid>` its Zenoh session id |",
            f"| `{KEY_PREFIX}/<id>/{CONFIG}` | queryable: the effective configuration as JSON |",
            f"| `{KEY_PREFIX}/<id>/jobs` | queryable: submit a job (the query's payload, JSON; "
            "`amsipd.schema.job.Job`); the reply `{accepted, id, errors}` |",
            f"| `{KEY_PREFIX}/<id>/jobs/<job id>` | queryable: that job's status (as the `job` "
            "topic's fields, unstamped); `jobs/*`: one reply per known job; an unknown id: an "
            "error reply `{error}` |",
            f"| `{KEY_PREFIX}/<id>/jobs/<job id>/cancel` | queryable: cancel it; the reply its "
            "status after the cancel was taken |",
            "", "Each sample carries exactly its topic's fields and the stamp; a field marked "
            "*sometimes* is left out while it has no value. The same payloads go to the Foxglove "
            "JSON channels and to MCAP files (`/amsip/<topic>`), with a JSON schema per topic that "
            "admits no other field (`amsipd.schema.telemetry.json_schema`).", ""]

    def table(rows):
        t = ["| field | type | unit | sent | meaning |", "| --- | --- | --- | --- | --- |"]
        t += [f"| `{n}` | {k} | {u or '-'} | {'always' if a else 'sometimes'} | {_md(m)} |"
              for n, k, u, m, a in rows]
        return t

    out += ["## The stamp (every topic)", "", *table(fields(Stamp)), ""]
    for t, td in PAYLOADS.items():
        out += [f"## `{t}`", "", _md(" ".join(td.__doc__.split())), "", *table(fields(td)), ""]
    out += jobs_section(fields, _md)
    return "\n".join(out)


def key(robot_id: str, topic: str) -> str:
    """``amsip/<robot_id>/<topic>``."""
    return f"{KEY_PREFIX}/{robot_id}/{topic}"


def alive_key(robot_id: str, zid: str) -> str:
    """``amsip/<robot_id>/alive/<zid>``: the liveliness token of the daemon with that Zenoh id."""
    return f"{KEY_PREFIX}/{robot_id}/{ALIVE}/{zid}"


def payload_problem(key_expr: str, payload) -> str | None:
    """Why a sample is not one of ours (wrong schema, robot or topic, a missing zid), or None."""
    robot, topic = topic_of(key_expr)
    if topic not in TOPICS:
        return f"unknown topic {topic!r}"
    if not isinstance(payload, dict):
        return "not a JSON object"
    if payload.get("schema") != SCHEMA:
        return f"schema {payload.get('schema')!r} (allowed: {SCHEMA})"
    if payload.get("robot_id") != robot:
        return f"robot_id {payload.get('robot_id')!r} under the key of {robot!r}"
    if not isinstance(payload.get("zid"), str) or not payload["zid"]:
        return "no zid"
    return None


def topic_of(key_expr: str) -> tuple[str, str]:
    """(robot, topic) of ``amsip/<robot>/<topic...>``; ("?", key) for a key outside the space."""
    parts = key_expr.split("/")
    if len(parts) >= 3 and parts[0] == KEY_PREFIX:
        return parts[1], "/".join(parts[2:])
    return "?", key_expr


def _jsonable(o: Any) -> Any:
    """json.dumps ``default``: numpy arrays and scalars, tuples inside sets, dataclasses."""
    tolist = getattr(o, "tolist", None)
    if tolist is not None:
        return tolist()
    item = getattr(o, "item", None)
    if item is not None:
        return item()
    if isinstance(o, (set, frozenset)):
        return sorted(o, key=str)
    if hasattr(o, "__dataclass_fields__"):
        return asdict(o)
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    return str(o)


def dumps(payload: Any) -> str:
    return json.dumps(payload, default=_jsonable, separators=(",", ":"))


if __name__ == "__main__":
    if sys.argv[1:] != ["--markdown"]:
        print("usage: python -m amsipd.schema.telemetry --markdown > docs/telemetry.md",
              file=sys.stderr)
        sys.exit(2)
    sys.stdout.write(markdown())
