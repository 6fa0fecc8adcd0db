"""Closures that put the TCP on its task's target (docs/spec.md section 3).

- :func:`planar_close`: a planar arm's first n-2 joints are free (the redundant coordinates;
  (q1, q2) for planar4), the last two are closed by 2-link inverse kinematics, either elbow branch.
- :func:`planar_pose_close`: a planar arm's pose task (position and the hand's angle phi): the
  first n-3 joints free, the wrist (joint n) from the hand's angle, joints n-2 and n-1 by the
  2-link inverse kinematics onto it, q_n = phi - psi - (q_1 + ... + q_{n-1}).
- :func:`dls_project`: any chain and task, batched damped-least-squares steps onto x_d;
  :func:`dls_project_evaluate` the same with the index of the projected shapes, in one pass.

All return the configurations and a ``reachable`` mask; an unreachable one still gets the
configuration closest to the target (stretched towards it / the last DLS iterate), so that its
potential U can be evaluated, and E = 0 by eq. 18 (see :func:`amsipd.core.index.evaluate`).
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from .angles import wrap
from .index import IndexResult, _amsi_svd, evaluate
from .kinematics import as_batch, frames
from .model import ArmModel, SceneModel

TOL_RAD = 1e-4  # a closure reaches an orientation within this (rad; 0.006 deg)


def planar_links(arm: ArmModel) -> tuple[np.ndarray, tuple[float, float], float]:
    """A planar arm's geometry for the closures: (lengths (n,) m of links 1..n, the last one's
    from joint n to the TCP; the TCP (lx, ly) m in link n's frame from joint n; psi rad, the
    TCP's angle minus the joints' sum). Without a tool: (a, (a_n, 0), 0)."""
    if arm.origin_trans is None:
        return arm.a_m, (float(arm.a_m[-1]), 0.0), 0.0
    t, R = arm.origin_trans, arm.origin_rot  # a planar general chain: rot[k] = I but the TCP's
    lx, ly = float(t[-1, 0]), float(t[-1, 1])
    links = np.r_[t[1:-1, 0], np.hypot(lx, ly)]
    return links, (lx, ly), float(np.arctan2(R[-1, 1, 0], R[-1, 0, 0]) + np.sum(arm.offset_rad))


def planar_free(arm: ArmModel) -> int:
    """The free joints of the arm's planar closure: n-2 (position), n-3 (pose)."""
    return arm.n - (3 if arm.task_kind == "pose" else 2)


def _check_planar(arm: ArmModel) -> None:
    if arm.kind != "planar":
        raise ValueError(f"a planar closure needs a planar arm, {arm.name} is {arm.kind}")


def planar_close(arm: ArmModel, target_m, q_head_rad, branch) -> tuple[np.ndarray, np.ndarray]:
    """Complete (..., n-2) free joints of a planar arm to (..., n) with the TCP on ``target_m``
    (..., 2). ``branch`` (..., ) is +1 or -1: the sign of the 2-link closure's second angle
    (the last joint's, plus the tool's angle from link n where there is a tool; elbow up/down).

    Returns q (..., n) rad and reachable (...,) bool (within the 2-link workspace and the joint
    limits)."""
    _check_planar(arm)
    return planar_close_from(arm, planar_heads(arm, q_head_rad, arm.n - 2), target_m, branch)


def planar_pose_close(arm: ArmModel, x_d, q_head_rad, branch) -> tuple[np.ndarray, np.ndarray]:
    """Complete (..., n-3) free joints of a planar arm to (..., n) with the TCP at x_d (..., 3)
    = (x, y m, phi rad): the wrist (joint n) at p - Rz(phi - psi) (lx, ly), joints n-2, n-1 by
    the 2-link closure onto it (``branch`` the sign of joint n-1), q_n = phi - psi - sum of the
    others. Returns q (..., n) rad and reachable (...,) bool (as :func:`planar_close`)."""
    _check_planar(arm)
    return planar_close_from(arm, planar_heads(arm, q_head_rad, arm.n - 3), x_d, branch)


def planar_heads(arm: ArmModel, q_head_rad, free: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The part of a planar closure that depends on the free joints only: (q_head (..., free)
    rad, the origin of frame ``free`` (..., 2) m (where the 2-link closure starts), the
    absolute angle of link ``free`` (...,) rad), to be closed onto many targets. ``free``:
    n-2 (position, the default for a position task) or n-3 (pose, the default for a pose
    task)."""
    free = planar_free(arm) if free is None else free
    q_head = np.asarray(q_head_rad, float)
    if q_head.shape[-1:] != (free,):
        raise ValueError(f"q_head has shape {q_head.shape}; the closure of {arm.name} needs "
                         f"(..., {free}) free joints (rad)")
    n = arm.n
    q = np.zeros(q_head.shape[:-1] + (n,))
    q[..., :free] = q_head
    base = frames(arm, q)[..., free, :]  # the joints after the free ones at 0 do not move it
    return q_head, base, np.sum(q_head, axis=-1)


def _two_link(w, l3, l4, branch):
    """2-link inverse kinematics onto w (..., 2) from the origin: (the first link's absolute
    angle, the second's relative angle (the sign of ``branch``), within reach)."""
    dist2 = np.sum(w * w, axis=-1)
    c4 = (dist2 - l3 * l3 - l4 * l4) / (2 * l3 * l4)
    reachable = np.abs(c4) <= 1.0
    q4 = np.asarray(branch, float) * np.arccos(np.clip(c4, -1.0, 1.0))
    phi3 = np.arctan2(w[..., 1], w[..., 0]) - np.arctan2(l4 * np.sin(q4), l3 + l4 * np.cos(q4))
    return phi3, q4, reachable


def planar_close_from(arm: ArmModel, heads, target, branch) -> tuple[np.ndarray, np.ndarray]:
    """:func:`planar_close` or :func:`planar_pose_close` (by the heads' free joints: n-2 or
    n-3) from :func:`planar_heads` (broadcast against ``target`` and ``branch``)."""
    q_head, base, phi = heads
    free = q_head.shape[-1]
    lead = np.broadcast_shapes(q_head.shape[:-1], np.shape(target)[:-1], np.shape(branch))
    n = arm.n
    q = np.zeros(lead + (n,))
    q[..., :free] = q_head
    links, (lx, ly), psi = planar_links(arm)
    target = np.asarray(target, float)
    if free == n - 2:  # position: joints n-1, n onto the TCP, link n reaching (lx, ly)
        l3, l4 = links[n - 2], links[n - 1]
        phi3, q4, reachable = _two_link(target[..., :2] - base, l3, l4, branch)
        q[..., n - 2] = wrap(phi3 - phi)
        q[..., n - 1] = wrap(q4) if ly == 0.0 else wrap(q4 - np.arctan2(ly, lx))
    elif free == n - 3:  # pose: the wrist from the hand's angle, joints n-2, n-1 onto it
        hand = target[..., 2] - psi  # the absolute angle of link n
        wrist = target[..., :2] - np.stack([np.cos(hand) * lx - np.sin(hand) * ly,
                                            np.sin(hand) * lx + np.cos(hand) * ly], axis=-1)
        phi2, q3, reachable = _two_link(wrist - base, links[n - 3], links[n - 2], branch)
        q[..., n - 3] = wrap(phi2 - phi)
        q[..., n - 2] = wrap(q3)
        q[..., n - 1] = wrap(hand - phi2 - q3)
    else:
        raise ValueError(f"{free} free joints: a planar closure of {arm.name} takes n-2 "
                         f"(position) or n-3 (pose)")
    reachable = reachable & np.all((q >= arm.lower_rad) & (q <= arm.upper_rad) | arm.continuous, axis=-1)
    return q, reachable


def planar_close_task(arm: ArmModel, x_d, q_head_rad, branch) -> tuple[np.ndarray, np.ndarray]:
    """The planar closure of the arm's task: :func:`planar_close` (position) or
    :func:`planar_pose_close` (pose)."""
    close = planar_pose_close if arm.task_kind == "pose" else planar_close
    return close(arm, x_d, q_head_rad, branch)


def dls_project(arm: ArmModel, q0_rad, target, iters: int = 15, damping: float = 1e-3,
                tol_m: float = 1e-4, tol_rad: float = TOL_RAD) -> tuple[np.ndarray, np.ndarray]:
    """Project configurations (..., n) onto the task's target x_d (..., arm.target_w; the
    position (..., m) for the position task, :func:`amsipd.core.task.pack_target`) by damped
    least squares on all the task's rows, clamped to the joint limits. Returns q (..., n) and
    reachable (...,): position error < tol_m and orientation error < tol_rad."""
    qb, lead = as_batch(arm, q0_rad)
    qb = qb.copy()
    w = arm.target_w
    # a copy where the broadcast is a read-only view (one target for one configuration): the
    # kernel then meets one array type, not two to compile and load
    tg = np.require(np.broadcast_to(np.asarray(target, float), lead + (w,)).reshape(-1, w),
                    requirements=("C", "W"))
    err = np.empty(qb.shape[0])
    rot = np.empty(qb.shape[0])
    K.dls_project(qb, tg, arm.chain, arm.m, arm.task_code, arm.task_m, arm.lower_rad,
                  arm.upper_rad, iters, damping, err, rot)
    return qb.reshape(lead + (arm.n,)), ((err < tol_m) & (rot < tol_rad)).reshape(lead)


def dls_project_evaluate(arm: ArmModel, scene: SceneModel, q0_rad, target, iters: int = 15,
                         damping: float = 1e-3, tol_m: float = 1e-4, tol_rad: float = TOL_RAD
                         ) -> tuple[np.ndarray, np.ndarray, IndexResult]:
    """:func:`dls_project` of configurations (N, n) onto one target x_d (target_w,) and
    :func:`amsipd.core.index.evaluate` of the result with ``reachable`` = the projection's, the
    same numbers from one compiled pass: the index reads the frames the projection's last step
    computed. Returns (q (N, n), reachable (N,), the index). Any other shape, or a non-finite
    value (which the compiled code must not see), takes the two calls."""
    q = np.array(q0_rad, float)
    tg = np.ascontiguousarray(target, float)
    if q.ndim != 2 or q.shape[1] != arm.n or tg.shape != (arm.target_w,) or not (
            np.isfinite(q).all() and np.isfinite(tg).all()):
        q, ok = dls_project(arm, q0_rad, target, iters, damping, tol_m, tol_rad)
        return q, ok, evaluate(arm, scene, q, reachable=ok)
    N = q.shape[0]
    ok = np.empty(N, bool)
    E = np.empty(N)
    U = np.empty(N)
    V = np.empty((N, len(arm.amsi_frames)))
    K.dls_index_batch(q, tg, arm.chain, arm.m, arm.task_code, arm.task_m, arm.lower_rad,
                      arm.upper_rad, iters, damping, tol_m, tol_rad, arm.amsi_frames, arm.ranks,
                      arm.c_p, arm.seg_from, arm.seg_to, arm.seg_pen_only, arm.per_link,
                      scene.polygon_m, scene.boxes_m, scene.grid, *scene.grid_origin_m,
                      scene.grid_h_m, scene.v0, scene.v, scene.dh_m, ok, E, U, V)
    singular = np.isnan(E)
    if singular.any():  # evaluate()'s SVD of those rows
        E[singular], V[singular] = _amsi_svd(arm, q[singular])
    return q, ok, IndexResult(E, U, E + U, V)
