"""The control side of the daemon, as the optimizer's is (:mod:`amsipd.runtime.worker`): one
face, :class:`ControlWorker`, and one factory, :func:`make_control`, that picks the place the
control loop and the driver run in (``loop.control_isolation``): a process of their own
(:class:`amsipd.runtime.control_process.ControlProcess`, the shipped configurations) or a
thread of the daemon (:class:`amsipd.runtime.control_thread.ControlThread`). Nothing else in
the daemon asks which.

Either way the loop reads the optimizer's newest result from the optimizer's result board
itself (:class:`amsipd.runtime.results.ResultBoard`); the frame loop hands it the workpiece, the
camera's path and the hold; the supervisor asks it for its failure and health; the shutdown
tells it to stop and waits, bounded, for its zero command and its driver's shutdown.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Protocol

import numpy as np

from ..core.model import HandPath, Workpiece
from .codec import WorkpieceCapacity
from .control_process import ControlProcess
from .control_thread import ControlThread
from .results import ResultBoard
from .timing import CycleStats

class ControlWorker(Protocol):
    """What the daemon needs of its control side (thread or process)."""

    controller: object  # the daemon-side PreviewController (its scene: what the frame loop judges)
    path: HandPath  # the path followed
    driver: object | None  # the driver, where it lives in the daemon (None: in the child)
    first_cycle: object  # .is_set(): the first command was written
    stats: CycleStats  # the control loop's cycle statistics
    gil_stats: CycleStats | None  # the GIL probe's (GIL_PROBE_ENV), or None
    latency_stats: CycleStats | None  # result-to-command latency (TARGET_LATENCY_ENV), or None
    shutdown_s: float  # how long :meth:`stop` may take

    # start: spawn (the driver configured and activated, or under way), wait_armed, go
    def spawn(self) -> None: ...

    def wait_armed(self, stop: threading.Event, timeout_s: float) -> None: ...

    def go(self) -> None: ...

    def armed_q(self) -> np.ndarray | None: ...

    # the frame loop's inputs
    def hold(self, held: bool) -> None: ...

    def use_workpiece(self, wp: Workpiece) -> None: ...

    def use_path(self, path: HandPath | None, restart: bool = False) -> int: ...

    def set_controller(self, controller) -> None: ...

    # what it hands back
    @property
    def sample(self): ...

    @property
    def lifecycle(self) -> str: ...

    @property
    def stopped_at(self) -> float | None: ...

    def failure(self) -> tuple[int, str, float] | None: ...

    def stopped_by_signal(self) -> str | None: ...

    def health(self, now_s: float, stall_s: float) -> str | None: ...

    def healthy(self, now_s: float, stall_s: float) -> bool: ...

    def driver_summary(self) -> dict: ...

    # stop
    def request_stop(self) -> None: ...

    def wait_stopped(self, timeout_s: float) -> None: ...

    def threads_left(self) -> list[str]: ...

    def stop(self) -> None: ...


def make_control(cfg, world, controller, q_start: np.ndarray, stats_capacity: int,
                 config_file: Path | str, results: ResultBoard,
                 capacity: WorkpieceCapacity) -> ControlWorker:
    """The control side for ``cfg.loop.control_isolation``. ``controller`` the daemon-side
    control law (its scene is what the frame loop judges on), ``q_start`` the start shape for a
    driver that can be placed, ``stats_capacity`` cycles of statistics kept, ``results`` the
    optimizer's result board, ``capacity`` the shared memory's for workpieces."""
    if cfg.loop.control_isolation == "process":
        return ControlProcess(cfg, world, controller, q_start, stats_capacity, str(config_file),
                              results, capacity)
    return ControlThread(cfg, world, controller, q_start, stats_capacity, results)
