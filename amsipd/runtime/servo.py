"""Compensation of the servo's lag (issue: 1.5 mm at the path's corners in real time against
0.4 mm offline, from the simulated servo's 20 ms lag).

The velocity servo is modelled as first order, qdot' = (u - qdot) / tau. Over one control
period dt with the command u held, qdot reaches u + (qdot_n - u) a, a = exp(-dt / tau). The
command that brings the joint velocity to the law's velocity v by the end of the period, from the
measured velocity qdot_n, is u = (v - a qdot_n) / (1 - a) (deadbeat). What remains is about half a
control period of the velocity change at a corner (v dt / 2), so a higher control rate helps.
The measured velocity's noise is amplified by 1 / (1 - a): 2.5x at 100 Hz, 10x at 500 Hz with
tau = 20 ms.
"""

from __future__ import annotations

import math

import numpy as np


class ServoLead:
    """``servo_time_constant_s`` 0 disables it (the command is the law's velocity)."""

    def __init__(self, time_constant_s: float, dt_s: float, vmax_rad_s: np.ndarray,
                 gain: float = 1.0):
        a = math.exp(-dt_s / time_constant_s) if time_constant_s > 0 else 0.0
        self.k = gain * a / (1.0 - a)  # gain 1: deadbeat
        self.vmax = np.asarray(vmax_rad_s, float)
        self.out = np.empty_like(self.vmax)

    def command(self, qdot_law: np.ndarray, qdot_measured: np.ndarray) -> np.ndarray:
        """The servo command (rad/s) u = v + k (v - qdot_measured), k = gain a / (1 - a), scaled
        uniformly, direction kept, to the velocity limits."""
        if self.k == 0.0:
            return qdot_law
        np.subtract(qdot_law, qdot_measured, out=self.out)
        self.out *= self.k
        self.out += qdot_law
        ratio = float(np.max(np.abs(self.out) / self.vmax))
        if ratio > 1.0:
            self.out /= ratio
        return self.out.copy()
