"""Batched forward kinematics and position Jacobians of planar and DH chains.

Every function takes configurations ``q`` of shape (..., n) in rad and returns arrays with the
same leading shape: one configuration or a whole population goes through the same code.
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from .angles import as_batch  # noqa: F401  (q (..., n) as (N, n): imported from here too)
from .model import ArmModel


def frames(arm: ArmModel, q) -> np.ndarray:
    """Origins of frames 0..n (eq. 1: r_i = f_i(q)), (..., n+1, m) in m."""
    qb, lead = as_batch(arm, q)
    out = np.empty((qb.shape[0], arm.n + 1, 3))
    K.fk_batch(qb, arm.chain, out)
    return out[..., : arm.m].reshape(*lead, arm.n + 1, arm.m)


def hand(arm: ArmModel, q) -> np.ndarray:
    """Hand position r_n (..., m) in m."""
    return frames(arm, q)[..., -1, :]


def jacobian(arm: ArmModel, q, frame: int) -> np.ndarray:
    """Position Jacobian J_i = dr_i/dq of the origin of ``frame`` (eq. 2), (..., m, n) in m/rad."""
    if not 0 <= frame <= arm.n:
        raise ValueError(f"frame {frame} not in 0..{arm.n}")
    qb, lead = as_batch(arm, q)
    out = np.empty((qb.shape[0], arm.m, arm.n))
    K.jac_batch(qb, arm.chain, frame, arm.m, out)
    return out.reshape(*lead, arm.m, arm.n)


def null_projector(arm: ArmModel, q) -> np.ndarray:
    """N = I_n - J_n^+ J_n (eq. 3), (..., n, n)."""
    Jn = jacobian(arm, q, arm.n)
    return np.eye(arm.n) - np.linalg.pinv(Jn) @ Jn


def specified_points(arm: ArmModel, q) -> np.ndarray:
    """The specified points s_ij (eq. 10): per_link points at (j - 0.5)/per_link along each
    segment, (..., L * per_link, m) in m, segment-major."""
    o = frames(arm, q)
    t = (np.arange(arm.per_link) + 0.5) / arm.per_link
    a = o[..., arm.seg_from, None, :]
    b = o[..., arm.seg_to, None, :]
    pts = a + t[:, None] * (b - a)
    return pts.reshape(*pts.shape[:-3], -1, arm.m)
