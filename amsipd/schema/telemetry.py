"""The telemetry's wire format: key space, topics and payload encoding, shared by the daemon
(publisher) and the clients (subscribers). The sessions follow :mod:`amsipd.schema.network`.

Key space, for a robot ``<id>``::

    amsip/<id>/state       t, q, qdot, hand, hand_desired
    amsip/<id>/index       t, actual: {E, U, S}, imaginary: {E, U, S}
    amsip/<id>/optimizer   t, generation, best, mean, q_target, eval_time_s
    amsip/<id>/timing      t, period_s, lateness_s, lateness_p99_s, lateness_max_s, stage_s: {..},
                           overruns
    amsip/<id>/status      t, lifecycle, faults: [..], message
    amsip/<id>/alive       liveliness token (present while the daemon runs)
    amsip/<id>/config      queryable: the effective configuration as JSON

Every sample is a UTF-8 JSON object (encoding ``application/json``) with the topic's fields plus
``schema`` (:data:`SCHEMA`), ``robot_id`` and ``seq`` (a per-topic counter from 0, so a gap shows
a lost sample). ``t`` is the controller's clock in seconds; the fields listed are the schema's,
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
