"""Closures that put the hand on a target (docs/spec.md section 3).

- :func:`planar_close`: a planar arm's first n-2 joints are free (the redundant coordinates;
  (q1, q2) for planar4), the last two are closed by 2-link inverse kinematics, either elbow branch.
- :func:`dls_project`: any chain, batched damped-least-squares steps onto f(q) = r_d.

Both return the configurations and a ``reachable`` mask; an unreachable one still gets the
configuration closest to the target (stretched towards it / the last DLS iterate), so that its
potential U can be evaluated, and E = 0 by eq. 18 (see :func:`amsipd.core.index.evaluate`).
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from .angles import wrap
from .kinematics import as_batch, frames
from .model import ArmModel


def planar_close(arm: ArmModel, target_m, q_head_rad, branch) -> tuple[np.ndarray, np.ndarray]:
    """Complete (..., n-2) free joints of a planar arm to (..., n) with the hand on ``target_m``
    (..., 2). ``branch`` (..., ) is +1 or -1: the sign of the last joint (elbow up/down).

    Returns q (..., n) rad and reachable (...,) bool (within the 2-link workspace and the joint
    limits)."""
    if arm.kind != "planar":
        raise ValueError(f"planar_close needs a planar arm, {arm.name} is {arm.kind}")
    return planar_close_from(arm, planar_heads(arm, q_head_rad), target_m, branch)


def planar_heads(arm: ArmModel, q_head_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The part of :func:`planar_close` that depends on the free joints only: (q_head (..., n-2)
    rad, the origin of link n-1 (..., 2) m, the absolute angle of link n-2 (...,) rad), to be
    closed onto many targets."""
    q_head = np.asarray(q_head_rad, float)
    n = arm.n
    q = np.zeros(q_head.shape[:-1] + (n,))
    q[..., : n - 2] = q_head
    base = frames(arm, q)[..., n - 2, :]  # the last two joints at 0 do not move frame n-2
    return q_head, base, np.sum(q_head, axis=-1)


def planar_close_from(arm: ArmModel, heads, target_m, branch) -> tuple[np.ndarray, np.ndarray]:
    """:func:`planar_close` from :func:`planar_heads` (broadcast against ``target_m`` and
    ``branch``)."""
    q_head, base, phi = heads
    lead = np.broadcast_shapes(q_head.shape[:-1], np.shape(target_m)[:-1], np.shape(branch))
    n = arm.n
    q = np.zeros(lead + (n,))
    q[..., : n - 2] = q_head
    l3, l4 = arm.a_m[n - 2], arm.a_m[n - 1]
    w = np.asarray(target_m, float) - base
    dist2 = np.sum(w * w, axis=-1)
    c4 = (dist2 - l3 * l3 - l4 * l4) / (2 * l3 * l4)
    reachable = np.abs(c4) <= 1.0
    q4 = np.asarray(branch, float) * np.arccos(np.clip(c4, -1.0, 1.0))
    phi3 = np.arctan2(w[..., 1], w[..., 0]) - np.arctan2(l4 * np.sin(q4), l3 + l4 * np.cos(q4))
    q[..., n - 2] = wrap(phi3 - phi)
    q[..., n - 1] = wrap(q4)
    reachable = reachable & np.all((q >= arm.lower_rad) & (q <= arm.upper_rad) | arm.continuous, axis=-1)
    return q, reachable


def dls_project(arm: ArmModel, q0_rad, target_m, iters: int = 15, damping: float = 1e-3,
                tol_m: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Project configurations (..., n) onto f(q) = target (..., m) by damped least squares,
    clamped to the joint limits. Returns q (..., n) and reachable (...,): hand error < tol_m."""
    qb, lead = as_batch(arm, q0_rad)
    qb = qb.copy()
    tg = np.ascontiguousarray(np.broadcast_to(np.asarray(target_m, float), lead + (arm.m,)).reshape(-1, arm.m))
    err = np.empty(qb.shape[0])
    K.dls_project(qb, tg, arm.chain, arm.m, arm.lower_rad, arm.upper_rad, iters, damping, err)
    return qb.reshape(lead + (arm.n,)), (err < tol_m).reshape(lead)
