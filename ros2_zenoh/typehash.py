"""REP-2011 type descriptions of the messages used, their RIHS01 hashes and DDS type names.

The hashes follow REP-2011 as ``rosidl_generator_type_description`` computes them
(``calculate_type_hash``: SHA-256 of the type description as JSON with ``", "``/``": "``
separators, default values removed, referenced types sorted by name), from the type
descriptions below (the fields of the ``.msg`` files of ROS 2 Jazzy; field type ids of
``type_description_interfaces/msg/FieldType.msg``). The DDS type name ``pkg::msg::dds_::Name_``
is rmw_zenoh's ``src/detail/type_support_common.cpp`` ``_create_type_name`` (lines 31-49).
"""

from __future__ import annotations

import hashlib
import json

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
MULTI_ARRAY_DIMENSION = "std_msgs/msg/MultiArrayDimension"
MULTI_ARRAY_LAYOUT = "std_msgs/msg/MultiArrayLayout"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"  # a JointGroupVelocityController's command
PATH = "nav_msgs/msg/Path"  # a hand path submitted to the daemon as a job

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
    MULTI_ARRAY_DIMENSION: (("label", FIELD_STRING, ""), ("size", FIELD_UINT32, ""),
                            ("stride", FIELD_UINT32, "")),
    MULTI_ARRAY_LAYOUT: (("dim", FIELD_NESTED + UNBOUNDED_SEQUENCE, MULTI_ARRAY_DIMENSION),
                         ("data_offset", FIELD_UINT32, "")),
    FLOAT64_MULTI_ARRAY: (("layout", FIELD_NESTED, MULTI_ARRAY_LAYOUT),
                          ("data", FIELD_DOUBLE + UNBOUNDED_SEQUENCE, "")),
    PATH: (("header", FIELD_NESTED, HEADER),
           ("poses", FIELD_NESTED + UNBOUNDED_SEQUENCE, POSE_STAMPED)),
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
