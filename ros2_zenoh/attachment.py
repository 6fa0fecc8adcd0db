"""The entity GID and the attachment every sample carries.

- the entity GID: XXH3-128 of the entity's liveliness token's key expression, low 64 bits then
  high 64 bits in the host's (little-endian) order (rmw_zenoh's ``liveliness_utils.cpp`` lines
  488-493);
- the attachment, which rmw_zenoh subscribers require (they drop a sample without one,
  ``src/detail/rmw_subscription_data.cpp`` lines 221-227): int64 sequence number (from 1,
  ``rmw_publisher_data.cpp`` line 204), int64 source timestamp (ns since the UNIX epoch), then
  the 16-byte GID as a zenoh-ext serialized sequence (a one-byte LEB128 length, 16), all
  little-endian: design.md "Publishers" and ``src/detail/attachment_helpers.cpp``
  ``AttachmentData::serialize_to_zbytes`` (line 67).
"""

from __future__ import annotations

import struct


def gid_from_xxh3_128(h128: int) -> bytes:
    """The 16-byte entity GID from the XXH3-128 (seed 0) of its token's key expression: the low
    64 bits, then the high 64 bits, each little-endian (rmw_zenoh copies the two halves of
    ``XXH128_hash_t`` with memcpy on a little-endian host)."""
    return (h128 & 0xFFFFFFFFFFFFFFFF).to_bytes(8, "little") + (h128 >> 64).to_bytes(8, "little")


def entity_gid(token_keyexpr: str) -> bytes:
    """The GID rmw_zenoh derives from an entity's liveliness key expression (XXH3-128)."""
    import xxhash

    return gid_from_xxh3_128(xxhash.xxh3_128_intdigest(token_keyexpr.encode("utf-8")))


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


class AttachmentWriter:
    """One publisher's attachment, built once: :meth:`next` writes the next sequence number and
    the timestamp into :attr:`buf` in place (a publisher in a control loop allocates nothing)."""

    __slots__ = ("buf", "seq")

    def __init__(self, gid: bytes):
        self.buf = bytearray(encode_attachment(0, 0, gid))
        self.seq = 0

    def next(self, source_timestamp_ns: int) -> bytearray:
        self.seq += 1
        _SEQ_TS.pack_into(self.buf, 0, self.seq, source_timestamp_ns)
        return self.buf


_SEQ_TS = struct.Struct("<qq")
