"""Latest-value slots in shared memory: one writer and any readers, that never wait for each other
(a seqlock).

A slot holds one record of a numpy structured dtype (:func:`record_dtype`, the layout written
once) behind a sequence counter. The writer makes the counter odd, writes the record, makes it
even again; a reader reads the counter, copies the record, reads the counter again and keeps the
copy only if both readings are the same even number. A write that starts or ends during the copy
changes the counter, so a half-old, half-new record is never accepted. Both sides are compiled
(numba, GIL released) with sequentially consistent fences between the counter and the record, so
neither the compiler nor the CPU reorders them (x86's store order alone would do; aarch64's
would not).

The memory is an anonymous ``memfd`` (:class:`SharedRegion`): it has no name in ``/dev/shm``,
is passed to a child process as a file descriptor and disappears with the last process that maps
it, whatever way each one ends, SIGKILL included.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from ..core import jit  # noqa: F401  (numba's cache keyed by all the kernel sources: before any @njit)

SEQ_BYTES = 8  # the counter: int64, the first 8 bytes of a slot (records start 8-byte aligned)
READ_TRIES = 1000  # a reader gives up (returns None) after this many torn copies in a row


@intrinsic
def _fence(typingctx):
    """A sequentially consistent memory fence (LLVM ``fence seq_cst``)."""
    def codegen(context, builder, signature, args):
        builder.fence("seq_cst")
        return context.get_dummy_value()
    return types.void(), codegen


@njit(cache=True, nogil=True)
def _write(seq, body, record):
    s = seq[0]
    seq[0] = s + 1  # odd: a write is under way
    _fence()
    for i in range(record.shape[0]):
        body[i] = record[i]
    _fence()
    seq[0] = s + 2


@njit(cache=True, nogil=True)
def _read(seq, body, out, tries):
    """The counter of a consistent copy of ``body`` into ``out``; -1 if every try was torn."""
    for _ in range(tries):
        s1 = seq[0]
        _fence()
        if s1 & 1:
            continue  # being written: try again
        for i in range(out.shape[0]):
            out[i] = body[i]
        _fence()
        if seq[0] == s1:
            return s1
    return -1


def record_dtype(*fields: tuple) -> np.dtype:
    """A packed structured dtype from ``(name, dtype[, shape])`` fields, padded to 8 bytes."""
    dt = np.dtype(list(fields))
    pad = -dt.itemsize % 8
    if pad:
        dt = np.dtype(list(fields) + [("_pad", "u1", (pad,))])
    return dt


class SharedRegion:
    """An anonymous shared memory region (``memfd``) mapped into this process.

    ``SharedRegion(size)`` creates one; ``SharedRegion.attach(fd, size)`` maps one received from
    the parent. ``fd`` is what a child needs (``subprocess.Popen(pass_fds=...)``)."""

    def __init__(self, size: int, fd: int | None = None):
        self.size = int(size)
        if fd is None:
            fd = os.memfd_create("amsipd", os.MFD_CLOEXEC)
            os.ftruncate(fd, self.size)
        self.fd = fd
        self.map = mmap.mmap(fd, self.size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        self.bytes = np.frombuffer(self.map, np.uint8)

    @classmethod
    def attach(cls, fd: int, size: int) -> "SharedRegion":
        return cls(size, fd)

    def close(self) -> None:
        """Unmap and close (views into the region must be gone first)."""
        self.bytes = None
        try:
            self.map.close()
        except BufferError:  # a view still exported: the mapping goes with the process
            pass
        try:
            os.close(self.fd)
        except OSError:
            pass


@dataclass
class Slot:
    """One seqlock slot of ``dtype`` at ``offset`` in a region (:meth:`Slots.slot`)."""

    dtype: np.dtype
    seq: np.ndarray  # (1,) int64 view of the counter
    body: np.ndarray  # (itemsize,) uint8 view of the record

    def write(self, record: np.ndarray) -> None:
        """Publish ``record`` (a 0-d or 1-element array of ``dtype``). One writer per slot."""
        _write(self.seq, self.body, np.ascontiguousarray(record).view(np.uint8).reshape(-1))

    def read(self, out: np.ndarray | None = None) -> np.void | None:
        """A consistent copy of the newest record, or None when nothing was written yet or a
        writer kept it busy for READ_TRIES copies in a row. ``out`` (a 1-element array of
        ``dtype``) is reused when given."""
        if out is None:
            out = np.zeros(1, self.dtype)
        s = _read(self.seq, self.body, out.view(np.uint8), READ_TRIES)
        if s <= 0:
            return None
        return out[0]

    @property
    def count(self) -> int:
        """How many writes were completed (the counter halved)."""
        return int(self.seq[0]) // 2


class Slots:
    """Several slots laid out one after the other: ``Slots({"req": dtype, ...})``, then
    ``region = SharedRegion(slots.size)`` and ``slots.slot(region, "req")``."""

    def __init__(self, dtypes: dict[str, np.dtype]):
        self.dtypes = dict(dtypes)
        self.offsets = {}
        at = 0
        for name, dt in self.dtypes.items():
            self.offsets[name] = at
            at += SEQ_BYTES + dt.itemsize
        self.size = max(at, 1)

    def slot(self, region: SharedRegion, name: str) -> Slot:
        dt, at = self.dtypes[name], self.offsets[name]
        raw = region.bytes[at: at + SEQ_BYTES + dt.itemsize]
        return Slot(dt, raw[:SEQ_BYTES].view(np.int64), raw[SEQ_BYTES:])
