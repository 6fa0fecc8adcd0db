"""The control thread: read the arm -> the preview control law with its safety layer -> write the
command, at ``loop.control_rate_hz`` on absolute deadlines (ros2_control's read -> update ->
write).

It is the only writer of commands and the part that always stops the arm: a driver fault, a
stale arm state or a stop request (a fault elsewhere, SIGTERM, the end of --duration) ends the
loop at the next cycle, and its last act is a zero command (``ArmDriver.stop``). It hands a small
immutable :class:`ArmSample` to the frame loop (a latest-value slot: one attribute).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hal import ArmDriver, HalError, Lifecycle

from ..core.model import HandPath
from ..preview.control import PreviewController
from ..schema.daemon import LoopSection, RealtimeSection
from .exits import Exit
from .realtime import sched_fifo, tight_timer_slack
from .sdnotify import Notifier
from .timing import CycleStats, Metronome

log = logging.getLogger("amsipd")


@dataclass(frozen=True)
class ArmSample:
    """What the control thread last saw and sent."""

    t_mono: float  # monotonic time of the cycle (s)
    t_path: float  # path time (s)
    q: np.ndarray  # (n,) rad
    qdot: np.ndarray  # (n,) rad/s
    command: np.ndarray  # (n,) rad/s
    held: bool  # True: the optimizer result was stale, the shape was held


class ControlLoop:
    """The control thread's body (:meth:`run`).

    ``controller`` may be replaced while it runs (a reload): each cycle reads the attribute once.
    ``fail(code, message)`` records a fault and asks every part to stop; ``stop`` is that request.
    """

    def __init__(self, driver: ArmDriver, driver_name: str, path: HandPath,
                 controller: PreviewController, loop: LoopSection, realtime: RealtimeSection,
                 latest_result: Callable, notify: Notifier, stats: CycleStats,
                 fail: Callable[[int, str], None], stop: threading.Event):
        self.driver, self.driver_name, self.path = driver, driver_name, path
        self.controller = controller
        self.loop, self.realtime = loop, realtime
        self.latest_result = latest_result
        self.notify, self.stats = notify, stats
        self.fail, self.stop = fail, stop
        self.sample: ArmSample | None = None
        self.first_cycle = threading.Event()
        self.heartbeat_s = time.monotonic()
        self.t0 = 0.0  # monotonic time of path time 0 (set before the thread starts)
        self.stopped_at: float | None = None  # monotonic time of the final zero command

    def run(self) -> None:
        sched_fifo(self.realtime, "control")
        tight_timer_slack()
        dt = 1.0 / self.loop.control_rate_hz
        metro = Metronome(self.loop.control_rate_hz, self.stats)
        ts = np.empty(2)  # the two path times of a cycle (s)
        last_ping = 0.0
        try:
            while True:
                metro.wait(self.stop)
                if self.stop.is_set():
                    break
                now = time.monotonic()
                self.heartbeat_s = now
                if not self._cycle(now, dt, ts):
                    break
                wd = self.notify.watchdog_s
                if wd and now - last_ping >= wd / 2:
                    self.notify.watchdog()  # only from here: only while this loop is healthy
                    last_ping = now
        except HalError as e:  # raised by write() when the fault comes up between calls
            self.fail(Exit.DRIVER_FAULT, f"driver {self.driver_name} faulted: {e}")
        except Exception as e:
            self.fail(Exit.DRIVER_FAULT, f"control loop: {type(e).__name__}: {e}")
        finally:
            self.stop_arm()

    def _cycle(self, now: float, dt: float, ts: np.ndarray) -> bool:
        """One read -> law -> write; False when the arm must stop."""
        state = self.driver.read()
        if state.faults or state.state is Lifecycle.ERROR:
            self.fail(Exit.DRIVER_FAULT, f"driver {self.driver_name} faulted: "
                      f"{'; '.join(state.faults) or state.state.value}")
            return False
        age = now - state.t_s
        if age > self.loop.state_stale_s:
            self.fail(Exit.DRIVER_FAULT, f"arm state from {self.driver_name} is {age:.3f} s old "
                      f"(limit loop.state_stale_s = {self.loop.state_stale_s} s): stopping the arm")
            return False
        t_path = now - self.t0
        res = self.latest_result()
        held = res is None or now - res.t_done_s > self.loop.optimizer_stale_s
        q_target = state.q_rad if held else res.q_target
        ts[0], ts[1] = t_path, t_path + dt
        r = self.path.position(ts)  # r_d now and one cycle ahead, in one call
        rdot = (r[1] - r[0]) / dt
        cmd = self.controller.command(state.q_rad, r[0], rdot, q_target, dt)
        if self.stop.is_set():  # a stop came during the cycle: no new motion, the zero follows
            return False
        self.driver.write(cmd.qdot)
        self.sample = ArmSample(now, t_path, state.q_rad, state.qdot_rad_s, cmd.qdot, held)
        self.first_cycle.set()
        return True

    def stop_arm(self) -> bool:
        """Zero velocity and brakes now; True when the driver took it (logged either way)."""
        try:
            self.driver.stop()
        except Exception as e:  # the driver's own stop failing is logged, never hidden
            log.error("stopping the arm failed: %s: %s", type(e).__name__, e)
            return False
        if self.stopped_at is None:
            self.stopped_at = time.monotonic()
            log.info("control loop ended: zero velocity commanded, arm stopped")
        return True
