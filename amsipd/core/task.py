"""The task the arm tracks, batched: its kinds, the targets x_d and feed-forward
velocities packed for them, the task's Jacobian J_t and error e_t, and the TCP's pose and 6-row
Jacobian.

Kinds (``ArmModel.task_kind``): ``position`` (the TCP's point: m rows, today's task), ``axis``
(and the direction of the tool's z axis: 5 rows, the roll about it free; spatial arms only),
``pose`` (and the whole orientation: 6 rows; a planar arm's pose is its position and the hand's
angle in the plane, 3 rows). The rows, the targets' layout and the maths of each kind are in
:mod:`amsipd.core.task_kernels` (compiled, the one definition); these functions run them over
any leading shape (..., n). Lengths in m, angles in rad unless a name says ``_deg``.
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from .angles import as_batch
from .task_kernels import KINDS, task_code, task_shape  # noqa: F401  (defined below the model)

def check_redundant(name: str, n: int, kind: str, m: int) -> None:
    """ValueError when the task leaves no redundancy (task_m >= n), naming n and m."""
    tm = task_shape(kind, m)[0]
    if tm >= n:
        raise ValueError(f"task {kind} of {name}: m = {tm} task rows for n = {n} joints leaves "
                         f"no redundancy (allowed: a task with m < n rows; position has "
                         f"{m}, axis 5, pose {6 if m == 3 else 3})")


def _lead(*shapes) -> tuple[int, ...]:
    return np.broadcast_shapes(*shapes)


def _flat(a, lead: tuple, tail: tuple) -> np.ndarray:
    # a writable C array (a copy where the broadcast is a read-only view): the kernels then meet
    # one array type, not a read-only one too (each another signature to compile and load)
    return np.require(np.broadcast_to(np.asarray(a, float), lead + tail).reshape((-1,) + tail),
                      requirements=("C", "W"))


def pack_target(arm, position_m, rotation=None) -> np.ndarray:
    """x_d (..., arm.target_w) of positions (..., m) and rotations (..., 3, 3) (None: none; only
    the position task goes without): position p; axis p and the rotation's z column; pose p and
    R row-major; planar pose p and the rotation's angle about z."""
    p = np.asarray(position_m, float)
    if p.shape[-1:] != (arm.m,):
        raise ValueError(f"position has shape {p.shape}; {arm.name} needs (..., {arm.m}) (m)")
    if arm.task_kind == "position":
        return p.copy()
    if rotation is None:
        raise ValueError(f"task {arm.task_kind} of {arm.name} needs a rotation with the position "
                         f"(the path's orientation)")
    R = np.asarray(rotation, float)
    lead = _lead(p.shape[:-1], R.shape[:-2])
    out = np.empty((int(np.prod(lead, dtype=int)), arm.target_w))
    K.pack_target_batch(arm.task_code, arm.m, _flat(p, lead, (arm.m,)), _flat(R, lead, (3, 3)), out)
    return out.reshape(lead + (arm.target_w,))


def pack_velocity(arm, v_m_s, omega_rad_s=None, x_d=None) -> np.ndarray:
    """xdot_d (..., arm.task_m), the feed-forward of the task's rows: the linear velocity
    (..., m) m/s and the angular velocity (..., 3) rad/s in the base frame (None: zero). Axis:
    omega's components in the plane normal to the desired axis, in the basis the rows use (it
    comes from the target: ``x_d`` is needed); pose: omega; planar pose: omega_z."""
    v = np.asarray(v_m_s, float)
    if arm.task_kind == "position":
        return v.copy()
    w = np.zeros(3) if omega_rad_s is None else np.asarray(omega_rad_s, float)
    if arm.task_kind == "axis" and x_d is None:
        raise ValueError("pack_velocity of an axis task needs its target x_d (the desired axis "
                         "gives the rows' basis)")
    xd = np.zeros(arm.target_w) if x_d is None else np.asarray(x_d, float)
    lead = _lead(v.shape[:-1], w.shape[:-1], xd.shape[:-1])
    out = np.empty((int(np.prod(lead, dtype=int)), arm.task_m))
    K.pack_velocity_batch(arm.task_code, arm.m, _flat(xd, lead, (arm.target_w,)),
                          _flat(v, lead, (arm.m,)), _flat(w, lead, (3,)), out)
    return out.reshape(lead + (arm.task_m,))


def tcp_pose(arm, q) -> tuple[np.ndarray, np.ndarray]:
    """The TCP's position p (..., 3) m and rotation R (..., 3, 3) (base frame) at q (..., n)."""
    qb, lead = as_batch(arm, q)
    p = np.empty((qb.shape[0], 3))
    R = np.empty((qb.shape[0], 3, 3))
    K.tcp_batch(qb, arm.chain, p, R)
    return p.reshape(lead + (3,)), R.reshape(lead + (3, 3))


def jacobian6(arm, q) -> np.ndarray:
    """The TCP's Jacobian (..., 6, n): linear rows (m/rad), then angular (rad/rad), base frame."""
    qb, lead = as_batch(arm, q)
    out = np.empty((qb.shape[0], 6, arm.n))
    K.jacobian6_batch(qb, arm.chain, out)
    return out.reshape(lead + (6, arm.n))


def _task(arm, q, x_d):
    qb, lead_q = as_batch(arm, q)
    if x_d is None:
        lead = lead_q
        xd = np.zeros((qb.shape[0], arm.target_w))
    else:
        xd_a = np.asarray(x_d, float)
        if xd_a.shape[-1:] != (arm.target_w,):
            raise ValueError(f"x_d has shape {xd_a.shape}; task {arm.task_kind} of {arm.name} "
                             f"needs (..., {arm.target_w})")
        lead = _lead(lead_q, xd_a.shape[:-1])
        qb = _flat(q, lead, (arm.n,))
        xd = _flat(xd_a, lead, (arm.target_w,))
    N = qb.shape[0]
    J = np.empty((N, arm.task_m, arm.n))
    e = np.empty((N, arm.task_m))
    pos = np.empty(N)
    rot = np.empty(N)
    K.task_batch(qb, arm.chain, arm.m, arm.task_code, xd, x_d is not None, J, e, pos, rot)
    return lead, J, e, pos, rot


def task_jacobian(arm, q, x_d=None) -> np.ndarray:
    """J_t (..., task_m, n) at q (..., n). The axis kind's two orientation rows lie in the plane
    normal to the desired axis of ``x_d`` where given (the law's rows), else normal to the
    TCP's own axis (the same plane where the task is met: the index's rows)."""
    lead, J, _, _, _ = _task(arm, q, x_d)
    return J.reshape(lead + (arm.task_m, arm.n))


def task_error(arm, q, x_d) -> np.ndarray:
    """e_t (..., task_m) at q against x_d: position rows p_d - p (m); pose, the rotation vector
    of R_d R^T (base frame, rad); axis, the rotation taking the tool's axis to a_d in the plane
    normal to a_d (rad); planar pose, wrap(phi_d - phi) (rad). d e_t/dq = -J_t where e_t = 0."""
    lead, _, e, _, _ = _task(arm, q, x_d)
    return e.reshape(lead + (arm.task_m,))


def task_errors(arm, q, x_d) -> tuple[np.ndarray, np.ndarray]:
    """(position error |p_d - p| (...) m, orientation error (...) rad) at q against x_d: the
    rotation angle of R_d R^T (pose), the angle between the tool's axis and a_d (axis),
    |wrap(phi_d - phi)| (planar pose), 0 (position: no orientation rows)."""
    lead, _, _, pos, rot = _task(arm, q, x_d)
    return pos.reshape(lead), rot.reshape(lead)


def orientation_error_deg(arm, q, x_d) -> np.ndarray:
    """The orientation error (...) in degrees (:func:`task_errors`)."""
    return np.degrees(task_errors(arm, q, x_d)[1])
