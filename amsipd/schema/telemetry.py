"""The telemetry's wire format: key space, topics and payload encoding, shared by the daemon
(publisher) and the clients (subscribers). The sessions follow :mod:`amsipd.schema.network`.

Key space, for a robot ``<id>``::

    amsip/<id>/state       t, q, qdot, hand, hand_desired
    amsip/<id>/index       t, actual: {E, U, S}, imaginary: {E, U, S}
    amsip/<id>/optimizer   t, generation, best, mean, q_target, eval_time_s
    amsip/<id>/timing      t, period_s, lateness_s, lateness_p99_s, lateness_max_s, stage_s: {..},
                           overruns
    amsip/<id>/status      t, lifecycle, faults: [..], message
    amsip/<id>/alive/<zid> liveliness token (present while the daemon runs), <zid> its session's
                           Zenoh id
    amsip/<id>/config      queryable: the effective configuration as JSON

Every sample is a UTF-8 JSON object (encoding ``application/json``) with the topic's fields plus
``schema`` (:data:`SCHEMA`), ``robot_id``, ``zid`` (the publishing daemon's Zenoh id) and ``seq``
(a per-topic counter from 0, so a gap shows a lost sample). A subscriber keeps to one daemon:
the zid of its liveliness token, or of its first valid sample (:func:`payload_problem`); a query
keeps to the reply whose ``replier_id`` is that zid. Nothing here authenticates a peer: on the
loopback any local process can publish under ``amsip/**`` (README, "Telemetry trust"). ``t`` is the controller's clock in seconds; the fields listed are the schema's,
extra fields are allowed and subscribers ignore what they do not know.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict
from typing import Any

SCHEMA = "amsipd.telemetry/1"
KEY_PREFIX = "amsip"
TOPICS: dict[str, tuple[str, ...]] = {
    "state": ("t", "q", "qdot", "hand", "hand_desired"),
    "index": ("t", "actual", "imaginary"),
    "optimizer": ("t", "generation", "best", "mean", "q_target", "eval_time_s"),
    "timing": ("t", "period_s", "lateness_s", "lateness_p99_s", "lateness_max_s", "stage_s",
               "overruns"),
    "status": ("t", "lifecycle", "faults", "message"),
}
ALIVE = "alive"
CONFIG = "config"
ROBOT_ID_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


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
