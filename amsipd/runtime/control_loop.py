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
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hal import ArmDriver, HalError, Lifecycle

from ..core.model import HandPath
from ..preview.control import PreviewController
from ..schema.daemon import LoopSection, RealtimeSection, TrackingSection
from .exits import Exit
from .path_clock import PathClock
from .realtime import sched_fifo, tight_timer_slack
from .servo import ServoLead
from .timing import CycleStats, Metronome

log = logging.getLogger("amsipd")

# the safety layer's horizon follows the longest recent gap between commands (ControlLoop._horizon)
GAP_DECAY_S = 0.3  # its time constant (s)
GAP_HORIZON_MAX_S = 0.05  # at most this (s): a longer gap is a stall the supervisor judges
# The bench's latency probe (bench/bench_target_latency.py): with this set, the control loop
# records, for each optimizer result, the time from its computation (its t_done_s) to the end of
# the first cycle that commanded from it (ControlLoop.target_latency)
TARGET_LATENCY_ENV = "AMSIPD_TARGET_LATENCY_PROBE"


@dataclass(frozen=True)
class ArmSample:
    """What the control thread last saw and sent."""

    t_mono: float  # monotonic time of the cycle (s)
    t_path: float  # path time (s)
    q: np.ndarray  # (n,) rad
    qdot: np.ndarray  # (n,) rad/s
    command: np.ndarray  # (n,) rad/s
    held: bool  # True: the optimizer result was stale, the shape was held
    rate: float = 1.0  # the path clock's rate (1: real time, 0: waiting for the arm)
    error_m: float = 0.0  # the hand's distance from r_d at this cycle (m)
    error_deg: float = float("nan")  # the TCP's orientation error (deg; NaN: a position task)
    path_seq: int = 0  # the version of the path order this cycle followed (ControlLoop.use_path)


class ControlLoop:
    """The control thread's body (:meth:`run`).

    ``controller`` may be replaced while it runs (a reload): each cycle reads the attribute once.
    ``fail(code, message)`` records a fault and asks every part to stop; ``stop`` is that request.
    ``clock`` is the path clock (:class:`PathClock`), ``servo`` the lag compensation.
    """

    def __init__(self, driver: ArmDriver, driver_name: str, path: HandPath,
                 controller: PreviewController, loop: LoopSection, realtime: RealtimeSection,
                 tracking: TrackingSection, latest_result: Callable,
                 stats: CycleStats, fail: Callable[[int, str], None], stop: threading.Event,
                 cpu: bool = True):
        self.driver, self.driver_name, self.path = driver, driver_name, path
        self.controller = controller
        self.loop, self.realtime = loop, realtime
        self.latest_result = latest_result
        self.stats = stats
        self.fail, self.stop = fail, stop
        dt = 1.0 / loop.control_rate_hz
        self.clock = PathClock(tracking, path.duration_s, path)
        self.clock.rate = 0.0  # the arm starts from rest: the clock slews up once let go
        self.servo = ServoLead(tracking.servo_time_constant_s, dt, driver.arm.vmax_rad_s,
                               tracking.servo_lead_gain)
        self.sample: ArmSample | None = None
        self.first_cycle = threading.Event()
        self.heartbeat_s = time.monotonic()
        self.stopped_at: float | None = None  # monotonic time of the final zero command
        self.unsafe_cycles = 0  # cycles held because the safety layer found no safe command
        self._error_m = 0.0
        self._error_deg = math.nan  # the orientation's (deg; NaN: a position task)
        self._zero = np.zeros(driver.arm.n)
        self._arm = controller.arm
        self._target_gain = 1.0 - math.exp(-dt / tracking.target_filter_s) if \
            tracking.target_filter_s > 0 else 1.0
        self._q_target: np.ndarray | None = None  # the filtered target (rad)
        self.hold_shape = False  # set by the frame loop while perception is degraded
        # no path to follow (no job): every command zero, the arm's state still read and judged
        self.idle = False
        self.path_version = 0  # the order being followed (the samples carry it)
        self._nan = float("nan")
        self._last_now: float | None = None
        self._gap_s = 0.0  # the longest recent gap between two commands (s), see _horizon
        self._ts = np.empty(2)  # the two path times of a cycle (s)
        self.cpu = cpu  # measure each cycle's CPU time (the control process does)
        self.target_latency: CycleStats | None = None  # TARGET_LATENCY_ENV's record, or None
        self._latency_seq = 0
        # hooks of the control process (amsipd.runtime.control_child): the daemon's inputs
        # before a cycle, the sample out after it
        self.before_cycle: Callable[[], None] | None = None
        self.after_cycle: Callable[[], None] | None = None

    def run(self) -> None:
        sched_fifo(self.realtime, "control")
        tight_timer_slack()
        dt = 1.0 / self.loop.control_rate_hz
        metro = Metronome(self.loop.control_rate_hz, self.stats, cpu=self.cpu)
        before, after = self.before_cycle, self.after_cycle
        try:
            while True:
                metro.wait(self.stop)
                if before is not None:
                    before()
                if self.stop.is_set():
                    break
                now = time.monotonic()
                self.heartbeat_s = now
                if not self._cycle(now, dt):
                    break
                if after is not None:
                    after()
        except HalError as e:  # raised by write() when the fault comes up between calls
            self.fail(Exit.DRIVER_FAULT, f"driver {self.driver_name} faulted: {e}")
        except Exception as e:
            self.fail(Exit.LOOP, f"control loop: {type(e).__name__}: {e}")
        finally:
            self.stop_arm()

    def _cycle(self, now: float, dt: float) -> bool:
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
        # the clock advances by the time that really passed: during a stall of the loop the arm
        # went on at its last command, and so does the path
        elapsed = 0.0 if self._last_now is None else now - self._last_now
        self._last_now = now
        if self.idle:  # no job: the arm held still, zero velocity on every joint
            if self.stop.is_set():
                return False
            self.driver.write(self._zero)
            self.sample = ArmSample(now, self.clock.t_s, state.q_rad, state.qdot_rad_s, self._zero,
                                    True, 0.0, 0.0, self._nan, self.path_version)
            self.first_cycle.set()
            return True
        horizon = self._horizon(elapsed, dt)
        clk = self.clock.step(elapsed, self._error_m, dt, self._error_deg)
        if clk.fault is not None:
            self.fail(Exit.PATH, clk.fault)
            return False
        res = self.latest_result()
        held = res is None or now - res.t_done_s > self.loop.optimizer_stale_s or self.hold_shape
        q_target = self._filtered_target(state.q_rad if held else res.q_target, state.q_rad)
        ts = self._ts
        ts[0], ts[1] = clk.t_s, clk.t_next_s
        # x_d now and the secant to one cycle ahead (r_d and rdot_d for a position task)
        ctl = self.controller
        x_d, xdot_d = ctl.desired(self.path, ts, dt)
        cmd = ctl.command(state.q_rad, x_d, xdot_d, q_target, max(horizon, ctl.cfg.lookahead_s))
        self._error_m, self._error_deg = cmd.error_m, cmd.error_deg
        if cmd.safe and cmd.repulsing and self.hold_shape:
            # held by the frame loop (no usable frame, never-seen space): the shape is held, so
            # the safety layer's escape through the null space is not sent. A standing hand's own
            # feedback (a fraction of a mm) can call for it where a body point is inside the
            # clearance; sent, it moved the blind arm at 0.25 x its velocity limits, 0.44 rad/s
            # after the servo lead. Standing still keeps every clearance
            qdot = self._zero
        elif cmd.safe:
            qdot = self.servo.command(cmd.qdot, state.qdot_rad_s)
        else:  # no command keeps the clearance and the joint limits: hold still, the clock waits
            qdot = self._zero
            self.unsafe_cycles += 1
            if self.unsafe_cycles == 1 or self.unsafe_cycles % 100 == 0:
                # while the frame loop holds the arm (no frame yet, never-seen space) that is
                # expected, and said by its own line
                log.log(logging.DEBUG if self.hold_shape else logging.WARNING,
                        "safety layer: no safe command at t = %.2f s (%d cycles so far): "
                        "holding the arm still", clk.t_s, self.unsafe_cycles)
        if self.stop.is_set():  # a stop came during the cycle: no new motion, the zero follows
            return False
        self.driver.write(qdot)
        lat = self.target_latency
        if lat is not None and res is not None and res.seq != self._latency_seq:
            self._latency_seq = res.seq
            lat.add(time.monotonic() - res.t_done_s, 0.0)
        self.sample = ArmSample(now, clk.t_s, state.q_rad, state.qdot_rad_s, qdot, held,
                                clk.rate, cmd.error_m, cmd.error_deg, self.path_version)
        self.first_cycle.set()
        return True

    def _horizon(self, elapsed_s: float, dt_s: float) -> float:
        """How far ahead (s) the safety layer judges this cycle's command: one period, or the
        longest gap between two commands of late (it decays with GAP_DECAY_S, at most
        GAP_HORIZON_MAX_S: a longer memory would keep the judgement pessimistic, and the arm
        held, long after a stall). The arm goes on at a command until the next one comes: when
        the machine stalls the loop for tens of milliseconds, a command judged only one period
        ahead can let the arm coast into the object before the next one."""
        self._gap_s = max(min(elapsed_s, GAP_HORIZON_MAX_S), self._gap_s * math.exp(-dt_s / GAP_DECAY_S))
        return max(dt_s, self._gap_s)

    def use_path(self, path: HandPath | None, restart: bool = False,
                 version: int | None = None) -> None:
        """Follow ``path`` from the next cycle on: on from the clock's time (a newer path from
        the camera, a cancel's shortened one), or with ``restart`` from path time 0 with the
        clock from rest (a job's approach, then its path). None: idle, every command zero (the
        last path stays, for the clock's time). ``version`` the order's, carried by the
        samples."""
        if version is not None:
            self.path_version = int(version)
        if path is None:
            self.idle = True
            return
        self.clock.use_path(path)
        self.path = path
        if restart:
            c = self.clock
            c.t_s, c.rate, c.held_s = 0.0, 0.0, 0.0
            self._error_m = 0.0
            self._q_target = None
        self.idle = False

    def use_workpiece(self, workpiece) -> None:
        """The safety layer judges around ``workpiece`` from the next cycle on."""
        self.controller.use_workpiece(workpiece)

    def hold(self, held: bool) -> None:
        """Hold the arm still (the shape held, the path clock capped at 0), or let it go."""
        self.hold_shape = bool(held)
        self.clock.cap = 0.0 if held else 1.0

    def set_controller(self, controller: PreviewController) -> None:
        """A reload's control law: the next cycle uses it (one attribute assignment)."""
        self.controller = controller

    @property
    def lifecycle(self) -> str:
        return self.driver.state.value

    def warm(self, q) -> None:
        """Call every compiled kernel a cycle calls, with the array types it will meet, before
        the first timed cycle (a first call loads or compiles it)."""
        q = np.asarray(q)
        ctl = self.controller
        ctl.command(q, *ctl.desired(self.path, np.zeros(2), 0.01), q, 0.01)
        self.path.position(np.zeros(2))

    def _filtered_target(self, q_target: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The target after the first-order filter (tracking.target_filter_s), the short way
        round on continuous joints; it starts at the arm's own shape."""
        if self._target_gain >= 1.0:
            return q_target
        if self._q_target is None:
            self._q_target = np.array(q, float)
        self._q_target += self._target_gain * self._arm.joint_diff(q_target, self._q_target)
        return self._q_target

    def health(self, now_s: float, stall_s: float) -> str | None:
        age = now_s - self.heartbeat_s
        if self.first_cycle.is_set() and self.stopped_at is None and age > stall_s:
            return f"the control loop has not cycled for {age:.2f} s (limit supervisor.control_s = {stall_s:g} s)"
        return None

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
