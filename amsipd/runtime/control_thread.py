"""The control loop as a thread of the daemon (``loop.control_isolation: thread``): the driver
and :class:`amsipd.runtime.control_loop.ControlLoop` in this process, behind the same
:class:`amsipd.runtime.control_worker.ControlWorker` face as the control process.

It serves the tests that read the simulated driver or patch the loop in the daemon's own
process; the shipped configurations run the control process. The loop reads the optimizer's
result board itself, as the control process does.
"""

from __future__ import annotations

import logging
import os
import threading
import time

import numpy as np

from hal import ArmDriver, HalError, Summarized

from ..core.model import HandPath, Workpiece
from .control_loop import TARGET_LATENCY_ENV, ControlLoop
from .control_common import StartError, shutdown_driver, start_driver
from .results import ResultBoard
from .timing import GIL_PROBE_ENV, CycleStats, gil_probe

log = logging.getLogger("amsipd")


class ControlThread:
    """The control loop in a thread of the daemon; see :class:`ControlWorker` for the methods.
    Parameters as :func:`amsipd.runtime.control_worker.make_control`'s."""

    shutdown_s = 0.5  # the driver's deactivate and shutdown (s)

    def __init__(self, cfg, world, controller, q_start: np.ndarray, stats_capacity: int,
                 results: ResultBoard):
        self.cfg, self.world, self.controller = cfg, world, controller
        self.path: HandPath = world.scene.path
        self.q_start = q_start
        self.results = results
        self.stats = CycleStats(int(stats_capacity))
        # the bench's probes (None unless asked for)
        self.gil_stats = CycleStats(int(1000 * 600)) if os.environ.get(GIL_PROBE_ENV) else None
        self.latency_stats = CycleStats() if os.environ.get(TARGET_LATENCY_ENV) else None
        self.driver: ArmDriver | None = None
        self.loop: ControlLoop | None = None
        self.first_cycle = threading.Event()  # replaced by the loop's once it is built
        self._stop = threading.Event()
        self._failure: tuple[int, str, float] | None = None
        self._threads: list[threading.Thread] = []
        self._emergency: threading.Thread | None = None
        self._path_version = 0

    # -- start -----------------------------------------------------------------------------
    def spawn(self) -> None:
        """Configure and activate the driver, and build the loop around it. Raises StartError
        (exit 3) when the driver does not start."""
        cfg = self.cfg
        try:
            self.driver = start_driver(cfg, self.world.arm, self.q_start)
        except StartError as e:
            self.driver = e.driver  # shut down by stop()
            raise
        self.loop = ControlLoop(self.driver, cfg.driver.name, self.path, self.controller, cfg.loop,
                                cfg.realtime, cfg.tracking, self.results.targets(),
                                self.stats, self._fail, self._stop)
        self.loop.target_latency = self.latency_stats
        self.first_cycle = self.loop.first_cycle

    def wait_armed(self, stop: threading.Event, timeout_s: float) -> None:
        """Nothing to wait for: :meth:`spawn` armed the driver."""

    def go(self) -> None:
        self._start("control", self.loop.run)
        if self.gil_stats is not None:
            self._start("gil-probe", lambda: gil_probe(self.cfg.realtime, self.gil_stats, self._stop))

    def _start(self, name: str, target) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(t)
        t.start()

    def armed_q(self) -> np.ndarray:
        return self.driver.read().q_rad

    # -- what the frame loop hands over ------------------------------------------------------
    def hold(self, held: bool) -> None:
        self.loop.hold(held)

    def use_workpiece(self, wp: Workpiece) -> None:
        self.controller.use_workpiece(wp)

    def use_path(self, path: HandPath | None, restart: bool = False) -> int:
        self._path_version += 1
        self.loop.use_path(path, restart, self._path_version)
        if path is not None:
            self.path = path
        return self._path_version

    def set_controller(self, controller) -> None:
        self.controller = controller
        if self.loop is not None:
            self.loop.set_controller(controller)

    # -- what the loop hands back ------------------------------------------------------------
    @property
    def sample(self):
        return None if self.loop is None else self.loop.sample

    @property
    def lifecycle(self) -> str:
        return "?" if self.driver is None else self.driver.state.value

    @property
    def stopped_at(self) -> float | None:
        return None if self.loop is None else self.loop.stopped_at

    def _fail(self, code: int, message: str) -> None:
        if self._failure is None:
            self._failure = (int(code), message, time.monotonic())
        self._stop.set()

    def failure(self) -> tuple[int, str, float] | None:
        return self._failure

    def stopped_by_signal(self) -> str | None:
        return None  # the daemon's signals are the daemon's

    def health(self, now_s: float, stall_s: float) -> str | None:
        """None while the loop cycles; else what is wrong. A loop that stalls cannot stop the
        arm: a thread of its own stops it at once (the driver's stop), with a line."""
        why = None if self.loop is None else self.loop.health(now_s, stall_s)
        if why is not None and self._emergency is None:
            self._stop.set()
            self._emergency = threading.Thread(target=self._emergency_stop, name="stop", daemon=True)
            self._emergency.start()
        return why

    def _emergency_stop(self) -> None:
        try:
            self.driver.stop()
            log.error("the arm was stopped from the main thread (the control loop stalled)")
        except HalError as e:
            log.error("driver %s: emergency stop failed: %s", self.cfg.driver.name, e)

    def healthy(self, now_s: float, stall_s: float) -> bool:
        t = self._threads[0] if self._threads else None
        return t is not None and t.is_alive() and self.first_cycle.is_set() and \
            now_s - self.loop.heartbeat_s <= stall_s

    def driver_summary(self) -> dict:
        if isinstance(self.driver, Summarized):
            try:
                return dict(self.driver.summary())
            except Exception as e:  # noqa: BLE001 - the report goes on without them
                log.error("driver %s: its summary failed: %s", self.cfg.driver.name, e)
        return {}

    # -- stop ---------------------------------------------------------------------------------
    def request_stop(self) -> None:
        """Zero velocity at the loop's next cycle (its last act)."""
        self._stop.set()

    def wait_stopped(self, timeout_s: float) -> None:
        """Until the loop's thread has ended (its last act is the zero command), at most
        ``timeout_s``."""
        t_end = time.monotonic() + timeout_s
        for t in self._threads:
            t.join(max(0.0, t_end - time.monotonic()))

    def threads_left(self) -> list[str]:
        """The names of this worker's threads still running (a loop stuck in a driver call)."""
        return [t.name for t in self._threads if t.is_alive()]

    def stop(self) -> None:
        """Stop the arm from here when the loop did not (it died or hangs; an error line once
        it had cycled), then deactivate and shut the driver down."""
        d = self.driver
        if d is None:
            return
        if self.stopped_at is None:
            if self.first_cycle.is_set():
                log.error("the control thread did not stop the arm: stopping it from the main thread")
            try:
                d.stop()
            except HalError as e:
                log.error("driver %s: stop failed: %s", self.cfg.driver.name, e)
        shutdown_driver(d, self.cfg.driver.name)
