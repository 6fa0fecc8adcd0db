"""The optimizer's result and the slot it is published in.

The optimizer (its thread, or its process) writes each :class:`OptimizerResult` into the one
slot of a :class:`ResultBoard`, a small shared memory region of its own; everyone who needs the
newest result reads that slot: the frame loop (telemetry, records), and the control loop, in
the daemon's thread or in its own process (the region's file descriptor is passed to it), each
with its own reader. No part relays the result to another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import shm
from .codec import RecordCodec


@dataclass(frozen=True)
class OptimizerResult:
    """One frame's result: the imaginary arm's configuration q_d(t*) (rad) the actual arm is
    pulled towards, with what the GA and the selector found."""

    seq: int  # counts results from 1
    t_done_s: float  # monotonic time it was computed (s)
    t_path_s: float  # path time of the request (s)
    q_target: np.ndarray
    S: float  # GA best at t*
    S_reachable: float
    E: float
    U: float
    generation: int
    mean_S: float
    eval_time_s: float
    source: int  # 0 held, else amsipd.preview.pipeline.SOURCES
    workpiece_version: int
    q_best: np.ndarray | None = None  # the GA's best at t* (rad; NaN while it has none)


def result_codec(n: int) -> RecordCodec:
    """The record of an OptimizerResult for ``n`` joints."""
    return RecordCodec(OptimizerResult, {"q_target": (n,), "q_best": (n,)})


class ResultBoard:
    """The slot of the newest OptimizerResult, in a region of its own (``fd``, ``size``: what a
    child process needs to read it, :meth:`attach`). One writer (:meth:`publish`); each reader
    reads with its own buffer (:meth:`reader`, :meth:`targets`)."""

    def __init__(self, n: int, region: shm.SharedRegion | None = None):
        self.n = n
        self.codec = result_codec(n)
        self.slots = shm.Slots({"result": self.codec.dtype})
        self.region = region if region is not None else shm.SharedRegion(self.slots.size)
        self.slot = self.slots.slot(self.region, "result")
        self._rec = self.codec.record()

    @classmethod
    def attach(cls, n: int, fd: int, size: int) -> "ResultBoard":
        """The board whose region the parent passed as ``fd`` (its ``size`` bytes)."""
        return cls(n, shm.SharedRegion.attach(fd, size))

    @property
    def fd(self) -> int:
        return self.region.fd

    @property
    def size(self) -> int:
        return self.region.size

    def publish(self, result: OptimizerResult) -> None:
        """The writer's side (one thread of one process)."""
        self.codec.pack(result, self._rec)
        self.slot.write(self._rec)

    def reader(self) -> "ResultReader":
        return ResultReader(self)

    def targets(self) -> "TargetReader":
        return TargetReader(self)

    def close(self) -> None:
        self.slot = None
        self.region.close()


class ResultReader:
    """The newest OptimizerResult, whole (allocates a new one when it changes: for the frame
    loop's rate, not the control loop's)."""

    def __init__(self, board: ResultBoard):
        self.board, self.out = board, board.codec.record()
        self.last: OptimizerResult | None = None

    def __call__(self) -> OptimizerResult | None:
        r = self.board.slot.read(self.out)
        if r is not None and int(r["seq"]) > 0 and (self.last is None or int(r["seq"]) != self.last.seq):
            self.last = self.board.codec.unpack(r)
        return self.last


class TargetReader:
    """The newest result as the control loop uses it, updated in place (nothing allocated per
    cycle): ``seq``, ``t_done_s`` and ``q_target``; calling it gives itself, or None before the
    first result."""

    def __init__(self, board: ResultBoard):
        self.slot, self.out = board.slot, board.codec.record()
        self.q_target = np.zeros(board.n)
        self.t_done_s = 0.0
        self.seq = 0

    def __call__(self) -> "TargetReader | None":
        r = self.slot.read(self.out)
        if r is None or int(r["seq"]) == 0:
            return None if self.seq == 0 else self
        if int(r["seq"]) != self.seq:
            self.seq = int(r["seq"])
            self.t_done_s = float(r["t_done_s"])
            self.q_target[:] = r["q_target"]
        return self
