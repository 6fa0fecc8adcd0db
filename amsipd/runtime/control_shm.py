"""The control process's shared memory, as both sides see it: the region's layout
(:class:`Layout`), the ``arm`` slot's record (:func:`arm_codec`), the status codes, and the
child's command line (:func:`child_argv`). The daemon's side is
:mod:`amsipd.runtime.control_process`, the child's :mod:`amsipd.runtime.control_child`."""

from __future__ import annotations

from dataclasses import dataclass

from hal import Lifecycle

from . import shm
from .child import argv, parse_args
from .codec import RecordCodec, WorkpieceCapacity, path_dtype, workpiece_dtype
from .control_loop import ArmSample
from .timing import CycleStats

STARTING, ARMED, RUNNING, FAILED, STOPPED = 0, 1, 2, 3, 4
LIFECYCLES = tuple(Lifecycle)
MESSAGE_BYTES = 2000
CONTROL_JSON_BYTES = 8192
DRIVER_JSON_BYTES = 16384  # the driver's own figures (hal.Summarized), as JSON, after its shutdown
STATS_EVENTS = 4096
STATS_BLOCKS = 3  # the control loop's, the GIL probe's, the result-to-command latency's
# Fault injection for the tests and bench/bench_faults.py: with this set to S, the control
# process goes on cycling but stops updating its arm slot S s after it started.
INJECT_SILENT_ENV = "AMSIPD_INJECT_CONTROL_SILENT_S"


def arm_codec(n: int) -> RecordCodec:
    """The ``arm`` slot: an ArmSample, the driver's lifecycle (an index into LIFECYCLES), the
    time of the final zero command (0 before it) and the cycles run."""
    return RecordCodec(ArmSample, {"q": (n,), "qdot": (n,), "command": (n,)},
                       extra=(("lifecycle", "i8"), ("stopped_at", "f8"), ("cycles", "i8")))


# --------------------------------------------------------------------------- the region


@dataclass(frozen=True)
class Layout:
    """The region's slots and the statistics' place: ``n`` joints, ``m`` task dimension, the
    workpiece's capacities (polygon vertices, boxes, grid cells), the statistics' capacity."""

    n: int
    m: int
    polygon_cap: int
    boxes_cap: int
    cells_cap: int
    stats_cap: int

    @property
    def capacity(self) -> WorkpieceCapacity:
        return WorkpieceCapacity(self.polygon_cap, self.boxes_cap, self.cells_cap)

    def slots(self) -> shm.Slots:
        f8 = "f8"
        return shm.Slots({
            "inputs": shm.record_dtype(("go", "i8"), ("stop", "i8"), ("hold", "i8"), ("cap", f8)),
            "workpiece": workpiece_dtype(self.capacity),
            "path": path_dtype(self.m),
            "control": shm.record_dtype(("version", "i8"), ("length", "i8"),
                                        ("json", "u1", (CONTROL_JSON_BYTES,))),
            "arm": arm_codec(self.n).dtype,
            "status": shm.record_dtype(("state", "i8"), ("code", "i8"), ("detected_s", f8),
                                       ("length", "i8"), ("message", "u1", (MESSAGE_BYTES,))),
            "driver": shm.record_dtype(("length", "i8"), ("json", "u1", (DRIVER_JSON_BYTES,))),
        })

    @property
    def stats_bytes(self) -> int:
        return CycleStats.nbytes(self.stats_cap, STATS_EVENTS)

    def size(self) -> int:
        return self.slots().size + STATS_BLOCKS * self.stats_bytes + 8

    def stats(self, region: shm.SharedRegion, which: int = 0) -> CycleStats:
        """The control loop's statistics (0), the GIL probe's (1) or the result-to-command
        latency probe's (2), in the region."""
        at = (self.slots().size + 7) // 8 * 8 + which * self.stats_bytes
        return CycleStats(self.stats_cap, buffer=region.bytes[at: at + self.stats_bytes],
                          event_capacity=STATS_EVENTS)

    def args(self) -> str:
        return ",".join(map(str, (self.n, self.m, self.polygon_cap, self.boxes_cap, self.cells_cap,
                                  self.stats_cap)))

    @classmethod
    def parse(cls, text: str) -> "Layout":
        return cls(*(int(v) for v in text.split(",")))


def child_argv(config_json: str, config_file: str, q_start, layout: str, fd: int, size: int,
               wake_fd: int, parent: int, results: str = "-1,0") -> list[str]:
    """The control process's arguments; ``results`` the result board's "fd,size"."""
    return argv(config_json=config_json, config_file=config_file,
                q_start=",".join(repr(float(v)) for v in q_start), layout=layout, fd=fd,
                size=size, wake_fd=wake_fd, parent=parent, results=results)


def parse_child_args(args: list[str]):
    """The control process's arguments (:func:`child_argv`)."""
    return parse_args("amsipd.runtime.control_process", args,
                      ("--config-json", "--config-file", "--q-start", "--layout", "--results"),
                      ("--fd", "--size", "--wake-fd", "--parent"))
