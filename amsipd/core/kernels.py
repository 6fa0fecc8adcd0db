"""Compiled (numba) inner loops of the batched kinematics and index.

Each kernel loops over a batch of configurations ``q`` of shape (N, n) and does per-configuration
scalar work on small fixed-size arrays: no temporaries per configuration, so one core evaluates
millions of configurations a second. The public, documented API is in :mod:`amsipd.core.kinematics`,
:mod:`amsipd.core.task` and :mod:`amsipd.core.index`; these functions take the plain arrays of
:class:`amsipd.core.model.ArmModel` and :class:`amsipd.core.model.SceneModel`.

This module holds the kinematics of a batch (frames, Jacobians, the TCP's pose, the task's rows,
the projection onto the hand target) and points along a polyline, and is where the callers find
every kernel: the others live by their job and are named here too,

- :mod:`amsipd.core.chain_kernels`: a chain's frames, DH or general (:func:`frames_one`);
- :mod:`amsipd.core.task_kernels`: the task's rows and errors of one configuration;
- :mod:`amsipd.core.linalg_kernels`: Gram products and small symmetric inverses;
- :mod:`amsipd.core.index_kernels`: E and U of a batch (:func:`index_batch`);
- :mod:`amsipd.core.clearance_kernels`: the distances to the object (:func:`clearance_batch`,
  :func:`polygon_field`, :func:`sdf_sample`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# numba's cache keyed by all the kernel sources (before any @njit), and the compile options
from .jit import NJIT, NJIT_INLINE  # (NJIT is imported from here by other kernels)

from .chain_kernels import frames_one
from .clearance_kernels import clearance_batch, polygon_field  # noqa: F401
from .bands import box_halves
from .index_kernels import amsi_one, index_batch, potential_one  # noqa: F401
from .linalg_kernels import gram, gram_lower, inv_spd
from .task_kernels import (TASK_AXIS, jacobian_one, pack_target_one, pack_velocity_one,  # noqa: F401
                           task_error_one, task_jacobian_one, task_rows_one, tcp_rotation_one,
                           wrap_one)


@njit(**NJIT)
def fk_batch(q, chain, out_o):
    """Frame origins for a batch: q (N, n) -> out_o (N, n+1, 3)."""
    N, n = q.shape
    z = np.empty((n + 1, 3))
    for b in range(N):
        frames_one(q[b], chain, out_o[b], z)


@njit(**NJIT)
def jac_batch(q, chain, frame, m, out_J):
    """Position Jacobians of one frame origin for a batch: q (N, n) -> out_J (N, m, n)."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 1, 3))
    for b in range(N):
        frames_one(q[b], chain, o, z)
        jacobian_one(o, z, frame, m, out_J[b])


@njit(**NJIT_INLINE)
def dls_one(q, x_d, chain, m, code, tm, lo, hi, iters, lam2, o, z, J, C, Ci, L, e, w):
    """The damped-least-squares projection of one configuration q (n,) onto x_d, in place (see
    :func:`dls_project`); returns (position error m, orientation error rad) at the final q, and
    leaves that q's frames in ``o``, ``z`` (n+3 rows)."""
    n = q.shape[0]
    for it in range(iters + 1):
        frames_one(q, chain, o, z)
        pe, re = task_error_one(o, z, code, m, x_d, e)
        err2 = 0.0
        for r in range(tm):
            err2 += e[r] * e[r]
        if it == iters or err2 < 1e-24:
            break
        if code == TASK_AXIS:
            s = 1.0 / math.sqrt(x_d[3] * x_d[3] + x_d[4] * x_d[4] + x_d[5] * x_d[5])
            task_jacobian_one(o, z, code, m, x_d[3] * s, x_d[4] * s, x_d[5] * s, J)
        else:
            task_jacobian_one(o, z, code, m, 0.0, 0.0, 1.0, J)
        if tm > 3:
            gram_lower(J, tm, C)  # what inv_spd reads of it
        else:
            gram(J, J, tm, C)
        for r in range(tm):
            C[r, r] += lam2
        if not inv_spd(C, tm, Ci, 1e-14, 1e-14, L):
            break
        for r in range(tm):
            s = 0.0
            for c in range(tm):
                s += Ci[r, c] * e[c]
            w[r] = s
        for j in range(n):
            s = 0.0
            for r in range(tm):
                s += J[r, j] * w[r]
            qj = q[j] + s
            q[j] = min(hi[j], max(lo[j], qj))
    return pe, re


@njit(**NJIT)
def dls_project(q, targets, chain, m, code, tm, lo, hi, iters, damping, out_err, out_rot):
    """Damped-least-squares projection of each q (N, n) onto the task's target x_d (N,
    target_w), all tm rows (:mod:`amsipd.core.task_kernels`), in place:
    q += J_t^T (J_t J_t^T + lambda^2 I)^-1 e_t, clamped to [lo, hi]. out_err (N,) gets the final
    position error (m), out_rot (N,) the orientation error (rad; 0 for the position task).
    (The steps of :func:`dls_one` written out, as before it: with the helper this kernel ran
    the position task 6-14 % slower, measured.)"""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 3, 3))
    J = np.empty((tm, n))
    C = np.empty((tm, tm))
    Ci = np.empty((tm, tm))
    L = np.empty((tm, tm))
    e = np.empty(tm)
    w = np.empty(tm)
    lam2 = damping * damping
    for b in range(N):
        x_d = targets[b]
        for it in range(iters + 1):
            frames_one(q[b], chain, o, z)
            pe, re = task_error_one(o, z, code, m, x_d, e)
            err2 = 0.0
            for r in range(tm):
                err2 += e[r] * e[r]
            if it == iters or err2 < 1e-24:
                break
            if code == TASK_AXIS:
                s = 1.0 / math.sqrt(x_d[3] * x_d[3] + x_d[4] * x_d[4] + x_d[5] * x_d[5])
                task_jacobian_one(o, z, code, m, x_d[3] * s, x_d[4] * s, x_d[5] * s, J)
            else:
                task_jacobian_one(o, z, code, m, 0.0, 0.0, 1.0, J)
            gram(J, J, tm, C)
            for r in range(tm):
                C[r, r] += lam2
            if not inv_spd(C, tm, Ci, 1e-14, 1e-14, L):
                break
            for r in range(tm):
                s = 0.0
                for c in range(tm):
                    s += Ci[r, c] * e[c]
                w[r] = s
            for j in range(n):
                s = 0.0
                for r in range(tm):
                    s += J[r, j] * w[r]
                qj = q[b, j] + s
                q[b, j] = min(hi[j], max(lo[j], qj))
        out_err[b] = pe
        out_rot[b] = re


@njit(**NJIT)
def dls_index_batch(q, x_d, chain, m, code, tm, lo, hi, iters, damping, tol_m, tol_rad,
                    pts, ranks, cp, seg_from, seg_to, seg_pen, per_link, poly, boxes, grid, gx0,
                    gy0, gh, v0, v, dh, out_ok, out_E, out_U, out_V):
    """:func:`dls_project` of q (N, n) onto one target x_d (target_w,), in place, then the index
    (:func:`amsipd.core.index_kernels.index_batch`) of each projected q from the frames its last
    step computed: out_ok (N,) position error < tol_m and orientation error < tol_rad; E and V
    0 where not (eq. 18), NaN where J_t is singular (the caller's SVD); U for every q."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 3, 3))
    J = np.empty((tm, n))
    C = np.empty((tm, tm))
    Ci = np.empty((tm, tm))
    L = np.empty((tm, tm))
    e = np.empty(tm)
    w = np.empty(tm)
    Ji = np.empty((m, n))
    A = np.empty((m, m))
    Bm = np.empty((m, tm))
    G = np.empty((m, m))
    Mw = np.empty((m, n))
    halves = np.empty(boxes.shape)
    box_halves(boxes, halves)
    lam2 = damping * damping
    for b in range(N):
        pe, re = dls_one(q[b], x_d, chain, m, code, tm, lo, hi, iters, lam2, o, z, J, C, Ci, L,
                         e, w)
        ok = pe < tol_m and re < tol_rad
        out_ok[b] = ok
        if ok:
            out_E[b] = amsi_one(o, z, m, code, tm, pts, ranks, cp, J, Ji, C, Ci, A, Bm, G, Mw, L,
                                out_V[b])
        else:
            out_E[b] = 0.0
            for i in range(out_V.shape[1]):
                out_V[b, i] = 0.0
        out_U[b] = potential_one(o, seg_from, seg_to, seg_pen, per_link, m, poly, halves, grid,
                                 gx0, gy0, gh, v0, v, dh)


@njit(**NJIT)
def tcp_batch(q, chain, out_p, out_R):
    """The TCP's position out_p (N, 3) m and rotation out_R (N, 3, 3) for a batch q (N, n)."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 3, 3))
    for b in range(N):
        frames_one(q[b], chain, o, z)
        for r in range(3):
            out_p[b, r] = o[n, r]
        tcp_rotation_one(z, out_R[b])


@njit(**NJIT)
def jacobian6_batch(q, chain, out_J):
    """The TCP's Jacobian out_J (N, 6, n): linear rows (m/rad), then angular (1), base frame."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 1, 3))
    for b in range(N):
        frames_one(q[b], chain, o, z)
        jacobian_one(o, z, n, 3, out_J[b])
        for j in range(n):
            out_J[b, 3, j] = z[j, 0]
            out_J[b, 4, j] = z[j, 1]
            out_J[b, 5, j] = z[j, 2]


@njit(**NJIT)
def task_batch(q, chain, m, code, x_d, use_target, out_J, out_e, out_pos, out_rot):
    """The task's rows for a batch q (N, n): J_t out_J (N, tm, n) and, with targets x_d
    (N, target_w), e_t out_e (N, tm), the position error out_pos (N,) m and the orientation
    error out_rot (N,) rad. ``use_target`` False: no errors, and the axis kind's basis from the
    TCP's own axis (as the index has it)."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 3, 3))
    for b in range(N):
        frames_one(q[b], chain, o, z)
        if use_target:
            out_pos[b], out_rot[b] = task_rows_one(o, z, code, m, x_d[b], out_J[b], out_e[b])
        else:
            task_jacobian_one(o, z, code, m, z[n, 0], z[n, 1], z[n, 2], out_J[b])


@njit(**NJIT)
def pack_target_batch(code, m, p, R, out):
    """x_d (N, target_w) of positions p (N, m) and rotations R (N, 3, 3)."""
    for b in range(p.shape[0]):
        pack_target_one(code, m, p[b], R[b], out[b])


@njit(**NJIT)
def pack_velocity_batch(code, m, x_d, v, w, out):
    """xdot_d (N, tm) of velocities v (N, m) m/s and w (N, 3) rad/s against targets x_d."""
    for b in range(v.shape[0]):
        pack_velocity_one(code, m, x_d[b], v[b], w[b], out[b])



@njit(**NJIT)
def polyline_points(cum, vertices, s, out):
    """Points at arclengths ``s`` (N,) m along the polyline ``vertices`` (V, m) with cumulative
    arclengths ``cum`` (V,) (from 0, or from where a piece of a longer path begins): clamped to
    the ends, linear inside a segment; out (N, m)."""
    last = cum.shape[0] - 2
    length = cum[-1]
    m = vertices.shape[1]
    for b in range(s.shape[0]):
        sb = min(max(s[b], cum[0]), length)  # cum[0] is 0 for a whole path
        lo, hi = 0, cum.shape[0]  # searchsorted(cum, sb, side="right") - 1, clipped to segments
        while lo < hi:
            mid = (lo + hi) // 2
            if cum[mid] <= sb:
                lo = mid + 1
            else:
                hi = mid
        k = min(max(lo - 1, 0), last)
        t = (sb - cum[k]) / (cum[k + 1] - cum[k])
        for r in range(m):
            out[b, r] = vertices[k, r] * (1 - t) + vertices[k + 1, r] * t
