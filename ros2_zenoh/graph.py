"""Names, data key expressions, QoS strings and liveliness tokens as rmw_zenoh writes them.

- the data key expression ``<domain_id>/<topic without its outer slashes>/<DDS type name>/<RIHS01
  hash>``: rmw_zenoh's ``docs/design.md`` "Topic and Service name mapping to Zenoh key
  expressions"; ``src/detail/liveliness_utils.cpp`` ``TopicInfo::TopicInfo`` (lines 76-96) and
  ``strip_slashes`` (lines 61-73);
- the liveliness tokens ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/
  <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`` with ``/`` mangled to ``%``: design.md
  "Graph Cache", ``liveliness_utils.cpp`` ``Entity::Entity`` (lines 435-497), ``mangle_name``
  (line 697) and ``qos_to_keyexpr`` (lines 290-351); the node's token repeats the node id
  (``src/detail/rmw_node_data.cpp`` lines 43-52).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence

from .typehash import dds_type_name, rihs01

# -- names ---------------------------------------------------------------------------------------
_ROS_TOKEN_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def ros_token(name: str) -> str:
    """A name (a robot id, say) as one ROS name token: ``-`` becomes ``_`` and a leading digit
    gets a ``_`` prefix (ROS names allow letters, digits and ``_`` and do not start with a
    digit). Raises ValueError for a name that cannot be one (other characters)."""
    tok = name.replace("-", "_")
    if tok[:1].isdigit():
        tok = "_" + tok
    if not _ROS_TOKEN_RE.match(tok):
        raise ValueError(f"{name!r} cannot be a ROS name token (allowed: letters, digits, _ and -)")
    return tok


def is_ros_token(name: str) -> bool:
    """True for one ROS name token (a node name, say): letters, digits, ``_``; no leading digit."""
    return bool(_ROS_TOKEN_RE.match(name))


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def _strip_slashes(name: str) -> str:
    """One leading and one trailing ``/`` removed (rmw_zenoh's ``strip_slashes``)."""
    start = 1 if name.startswith("/") else 0
    end = len(name) - 1 if name.endswith("/") else len(name)
    return name[start:end]


def topic_keyexpr(domain_id: int, topic: str, type_name: str, type_hash: str | None = None) -> str:
    """The data key expression ``<domain>/<topic>/<dds type>/<RIHS01 hash>``."""
    h = rihs01(type_name) if type_hash is None else type_hash
    return f"{int(domain_id)}/{_strip_slashes(topic)}/{dds_type_name(type_name)}/{h}"


# -- QoS -----------------------------------------------------------------------------------------
RELIABILITY_RELIABLE, RELIABILITY_BEST_EFFORT = 1, 2
DURABILITY_TRANSIENT_LOCAL, DURABILITY_VOLATILE = 1, 2
HISTORY_KEEP_LAST, HISTORY_KEEP_ALL = 1, 2
LIVELINESS_AUTOMATIC = 1
DURATION_INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE {sec, nsec}


@dataclass(frozen=True)
class Qos:
    """An rmw QoS profile (rmw's enum values). The defaults are rmw_zenoh's own
    (``src/detail/qos.cpp``), except the depth: 10, the ROS default profile's."""

    reliability: int = RELIABILITY_RELIABLE
    durability: int = DURABILITY_VOLATILE
    history: int = HISTORY_KEEP_LAST
    depth: int = 10
    deadline: tuple[int, int] = DURATION_INFINITE
    lifespan: tuple[int, int] = DURATION_INFINITE
    liveliness: int = LIVELINESS_AUTOMATIC
    liveliness_lease: tuple[int, int] = DURATION_INFINITE


RMW_ZENOH_DEFAULT_QOS = Qos(depth=42)  # what qos_to_keyexpr leaves out


def qos_keyexpr(qos: Qos) -> str:
    """rmw_zenoh's compact QoS string: each field written only where it differs from rmw_zenoh's
    default, ``:`` between policies and ``,`` between a policy's parts
    (reliability:durability:history,depth:deadline s,ns:lifespan s,ns:liveliness,lease s,ns)."""
    d = RMW_ZENOH_DEFAULT_QOS

    def f(value, default) -> str:
        return "" if value == default else str(int(value))

    return ":".join([
        f(qos.reliability, d.reliability),
        f(qos.durability, d.durability),
        f(qos.history, d.history) + "," + f(qos.depth, d.depth),
        f(qos.deadline[0], d.deadline[0]) + "," + f(qos.deadline[1], d.deadline[1]),
        f(qos.lifespan[0], d.lifespan[0]) + "," + f(qos.lifespan[1], d.lifespan[1]),
        ",".join([f(qos.liveliness, d.liveliness),
                  f(qos.liveliness_lease[0], d.liveliness_lease[0]),
                  f(qos.liveliness_lease[1], d.liveliness_lease[1])]),
    ])


# -- liveliness tokens ---------------------------------------------------------------------------
ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"


@dataclass(frozen=True)
class NodeInfo:
    """A ROS node as rmw_zenoh names it: domain, zenoh session id (``str(session.zid())``), the
    node's id in its context, namespace (``/`` for none), name and SROS enclave (``/``)."""

    domain_id: int
    zid: str
    node_id: int
    name: str
    namespace: str = "/"
    enclave: str = "/"


def _token(parts: Sequence[str]) -> str:
    if any(not p for p in parts):
        raise ValueError(f"a liveliness token has an empty part: {list(parts)!r}")
    return "/".join(parts)


def node_token(node: NodeInfo) -> str:
    """``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<name>``."""
    return _token([ADMIN_SPACE, str(int(node.domain_id)), node.zid, str(node.node_id),
                   str(node.node_id), NODE, mangle(node.enclave), mangle(node.namespace),
                   mangle(node.name)])


def entity_token(node: NodeInfo, entity_id: int, kind: str, topic: str, type_name: str,
                 qos: Qos, type_hash: str | None = None) -> str:
    """``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/
    <qos>`` of a publisher (``MP``), subscription, service or client."""
    h = rihs01(type_name) if type_hash is None else type_hash
    return _token([ADMIN_SPACE, str(int(node.domain_id)), node.zid, str(node.node_id),
                   str(entity_id), kind, mangle(node.enclave), mangle(node.namespace),
                   mangle(node.name), mangle(topic), mangle(dds_type_name(type_name)), mangle(h),
                   qos_keyexpr(qos)])
