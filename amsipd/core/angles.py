"""Joint angles, one rule each: wrapping to [-pi, pi), which joints are continuous, the short way
between two configurations and integration within the limits.

Plain numpy and math (no numba): the simulation driver uses it too. The compiled kernels compile
:func:`wrap` itself (:data:`amsipd.core.kernels.wrap_one`), so the rule exists once.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
FULL_TURN_TOLERANCE_RAD = 1e-9  # limits spanning 2 pi minus this make a continuous joint


def wrap(angle_rad):
    """Angle(s) (rad) wrapped to [-pi, pi): a float or an array (not a list)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def continuous(lower_rad, upper_rad) -> np.ndarray:
    """(n,) bool: joints whose limits span the whole circle turn without a stop (as URDF's
    continuous joints); their angles wrap."""
    span = np.asarray(upper_rad, float) - np.asarray(lower_rad, float)
    return span >= TWO_PI - FULL_TURN_TOLERANCE_RAD


def joint_diff(q_to_rad, q_from_rad, cont: np.ndarray) -> np.ndarray:
    """q_to - q_from (rad), the short way round on the continuous joints ``cont``."""
    d = np.asarray(q_to_rad, float) - np.asarray(q_from_rad, float)
    return np.where(cont, wrap(d), d)


def integrate(q_rad, qdot_rad_s, dt_s: float, lower_rad, upper_rad, cont: np.ndarray) -> np.ndarray:
    """q + qdot dt (rad): continuous joints wrapped, the others clamped to their limits."""
    q = np.asarray(q_rad, float) + np.asarray(qdot_rad_s, float) * dt_s
    return np.where(cont, wrap(q), np.clip(q, lower_rad, upper_rad))


def unwrap_towards(q_rad, ref_rad):
    """``q`` moved by whole turns to lie within pi of ``ref`` (rad), on every joint."""
    return ref_rad + wrap(q_rad - ref_rad)


def as_batch(arm, q) -> tuple[np.ndarray, tuple[int, ...]]:
    """Configurations q (..., n) of ``arm`` (an ArmModel) -> a C-contiguous, writable float64
    (N, n) view or copy, and the leading shape; ValueError naming the shape for a wrong one.
    Writable: a read-only q (a driver's sample, a broadcast) is copied, so that the compiled
    kernels meet one array type (numba compiles and loads a read-only array's signature apart)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (arm.n,):
        raise ValueError(f"q has shape {q.shape}; {arm.name} needs (..., {arm.n}) joint angles (rad)")
    lead = q.shape[:-1]
    qb = np.ascontiguousarray(q.reshape(-1, arm.n))
    return (qb if qb.flags.writeable else qb.copy()), lead
