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


def cdr_string(text: str) -> bytes:
    """A ``std_msgs/msg/String`` as CDR."""
    w = _Cdr()
    w.string(text)
    return bytes(w.buf)


def cdr_path(stamp_ns: int, frame_id: str, poses) -> bytes:
    """A ``nav_msgs/msg/Path`` as CDR: ``poses`` is a sequence of (stamp ns, frame_id, position
    (x, y, z) m, orientation (x, y, z, w)), each a ``geometry_msgs/msg/PoseStamped``."""
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.u32(len(poses))
    for stamp, frame, position, orientation in poses:
        w.header(stamp, frame)
        w.doubles(np.asarray(position, float).ravel()[:3])
        w.doubles(np.asarray(orientation, float).ravel()[:4])
    return bytes(w.buf)


def planar_orientation(angle_rad: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation by ``angle_rad`` about z (a planar hand)."""
    return (0.0, 0.0, math.sin(angle_rad / 2.0), math.cos(angle_rad / 2.0))


# -- Float64MultiArray: a JointGroupVelocityController's command ---------------------------------
class Float64MultiArrayWriter:
    """``std_msgs/msg/Float64MultiArray`` of ``n`` values with an empty layout, built once: the
    CDR is ``00 01 00 00``, ``dim`` (0 dimensions), ``data_offset`` 0, the data's length, 4
    bytes of padding (the doubles align to 8), then ``n`` float64. :attr:`data` is a writable
    view of the values inside :attr:`buf`: write into it and put :attr:`buf`, no allocation."""

    __slots__ = ("buf", "data", "n")

    DATA_OFFSET = 4 + 16  # header, dim length, data_offset, data length, padding

    def __init__(self, n: int):
        if not isinstance(n, int) or n < 0:
            raise ValueError(f"a Float64MultiArray holds n >= 0 values, not {n!r}")
        self.n = n
        self.buf = bytearray(CDR_LE_HEADER + struct.pack("<III", 0, 0, n)
                             + (b"\x00" * 4 if n else b"") + b"\x00" * (8 * n))
        self.data = np.frombuffer(self.buf, "<f8", count=n, offset=self.DATA_OFFSET) if n else \
            np.zeros(0)


def cdr_float64_multi_array(values) -> bytes:
    """A ``std_msgs/msg/Float64MultiArray`` with an empty layout as CDR (a copy)."""
    a = np.asarray(values, float).ravel()
    w = Float64MultiArrayWriter(a.size)
    w.data[:] = a
    return bytes(w.buf)


# -- reading -------------------------------------------------------------------------------------
class CdrError(ValueError):
    """A payload that is not the CDR of the message it should be."""


class _Reader:
    """A CDR reader in the byte order its encapsulation header names (CDR_BE ``00 00``, CDR_LE
    ``00 01``); alignment counts from the end of the header. Every read is bounds-checked."""

    __slots__ = ("b", "pos", "end")

    MAX_SEQUENCE = 1 << 16  # more joints or values than any message here carries: malformed

    def __init__(self, data):
        self.b = memoryview(bytes(data))
        if len(self.b) < 4 or self.b[0] != 0 or self.b[1] not in (0, 1):
            raise CdrError(f"not a plain CDR payload (encapsulation {bytes(self.b[:2]).hex() or 'missing'},"
                           " allowed: 0000 big-endian, 0001 little-endian)")
        self.end = "<" if self.b[1] == 1 else ">"
        self.pos = 4

    def _take(self, size: int, align: int) -> int:
        self.pos += (-(self.pos - 4)) % align
        at = self.pos
        if at + size > len(self.b):
            raise CdrError(f"the payload ends at byte {len(self.b)}, a field needs {at + size}")
        self.pos = at + size
        return at

    def u32(self) -> int:
        return struct.unpack_from(self.end + "I", self.b, self._take(4, 4))[0]

    def i32(self) -> int:
        return struct.unpack_from(self.end + "i", self.b, self._take(4, 4))[0]

    def length(self) -> int:
        n = self.u32()
        if n > self.MAX_SEQUENCE:
            raise CdrError(f"a sequence of {n} items (at most {self.MAX_SEQUENCE})")
        return n

    def string(self) -> str:
        n = self.length()
        if n == 0:
            raise CdrError("a string without its terminating NUL")
        at = self._take(n, 1)
        raw = bytes(self.b[at:at + n])
        if raw[-1] != 0:
            raise CdrError("a string without its terminating NUL")
        return raw[:-1].decode("utf-8", errors="replace")

    def doubles(self) -> np.ndarray:
        n = self.length()
        if n == 0:
            return np.zeros(0)
        at = self._take(8 * n, 8)
        return np.frombuffer(self.b, self.end + "f8", count=n, offset=at).astype(float)

    def fixed_doubles(self, n: int) -> np.ndarray:
        """A fixed run of ``n`` > 0 float64 (a Point, a Quaternion)."""
        at = self._take(8 * n, 8)
        return np.frombuffer(self.b, self.end + "f8", count=n, offset=at).astype(float)

    def stamp_ns(self) -> int:
        sec = self.i32()
        return sec * 1_000_000_000 + self.u32()


def read_joint_state(data) -> tuple[int, str, tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    """(stamp ns, frame_id, names, position, velocity, effort) of a ``sensor_msgs/msg/JointState``
    CDR payload; the arrays are float copies (an empty one where the sender left it empty).
    Raises CdrError for a malformed payload."""
    r = _Reader(data)
    stamp = r.stamp_ns()
    frame = r.string()
    names = tuple(r.string() for _ in range(r.length()))
    return stamp, frame, names, r.doubles(), r.doubles(), r.doubles()


def read_float64_multi_array(data) -> np.ndarray:
    """The ``data`` of a ``std_msgs/msg/Float64MultiArray`` CDR payload (its layout skipped);
    raises CdrError for a malformed payload."""
    r = _Reader(data)
    for _ in range(r.length()):
        r.string()
        r.u32()
        r.u32()
    r.u32()
    return r.doubles()


def read_string(data) -> str:
    """The ``data`` of a ``std_msgs/msg/String`` CDR payload; raises CdrError when malformed."""
    return _Reader(data).string()


def read_path(data) -> tuple[int, str, np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """(stamp ns, frame_id, the poses' stamps (k,) int64 ns, positions (k, 3) m, orientations
    (k, 4) [x, y, z, w], the poses' frame_ids) of a ``nav_msgs/msg/Path`` CDR payload; raises
    CdrError for a malformed payload (as many poses as :attr:`_Reader.MAX_SEQUENCE` at most)."""
    r = _Reader(data)
    stamp = r.stamp_ns()
    frame = r.string()
    k = r.length()
    stamps = np.zeros(k, np.int64)
    pos, quat = np.zeros((k, 3)), np.zeros((k, 4))
    frames = []
    for i in range(k):
        stamps[i] = r.stamp_ns()
        frames.append(r.string())
        pos[i] = r.fixed_doubles(3)
        quat[i] = r.fixed_doubles(4)
    return stamp, frame, stamps, pos, quat, tuple(frames)
