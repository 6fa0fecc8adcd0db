"""CDR of the messages used, as rmw_zenoh puts them: fastcdr's ``DDS_CDR`` encapsulation in the
host's byte order (``src/detail/cdr.cpp``): header ``00 01 00 00`` (CDR little-endian), then
the fields aligned to their size from the end of the header.
"""

from __future__ import annotations

import math
import struct
from typing import Sequence

import numpy as np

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
