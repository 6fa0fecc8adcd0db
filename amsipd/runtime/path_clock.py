"""The path clock: the time along the desired path r_d(t), advanced by the control thread at a
rate in [0, 1] of real time. It waits for the arm: past a soft tracking error the rate falls,
at the hard error (the path tolerance, as ros2_control's joint trajectory controller's) the arm
must be stopped; a clock held (rate ~ 0) too long is the same fault. The error is the TCP's
position's (m) and, for an axis or a pose task, its orientation's (deg), each with its own soft
and hard bound: the rate is the lower of the two. Other parts may cap the
rate (degraded perception slows the arm to a stop); the arm then stands still on the path
without that counting as a fault.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.model import HandPath
from ..core.pathgeom import corner_indices
from ..schema.daemon import TrackingSection

RATE_SLEW_PER_S = 4.0  # the rate changes at most this much per second: no velocity steps
HELD_RATE = 0.02  # below this the clock counts as held


@dataclass
class ClockState:
    t_s: float  # path time at the start of this cycle (s)
    t_next_s: float  # ... and at its end
    rate: float  # path seconds per second during it
    fault: str | None  # why the arm must stop (None: fine)


def corner_arclengths(path: HandPath) -> np.ndarray:
    """Arclengths (m) of the path's ends (0 and its whole length, also for a piece of a path
    seen by the camera) and of its corners (:func:`amsipd.core.pathgeom.corner_indices`):
    where the hand's velocity would step."""
    inner = path.cum_s_m[corner_indices(path.vertices_m, path.cum_s_m)]
    return np.concatenate([[0.0], inner, [path.duration_s * path.speed_m_s]])


class PathClock:
    """Stepped once per control cycle with the hand's newest tracking error (:meth:`step`).

    With ``tracking.corner_accel_m_s2`` > 0 the clock also caps its rate near each corner and at
    the path's ends (:func:`corner_arclengths`): the hand's speed is at most sqrt(v_c^2 + 2 a d)
    at a distance d (m) along the path from a corner, v_c = corner_speed_fraction x the path
    speed, so its velocity never steps and the servo's lag has no step to lag behind."""

    def __init__(self, tracking: TrackingSection, duration_s: float, path: HandPath | None = None):
        self.cfg = tracking
        self.duration_s = duration_s
        self.speed_m_s = 1.0
        self.corners = np.zeros(0)
        if path is not None:
            self.use_path(path)
        self.t_s = 0.0
        self.rate = 1.0
        self.cap = 1.0  # set by other parts (perception): the highest rate they allow
        self.held_s = 0.0  # how long the tracking error has held the clock

    def use_path(self, path: HandPath) -> None:
        """The path's speed, duration and corners from now on (a new path from the camera); the
        clock's time and rate carry on."""
        self.speed_m_s, self.duration_s = path.speed_m_s, path.duration_s
        self.corners = corner_arclengths(path) if self.cfg.corner_accel_m_s2 > 0 else np.zeros(0)

    def corner_rate(self, t_s: float) -> float:
        """The rate the corners allow at path time ``t_s`` (1 far from every corner)."""
        if self.corners.size == 0:
            return 1.0
        s = t_s * self.speed_m_s
        k = int(np.searchsorted(self.corners, s))
        d = min(abs(s - self.corners[max(k - 1, 0)]), abs(self.corners[min(k, self.corners.size - 1)] - s))
        v_c = self.cfg.corner_speed_fraction * self.speed_m_s
        return min(1.0, math.sqrt(v_c * v_c + 2.0 * self.cfg.corner_accel_m_s2 * d) / self.speed_m_s)

    def error_rate(self, error_m: float, error_deg: float = math.nan) -> float:
        """The rate the tracking error allows: 1 below slow_error_m (and slow_error_deg), 0 at
        stop_error_m (or stop_error_deg); an orientation error of NaN (a position task) sets no
        bound."""
        lo, hi = self.cfg.slow_error_m, self.cfg.stop_error_m
        rate = min(1.0, max(0.0, (hi - error_m) / (hi - lo)))
        if error_deg == error_deg:  # not NaN
            lo, hi = self.cfg.slow_error_deg, self.cfg.stop_error_deg
            rate = min(rate, max(0.0, (hi - error_deg) / (hi - lo)))
        return rate

    def step(self, elapsed_s: float, error_m: float, dt_s: float,
             error_deg: float = math.nan) -> ClockState:
        """The control cycle that starts now, ``elapsed_s`` (s) after the previous one (0 for
        the first): the path advanced meanwhile at the rate then in force; the new rate follows
        from the hand's newest error ``error_m`` (m) and its orientation's ``error_deg`` (deg;
        NaN for a position task), the cap and the corners; ``t_next_s`` is where the path will
        be one period ``dt_s`` (s) on."""
        cfg = self.cfg
        t0 = self.t_s = self.t_s + self.rate * elapsed_s
        if not error_m < cfg.stop_error_m:  # NaN included
            return ClockState(t0, t0, 0.0, f"the hand is {1e3 * error_m:.1f} mm from the path at "
                              f"t = {t0:.2f} s (path tolerance tracking.stop_error_m = "
                              f"{1e3 * cfg.stop_error_m:g} mm): the arm cannot follow it here (a "
                              "target out of reach, a joint at its limit, an obstacle?)")
        if error_deg >= cfg.stop_error_deg:
            return ClockState(t0, t0, 0.0, f"the TCP's orientation is {error_deg:.2f} deg from "
                              f"the path's at t = {t0:.2f} s (path tolerance "
                              f"tracking.stop_error_deg = {cfg.stop_error_deg:g} deg): the arm "
                              "cannot follow it here (an orientation out of reach, a joint at its "
                              "limit?)")
        by_error = self.error_rate(error_m, error_deg)
        want = min(by_error, self.cap)
        step = RATE_SLEW_PER_S * max(elapsed_s, dt_s)
        self.rate = max(want, self.rate - step) if want < self.rate else min(want, self.rate + step)
        # the corner profile is smooth by construction (acceleration corner_accel_m_s2): after
        # the slew, so that the hand really slows into the corner
        self.rate = min(self.rate, self.corner_rate(t0))
        held = by_error < HELD_RATE and t0 < self.duration_s
        self.held_s = self.held_s + elapsed_s if held else 0.0
        t1 = t0 + self.rate * dt_s
        if self.held_s > cfg.held_limit_s:
            turned = f", orientation {error_deg:.2f} deg" if error_deg == error_deg else ""
            return ClockState(t0, t1, self.rate, f"the path clock has waited "
                              f"{self.held_s:.1f} s for the hand at t = {t0:.2f} s (limit "
                              f"tracking.held_limit_s = {cfg.held_limit_s:g} s; error "
                              f"{1e3 * error_m:.1f} mm{turned}): the arm cannot follow the path "
                              "here")
        return ClockState(t0, t1, self.rate, None)
