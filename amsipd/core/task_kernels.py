"""Compiled task rows of one configuration: the TCP's rotation, the task's Jacobian
J_t (task_m, n) and error e_t (task_m) for the kinds position, axis, pose and planar pose, and the
packing of targets and feed-forward velocities. The one definition of that maths: the batched
numpy API (:mod:`amsipd.core.task`), the index's null space, the closures and the control law
call these.

Frames as :func:`amsipd.core.chain_kernels.frames_one` gives them: origins ``o`` (n+1, 3),
joint axes ``z``; with ``z`` of n+3 rows (not n+1) rows n+1 and n+2 also get frame n's x and y
axes, so the TCP's rotation is R = [z[n+1] z[n+2] z[n]] (columns). Frame n is the TCP (the tool
folded into the chain, :func:`amsipd.core.world.build_arm`).

Targets x_d (target_w values) and the task's rows (task_m), by kind code:

- POSITION (0): x_d = p_d (m); rows p_d - p (m), J = J_p (m, n).
- AXIS (1, spatial): x_d = p_d (3), a_d (3, unit); rows p_d - p, then the rotation vector w
  taking the tool's z axis a to a_d (w = angle (a x a_d)/|a x a_d|, normal to both) in a basis
  (c1, c2) of the plane normal to the axis given (a_d for the law, the TCP's own a for the
  index: the same plane at a solution); J = [J_p; c1^T J_w; c2^T J_w]. The roll about the axis
  is free (5 rows).
- POSE (2, spatial): x_d = p_d (3), R_d (9, row-major); rows p_d - p, then the rotation vector
  of R_d R^T (base frame, rad); J = [J_p; J_w] (6 rows).
- PLANAR_POSE (3): x_d = p_d (2), phi_d (rad, the TCP's angle from the base's x axis); rows
  p_d - p, wrap(phi_d - phi); J = [J_p; 1 ... 1] (3 rows).

J_w's column j is joint j+1's axis z[j] (base frame). At e_t = 0, d e_t / dq = -J_t exactly.
"""

from __future__ import annotations

import math

from numba import njit

from .angles import wrap
from .jit import NJIT_INLINE

TASK_POSITION, TASK_AXIS, TASK_POSE, TASK_PLANAR_POSE = 0, 1, 2, 3

wrap_one = njit(**NJIT_INLINE)(wrap)  # the angle rule of amsipd.core.angles, compiled

KINDS = ("position", "axis", "pose")


def task_shape(kind: str, m: int) -> tuple[int, int]:
    """(task_m rows, target_w values of x_d) of a task kind for a hand in m = 2 or 3
    coordinates; ValueError for an unknown kind or an axis task of a planar arm."""
    if kind == "position":
        return m, m
    if kind == "axis":
        if m != 3:
            raise ValueError("task axis needs a spatial arm (allowed for a planar arm: position, pose)")
        return 5, 6
    if kind == "pose":
        return (6, 12) if m == 3 else (3, 3)
    raise ValueError(f"task {kind!r} (allowed: {', '.join(KINDS)})")


def task_code(kind: str, m: int) -> int:
    """The kernels' code of a task kind (TASK_POSITION, TASK_AXIS, TASK_POSE, TASK_PLANAR_POSE)."""
    task_shape(kind, m)
    if kind == "position":
        return TASK_POSITION
    if kind == "axis":
        return TASK_AXIS
    return TASK_POSE if m == 3 else TASK_PLANAR_POSE


@njit(**NJIT_INLINE)
def jacobian_one(o, z, frame, m, J):
    """Position Jacobian (m, n) of the origin of ``frame`` into J's first m rows: column
    j = z_j x (o_frame - o_j) for j < frame, else 0 (eq. 2)."""
    n = o.shape[0] - 1
    x0 = o[frame, 0]
    x1 = o[frame, 1]
    x2 = o[frame, 2]
    for j in range(n):
        if j < frame:
            dx = x0 - o[j, 0]
            dy = x1 - o[j, 1]
            dz = x2 - o[j, 2]
            c0 = z[j, 1] * dz - z[j, 2] * dy
            c1 = z[j, 2] * dx - z[j, 0] * dz
            c2 = z[j, 0] * dy - z[j, 1] * dx
        else:
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
        J[0, j] = c0
        J[1, j] = c1
        if m == 3:
            J[2, j] = c2


@njit(**NJIT_INLINE)
def tcp_rotation_one(z, R):
    """The TCP's rotation R (3, 3) from axes ``z`` of n+3 rows (columns x, y, z of frame n)."""
    n = z.shape[0] - 3
    for r in range(3):
        R[r, 0] = z[n + 1, r]
        R[r, 1] = z[n + 2, r]
        R[r, 2] = z[n, r]


@njit(**NJIT_INLINE)
def normal_basis(ax, ay, az):
    """Two unit vectors (c1, c2) spanning the plane normal to the unit axis a, (c1, c2, a)
    right-handed: c1 from e_x (e_y where a is near x) with its a-component removed,
    c2 = a x c1. Returns c1x, c1y, c1z, c2x, c2y, c2z."""
    if abs(ax) < 0.9:
        bx, by, bz = 1.0, 0.0, 0.0
    else:
        bx, by, bz = 0.0, 1.0, 0.0
    d = bx * ax + by * ay + bz * az
    ux = bx - d * ax
    uy = by - d * ay
    uz = bz - d * az
    s = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    ux *= s
    uy *= s
    uz *= s
    return ux, uy, uz, ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux


@njit(**NJIT_INLINE)
def rotvec(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """The rotation vector w (|w| <= pi, rad) of a rotation matrix and its angle: (wx, wy, wz,
    angle). Near pi the axis comes from the symmetric part ((R + R^T)/2 - cos I = (1 - cos) u u^T)."""
    vx = 0.5 * (r21 - r12)
    vy = 0.5 * (r02 - r20)
    vz = 0.5 * (r10 - r01)
    s = math.sqrt(vx * vx + vy * vy + vz * vz)  # sin(angle)
    c = 0.5 * (r00 + r11 + r22 - 1.0)  # cos(angle)
    th = math.atan2(s, c)
    if c > -0.99:
        k = th / s if s > 1e-300 else 1.0
        return k * vx, k * vy, k * vz, th
    # near pi: u u^T = (S - c I) / (1 - c), S the symmetric part; the largest diagonal's column
    den = 1.0 / (1.0 - c)
    d0 = (r00 - c) * den
    d1 = (r11 - c) * den
    d2 = (r22 - c) * den
    if d0 >= d1 and d0 >= d2:
        ux = math.sqrt(max(d0, 0.0))
        uy = 0.5 * (r01 + r10) * den / ux
        uz = 0.5 * (r02 + r20) * den / ux
    elif d1 >= d2:
        uy = math.sqrt(max(d1, 0.0))
        ux = 0.5 * (r01 + r10) * den / uy
        uz = 0.5 * (r12 + r21) * den / uy
    else:
        uz = math.sqrt(max(d2, 0.0))
        ux = 0.5 * (r02 + r20) * den / uz
        uy = 0.5 * (r12 + r21) * den / uz
    if ux * vx + uy * vy + uz * vz < 0.0:  # v = sin(angle) u: the sign of u
        ux, uy, uz = -ux, -uy, -uz
    nu = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    return th * ux * nu, th * uy * nu, th * uz * nu, th


@njit(**NJIT_INLINE)
def _re(x_d, z, n, i, j):
    """(R_d R^T)[i, j]: R_d row-major in x_d[3:12], R's row j = (z[n+1, j], z[n+2, j], z[n, j])."""
    return x_d[3 + 3 * i] * z[n + 1, j] + x_d[4 + 3 * i] * z[n + 2, j] + x_d[5 + 3 * i] * z[n, j]


@njit(**NJIT_INLINE)
def task_error_one(o, z, code, m, x_d, e):
    """e_t (task_m) of one configuration against x_d (see the module); ``z`` of n+3 rows for
    the axis, pose and planar-pose kinds. Returns (|p_d - p| m, orientation error rad: the
    rotation angle for pose, the axis angle for axis, |wrap(phi_d - phi)| planar, 0 position)."""
    n = o.shape[0] - 1
    pe2 = 0.0
    for r in range(m):
        e[r] = x_d[r] - o[n, r]
        pe2 += e[r] * e[r]
    pe = math.sqrt(pe2)
    if code == TASK_POSITION:
        return pe, 0.0
    if code == TASK_PLANAR_POSE:
        d = wrap_one(x_d[2] - math.atan2(z[n + 1, 1], z[n + 1, 0]))
        e[2] = d
        return pe, abs(d)
    if code == TASK_AXIS:
        ax, ay, az = z[n, 0], z[n, 1], z[n, 2]
        dx, dy, dz = x_d[3], x_d[4], x_d[5]
        sx = ay * dz - az * dy
        sy = az * dx - ax * dz
        sz = ax * dy - ay * dx
        sn = math.sqrt(sx * sx + sy * sy + sz * sz)
        th = math.atan2(sn, ax * dx + ay * dy + az * dz)
        c1x, c1y, c1z, c2x, c2y, c2z = normal_basis(dx, dy, dz)
        if sn > 1e-300:
            k = th / sn
            wx, wy, wz = k * sx, k * sy, k * sz
        else:  # along a_d (w = 0) or opposite to it (by pi about c1)
            wx, wy, wz = th * c1x, th * c1y, th * c1z
        e[3] = c1x * wx + c1y * wy + c1z * wz
        e[4] = c2x * wx + c2y * wy + c2z * wz
        return pe, th
    # pose: R_e = R_d R^T with R's columns x = z[n+1], y = z[n+2], z = z[n]
    wx, wy, wz, th = rotvec(_re(x_d, z, n, 0, 0), _re(x_d, z, n, 0, 1), _re(x_d, z, n, 0, 2),
                            _re(x_d, z, n, 1, 0), _re(x_d, z, n, 1, 1), _re(x_d, z, n, 1, 2),
                            _re(x_d, z, n, 2, 0), _re(x_d, z, n, 2, 1), _re(x_d, z, n, 2, 2))
    e[3] = wx
    e[4] = wy
    e[5] = wz
    return pe, th


@njit(**NJIT_INLINE)
def task_jacobian_one(o, z, code, m, ax, ay, az, J):
    """J_t (task_m, n) of one configuration (see the module). (ax, ay, az): the unit axis whose
    normal plane the axis kind's two rows use (a_d for the law, the TCP's z[n] for the index);
    unused by the other kinds. ``z`` needs n+1 rows only."""
    n = o.shape[0] - 1
    jacobian_one(o, z, n, m, J)
    if code == TASK_POSITION:
        return
    if code == TASK_PLANAR_POSE:
        for j in range(n):
            J[2, j] = z[j, 2]
        return
    if code == TASK_POSE:
        for j in range(n):
            J[3, j] = z[j, 0]
            J[4, j] = z[j, 1]
            J[5, j] = z[j, 2]
        return
    c1x, c1y, c1z, c2x, c2y, c2z = normal_basis(ax, ay, az)
    for j in range(n):
        J[3, j] = c1x * z[j, 0] + c1y * z[j, 1] + c1z * z[j, 2]
        J[4, j] = c2x * z[j, 0] + c2y * z[j, 1] + c2z * z[j, 2]


@njit(**NJIT_INLINE)
def task_rows_one(o, z, code, m, x_d, J, e):
    """J_t and e_t against x_d for one configuration (the law's and the closure's rows: the axis
    kind's basis from a_d); ``z`` of n+3 rows. Returns task_error_one's (pos m, rot rad)."""
    pe, re = task_error_one(o, z, code, m, x_d, e)
    if code == TASK_AXIS:
        dx, dy, dz = x_d[3], x_d[4], x_d[5]
        s = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        task_jacobian_one(o, z, code, m, dx * s, dy * s, dz * s, J)
    else:
        task_jacobian_one(o, z, code, m, 0.0, 0.0, 1.0, J)
    return pe, re


@njit(**NJIT_INLINE)
def pack_target_one(code, m, p, R, out):
    """x_d (target_w) of a position p (m) and a rotation R (3, 3) (unused for position)."""
    for r in range(m):
        out[r] = p[r]
    if code == TASK_AXIS:
        out[3] = R[0, 2]
        out[4] = R[1, 2]
        out[5] = R[2, 2]
    elif code == TASK_POSE:
        for i in range(3):
            for j in range(3):
                out[3 + 3 * i + j] = R[i, j]
    elif code == TASK_PLANAR_POSE:
        out[2] = math.atan2(R[1, 0], R[0, 0])


@njit(**NJIT_INLINE)
def pack_velocity_one(code, m, x_d, v, w, out):
    """xdot_d (task_m): the linear velocity v (m, m/s) and the angular velocity w (3, rad/s,
    base frame) as the task's rows: axis, w's components in the plane normal to a_d (x_d's) in
    the basis its rows use; pose, w; planar pose, w_z."""
    for r in range(m):
        out[r] = v[r]
    if code == TASK_AXIS:
        dx, dy, dz = x_d[3], x_d[4], x_d[5]
        s = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        c1x, c1y, c1z, c2x, c2y, c2z = normal_basis(dx * s, dy * s, dz * s)
        out[3] = c1x * w[0] + c1y * w[1] + c1z * w[2]
        out[4] = c2x * w[0] + c2y * w[1] + c2z * w[2]
    elif code == TASK_POSE:
        out[3] = w[0]
        out[4] = w[1]
        out[5] = w[2]
    elif code == TASK_PLANAR_POSE:
        out[2] = w[2]
