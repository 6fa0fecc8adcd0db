"""rmw_zenoh's wire form for the two ROS 2 topics amsipd publishes, as pure functions (no I/O):
``sensor_msgs/msg/JointState`` on ``/amsip/<robot>/joint_states`` and
``geometry_msgs/msg/PoseStamped`` on ``/amsip/<robot>/hand_pose``.

What is fixed here, and where rmw_zenoh fixes it (rmw_zenoh_cpp 0.2.10, the Jazzy release; the
same in 0.12.0, Rolling, for messages without ``rosidl::Buffer`` fields):

- the data key expression ``<domain_id>/<topic without its outer slashes>/<DDS type name>/<RIHS01
  hash>``: ``docs/design.md`` "Topic and Service name mapping to Zenoh key expressions";
  ``src/detail/liveliness_utils.cpp`` ``TopicInfo::TopicInfo`` (lines 76-96) and
  ``strip_slashes`` (lines 61-73); the DDS type name ``pkg::msg::dds_::Name_`` is
  ``src/detail/type_support_common.cpp`` ``_create_type_name`` (lines 31-49);
- the liveliness tokens ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/
  <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`` with ``/`` mangled to ``%``: design.md
  "Graph Cache", ``liveliness_utils.cpp`` ``Entity::Entity`` (lines 435-497), ``mangle_name``
  (line 697) and ``qos_to_keyexpr`` (lines 290-351); the node's token repeats the node id
  (``src/detail/rmw_node_data.cpp`` lines 43-52);
- the entity GID: XXH3-128 of the token's key expression, low 64 bits then high 64 bits in the
  host's (little-endian) order (``liveliness_utils.cpp`` lines 488-493);
- the attachment every sample carries, which rmw_zenoh subscribers require (they drop a sample
  without one, ``src/detail/rmw_subscription_data.cpp`` lines 221-227): int64 sequence number
  (from 1, ``rmw_publisher_data.cpp`` line 204), int64 source timestamp (ns since the UNIX epoch),
  then the 16-byte GID as a zenoh-ext serialized sequence (a one-byte LEB128 length, 16), all
  little-endian: design.md "Publishers" and ``src/detail/attachment_helpers.cpp``
  ``AttachmentData::serialize_to_zbytes`` (line 67);
- the payload: CDR with fastcdr's ``DDS_CDR`` encapsulation in the host's byte order
  (``src/detail/cdr.cpp``): header ``00 01 00 00`` (CDR little-endian), then the fields aligned
  to their size from the end of the header.

The RIHS01 type hashes follow REP-2011 as ``rosidl_generator_type_description`` computes them
(``calculate_type_hash``: SHA-256 of the type description as JSON with ``", "``/``": "``
separators, default values removed, referenced types sorted by name), from the type descriptions
below (the fields of the ``.msg`` files of ROS 2 Jazzy; field type ids of
``type_description_interfaces/msg/FieldType.msg``).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import struct
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import ConfigError

# -- REP-2011 type descriptions ------------------------------------------------------------------
# FieldType.msg ids used by our types.
FIELD_NESTED = 1
FIELD_INT32 = 6
FIELD_UINT32 = 7
FIELD_DOUBLE = 11
FIELD_STRING = 17
UNBOUNDED_SEQUENCE = 144  # added to a base id (FIELD_TYPE_*_UNBOUNDED_SEQUENCE)

TIME = "builtin_interfaces/msg/Time"
HEADER = "std_msgs/msg/Header"
STRING = "std_msgs/msg/String"
POINT = "geometry_msgs/msg/Point"
QUATERNION = "geometry_msgs/msg/Quaternion"
POSE = "geometry_msgs/msg/Pose"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"

# type name -> fields (name, type_id, nested type name or "")
TYPE_FIELDS: dict[str, tuple[tuple[str, int, str], ...]] = {
    TIME: (("sec", FIELD_INT32, ""), ("nanosec", FIELD_UINT32, "")),
    HEADER: (("stamp", FIELD_NESTED, TIME), ("frame_id", FIELD_STRING, "")),
    STRING: (("data", FIELD_STRING, ""),),
    POINT: (("x", FIELD_DOUBLE, ""), ("y", FIELD_DOUBLE, ""), ("z", FIELD_DOUBLE, "")),
    QUATERNION: (("x", FIELD_DOUBLE, ""), ("y", FIELD_DOUBLE, ""), ("z", FIELD_DOUBLE, ""),
                 ("w", FIELD_DOUBLE, "")),
    POSE: (("position", FIELD_NESTED, POINT), ("orientation", FIELD_NESTED, QUATERNION)),
    POSE_STAMPED: (("header", FIELD_NESTED, HEADER), ("pose", FIELD_NESTED, POSE)),
    JOINT_STATE: (("header", FIELD_NESTED, HEADER),
                  ("name", FIELD_STRING + UNBOUNDED_SEQUENCE, ""),
                  ("position", FIELD_DOUBLE + UNBOUNDED_SEQUENCE, ""),
                  ("velocity", FIELD_DOUBLE + UNBOUNDED_SEQUENCE, ""),
                  ("effort", FIELD_DOUBLE + UNBOUNDED_SEQUENCE, "")),
}


def _individual(type_name: str) -> dict:
    return {"type_name": type_name,
            "fields": [{"name": n, "type": {"type_id": t, "capacity": 0, "string_capacity": 0,
                                            "nested_type_name": nested}}
                       for n, t, nested in TYPE_FIELDS[type_name]]}


def type_description(type_name: str) -> dict:
    """The hashable TypeDescription of ``type_name`` (REP-2011): the type and every type it
    references, transitively, sorted by name; no default values."""
    if type_name not in TYPE_FIELDS:
        raise KeyError(f"no type description for {type_name!r} (known: {', '.join(TYPE_FIELDS)})")
    seen: set[str] = set()
    todo = [nested for _, _, nested in TYPE_FIELDS[type_name] if nested]
    while todo:
        t = todo.pop()
        if t not in seen:
            seen.add(t)
            todo.extend(nested for _, _, nested in TYPE_FIELDS[t] if nested)
    return {"type_description": _individual(type_name),
            "referenced_type_descriptions": [_individual(t) for t in sorted(seen)]}


def rihs01(type_name: str) -> str:
    """``RIHS01_<sha256 hex>`` of ``type_name`` (REP-2011, version 01)."""
    text = json.dumps(type_description(type_name), ensure_ascii=True, allow_nan=False,
                      separators=(", ", ": "), sort_keys=False)
    return "RIHS01_" + hashlib.sha256(text.encode("utf-8")).hexdigest()


def dds_type_name(type_name: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_`` (rmw_zenoh's ``_create_type_name``)."""
    parts = type_name.split("/")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"{type_name!r} is not a type name of the form pkg/msg/Name")
    return f"{parts[0]}::{parts[1]}::dds_::{parts[2]}_"


# -- names ---------------------------------------------------------------------------------------
_ROS_TOKEN_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def ros_token(robot_id: str) -> str:
    """A robot id as one ROS name token: ``-`` becomes ``_`` and a leading digit gets a ``_``
    prefix (ROS names allow letters, digits and ``_`` and do not start with a digit)."""
    tok = robot_id.replace("-", "_")
    if tok[:1].isdigit():
        tok = "_" + tok
    if not _ROS_TOKEN_RE.match(tok):
        raise ConfigError([f"<telemetry.ros2>: robot_id: {robot_id!r} cannot be a ROS name token "
                           f"(allowed: letters, digits, _ and -)"])
    return tok


def is_ros_token(name: str) -> bool:
    """True for one ROS name token (a node name, say): letters, digits, ``_``; no leading digit."""
    return bool(_ROS_TOKEN_RE.match(name))


def joint_states_topic(robot_id: str) -> str:
    return f"/amsip/{ros_token(robot_id)}/joint_states"


def hand_pose_topic(robot_id: str) -> str:
    return f"/amsip/{ros_token(robot_id)}/hand_pose"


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


def gid_from_xxh3_128(h128: int) -> bytes:
    """The 16-byte entity GID from the XXH3-128 (seed 0) of its token's key expression: the low
    64 bits, then the high 64 bits, each little-endian (rmw_zenoh copies the two halves of
    ``XXH128_hash_t`` with memcpy on a little-endian host)."""
    return (h128 & 0xFFFFFFFFFFFFFFFF).to_bytes(8, "little") + (h128 >> 64).to_bytes(8, "little")


# -- attachment ----------------------------------------------------------------------------------
GID_SIZE = 16
_ATTACHMENT = struct.Struct("<qqB16s")
ATTACHMENT_SIZE = _ATTACHMENT.size  # 33


def encode_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The 33-byte attachment: int64 LE sequence number, int64 LE source timestamp (ns since
    the UNIX epoch), the GID's length (16, one LEB128 byte) and the 16 GID bytes."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(gid)}")
    return _ATTACHMENT.pack(sequence_number, source_timestamp_ns, GID_SIZE, bytes(gid))


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, gid) of an attachment; ValueError if malformed."""
    if len(data) != ATTACHMENT_SIZE:
        raise ValueError(f"an attachment has {ATTACHMENT_SIZE} bytes, not {len(data)}")
    seq, ts, n, gid = _ATTACHMENT.unpack(data)
    if n != GID_SIZE:
        raise ValueError(f"the attachment's GID length is {n}, not {GID_SIZE}")
    return seq, ts, gid


# -- CDR -----------------------------------------------------------------------------------------
CDR_LE_HEADER = b"\x00\x01\x00\x00"  # encapsulation CDR_LE, options 0


class _Cdr:
    """A little-endian CDR writer; alignment counts from the end of the encapsulation header."""

    __slots__ = ("buf",)

    def __init__(self):
        self.buf = bytearray(CDR_LE_HEADER)

    def align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        if pad:
            self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<i", v)

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def doubles(self, values: np.ndarray) -> None:
        """A fixed run of float64 (aligned to 8 only if there is one, as fastcdr does)."""
        if values.size:
            self.align(8)
            self.buf += np.ascontiguousarray(values, "<f8").tobytes()

    def double_seq(self, values) -> None:
        a = np.asarray(values, float).ravel()
        self.u32(a.size)
        self.doubles(a)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.i32(sec)
        self.u32(nsec)
        self.string(frame_id)


def cdr_joint_state(stamp_ns: int, frame_id: str, names: Sequence[str], position,
                    velocity=(), effort=()) -> bytes:
    """A ``sensor_msgs/msg/JointState`` as CDR (with the encapsulation header)."""
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.u32(len(names))
    for n in names:
        w.string(n)
    w.double_seq(position)
    w.double_seq(velocity)
    w.double_seq(effort)
    return bytes(w.buf)


def cdr_pose_stamped(stamp_ns: int, frame_id: str, position, orientation_xyzw=(0, 0, 0, 1)) -> bytes:
    """A ``geometry_msgs/msg/PoseStamped`` as CDR; a planar position (x, y) gets z = 0."""
    p = np.zeros(3)
    pos = np.asarray(position, float).ravel()
    if pos.size not in (2, 3):
        raise ValueError(f"a position has 2 or 3 coordinates, not {pos.size}")
    p[:pos.size] = pos
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.doubles(p)
    w.doubles(np.asarray(orientation_xyzw, float).ravel()[:4])
    return bytes(w.buf)


def planar_orientation(angle_rad: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation by ``angle_rad`` about z (a planar hand)."""
    return (0.0, 0.0, math.sin(angle_rad / 2.0), math.cos(angle_rad / 2.0))
