"""Compiled (numba) inner loops of the batched kinematics and index.

Each kernel loops over a batch of configurations ``q`` of shape (N, n) and does per-configuration
scalar work on small fixed-size arrays: no temporaries per configuration, so one core evaluates
millions of configurations a second. The public, documented API is in :mod:`amsipd.core.kinematics`
and :mod:`amsipd.core.index`; these functions take the plain arrays of :class:`amsipd.core.model.ArmModel`
and :class:`amsipd.core.model.SceneModel`.

Conventions: a chain is a tuple of arrays (``ArmModel.chain``). Standard DH, five arrays
(cos alpha, sin alpha, a, d, offset): ``T_k = Rz(theta_k) Tz(d_k) Tx(a_k) Rx(alpha_k)`` with
``theta_k = q_k + offset_k`` (rad); frame 0 is the base; lengths in metres. A planar chain is the
DH chain with alpha = d = offset = 0, read in x, y. A general chain (a URDF's), three arrays
(origin rotations, origin translations, offset): :mod:`amsipd.core.chain_kernels`. Both give
frames where origin k lies on joint k+1's axis and origin n is the hand; :func:`frames_one`
picks the code by the chain's type when a kernel is compiled, so a DH arm runs what it ran.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from numba import types
from numba.extending import overload

# numba's cache keyed by all the kernel sources (before any @njit), and the compile options
from .jit import NJIT, NJIT_INLINE  # noqa: F401  (NJIT is imported from here by other kernels)

from .bands import band_value, box_halves, boxes_sdist, boxes_sdist_below, polygon_sdist  # the one definition (eqs. 9-10)
from .chain_kernels import general_frames_one
from .task_kernels import (TASK_AXIS, jacobian_one, pack_target_one, pack_velocity_one,  # noqa: F401
                           task_error_one, task_jacobian_one, task_rows_one, tcp_rotation_one,
                           wrap_one)

# Accuracy guards. Below det / tr^m = GRAM_RTOL for C = J_n J_n^T (a near-singular hand; 5-6 task
# rows: a Cholesky pivot below GRAM_PIVOT times its diagonal entry, about 1.5 %) the row
# goes to numpy's pinv/SVD (about 1.4 % of random PA10 configurations); below
# e_p / (tr(G)^p tr(A)/tr(G)) = GRAM_LOSS a point's V_i is computed from M_i by Jacobi rotations.
GRAM_RTOL = 1e-4
GRAM_PIVOT = 1e-3
GRAM_LOSS = 1e-4


def frames_one(q, chain, o, z):
    """Origins ``o`` (n+1, 3) and joint axes ``z`` (n+1, 3) of all frames for one configuration
    of ``chain`` (DH or general); with ``z`` of n+3 rows, rows n+1 and n+2 get frame n's (the
    TCP's) x and y axes too (:func:`amsipd.core.task_kernels.tcp_rotation_one`). Compiled code
    only (the overload below)."""
    raise NotImplementedError("frames_one runs inside compiled kernels only")


@overload(frames_one, inline="always")
def _frames_one(q, chain, o, z):
    if isinstance(chain, types.BaseTuple) and len(chain) == 5:
        def dh(q, chain, o, z):
            dh_frames_one(q, chain[0], chain[1], chain[2], chain[3], chain[4], o, z)
        return dh
    if isinstance(chain, types.BaseTuple) and len(chain) == 3:
        def general(q, chain, o, z):
            general_frames_one(q, chain[0], chain[1], chain[2], o, z)
        return general
    return None


@njit(**NJIT_INLINE)
def dh_frames_one(q, ca, sa, a, d, off, o, z):
    """Origins ``o`` (n+1, 3) and joint axes ``z`` (n+1, 3) of all frames of a DH chain (``z`` of
    n+3 rows: frame n's x and y axes in rows n+1, n+2)."""
    n = q.shape[0]
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    o[0, 0] = 0.0
    o[0, 1] = 0.0
    o[0, 2] = 0.0
    z[0, 0] = 0.0
    z[0, 1] = 0.0
    z[0, 2] = 1.0
    for k in range(n):
        th = q[k] + off[k]
        ct = math.cos(th)
        st = math.sin(th)
        # translation of T_k in frame k-1: (a ct, a st, d)
        tx = a[k] * ct
        ty = a[k] * st
        tz = d[k]
        px += r00 * tx + r01 * ty + r02 * tz
        py += r10 * tx + r11 * ty + r12 * tz
        pz += r20 * tx + r21 * ty + r22 * tz
        # rotation Rz(th) Rx(alpha) = [[ct, -st ca, st sa], [st, ct ca, -ct sa], [0, sa, ca]]
        l00, l01, l02 = ct, -st * ca[k], st * sa[k]
        l10, l11, l12 = st, ct * ca[k], -ct * sa[k]
        l21, l22 = sa[k], ca[k]
        n00 = r00 * l00 + r01 * l10
        n01 = r00 * l01 + r01 * l11 + r02 * l21
        n02 = r00 * l02 + r01 * l12 + r02 * l22
        n10 = r10 * l00 + r11 * l10
        n11 = r10 * l01 + r11 * l11 + r12 * l21
        n12 = r10 * l02 + r11 * l12 + r12 * l22
        n20 = r20 * l00 + r21 * l10
        n21 = r20 * l01 + r21 * l11 + r22 * l21
        n22 = r20 * l02 + r21 * l12 + r22 * l22
        r00, r01, r02 = n00, n01, n02
        r10, r11, r12 = n10, n11, n12
        r20, r21, r22 = n20, n21, n22
        o[k + 1, 0] = px
        o[k + 1, 1] = py
        o[k + 1, 2] = pz
        z[k + 1, 0] = r02
        z[k + 1, 1] = r12
        z[k + 1, 2] = r22
    if z.shape[0] > n + 1:  # the caller wants frame n's whole rotation
        z[n + 1, 0] = r00
        z[n + 1, 1] = r10
        z[n + 1, 2] = r20
        z[n + 2, 0] = r01
        z[n + 2, 1] = r11
        z[n + 2, 2] = r21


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
def _gram(A, B, m, out):
    """out = A B^T for (m, n) matrices."""
    _gram2(A, m, B, m, out)


@njit(**NJIT_INLINE)
def _gram2(A, ra, B, rb, out):
    """out (ra, rb) = A B^T of the first ra rows of A and rb rows of B, (., n) each."""
    n = A.shape[1]
    for r in range(ra):
        for c in range(rb):
            s = 0.0
            for j in range(n):
                s += A[r, j] * B[c, j]
            out[r, c] = s


@njit(**NJIT_INLINE)
def _inv_sym(C, m, out, rtol):
    """Inverse of a symmetric 2x2 or 3x3 matrix; False when det < rtol tr^m."""
    if m == 2:
        det = C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0]
        scale = C[0, 0] + C[1, 1]
        if not (abs(det) > rtol * scale * scale):
            return False
        out[0, 0] = C[1, 1] / det
        out[1, 1] = C[0, 0] / det
        out[0, 1] = -C[0, 1] / det
        out[1, 0] = -C[1, 0] / det
        return True
    c00 = C[1, 1] * C[2, 2] - C[1, 2] * C[2, 1]
    c01 = C[1, 2] * C[2, 0] - C[1, 0] * C[2, 2]
    c02 = C[1, 0] * C[2, 1] - C[1, 1] * C[2, 0]
    det = C[0, 0] * c00 + C[0, 1] * c01 + C[0, 2] * c02
    scale = C[0, 0] + C[1, 1] + C[2, 2]
    if not (abs(det) > rtol * scale * scale * scale):
        return False
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (C[0, 2] * C[2, 1] - C[0, 1] * C[2, 2]) / det
    out[1, 1] = (C[0, 0] * C[2, 2] - C[0, 2] * C[2, 0]) / det
    out[2, 1] = (C[0, 1] * C[2, 0] - C[0, 0] * C[2, 1]) / det
    out[0, 2] = (C[0, 1] * C[1, 2] - C[0, 2] * C[1, 1]) / det
    out[1, 2] = (C[0, 2] * C[1, 0] - C[0, 0] * C[1, 2]) / det
    out[2, 2] = (C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0]) / det
    return True


@njit(**NJIT_INLINE)
def _inv_spd(C, t, out, rtol, pivot, L):
    """Inverse of a symmetric positive (t, t) matrix into out: t <= 3 by cofactors
    (:func:`_inv_sym`, det < rtol tr^t refused), t = 4..6 (the axis and pose tasks' rows) by
    Cholesky (L (t, t) its workspace), refused (False) where a pivot is below ``pivot`` times
    its diagonal entry (a measure that the rows' units - m and rad - do not change)."""
    if t <= 3:
        return _inv_sym(C, t, out, rtol)
    for j in range(t):
        d = C[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not (d > pivot * C[j, j]):
            return False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, t):
            s = C[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    for c in range(t):  # column c of C^-1: L y = e_c, then L^T x = y, in place in out[:, c]
        for i in range(t):
            s = 1.0 if i == c else 0.0
            for k in range(i):
                s -= L[i, k] * out[k, c]
            out[i, c] = s / L[i, i]
        for i in range(t - 1, -1, -1):
            s = out[i, c]
            for k in range(i + 1, t):
                s -= L[k, i] * out[k, c]
            out[i, c] = s / L[i, i]
    return True


@njit(**NJIT_INLINE)
def _elem_sym(G, m, p):
    """e_p of the eigenvalues of the symmetric (m, m) matrix G: the sum of its p x p principal
    minors. With rank(G) <= p this is (sigma_1 ... sigma_p)^2 of M, G = M M^T (eq. 15)."""
    if p == 1:
        s = 0.0
        for r in range(m):
            s += G[r, r]
        return s
    if m == 2:  # p == 2
        return G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
    if p == 2:
        return (
            G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
            + G[0, 0] * G[2, 2] - G[0, 2] * G[2, 0]
            + G[1, 1] * G[2, 2] - G[1, 2] * G[2, 1]
        )
    return (
        G[0, 0] * (G[1, 1] * G[2, 2] - G[1, 2] * G[2, 1])
        - G[0, 1] * (G[1, 0] * G[2, 2] - G[1, 2] * G[2, 0])
        + G[0, 2] * (G[1, 0] * G[2, 1] - G[1, 1] * G[2, 0])
    )


@njit(**NJIT_INLINE)
def _sv_product(Ji, Bm, Ci, Jn, m, tm, p, M):
    """sigma_1 ... sigma_p of M_i = J_i - (J_i J_t^T) C^-1 J_t formed explicitly (eq. 6; J_t
    the task's tm rows), by one-sided Jacobi rotations of its rows: accurate where the Gram
    matrix is ill-conditioned."""
    n = Ji.shape[1]
    for r in range(m):
        for j in range(n):
            s = Ji[r, j]
            for u in range(tm):
                w = 0.0
                for v in range(tm):
                    w += Bm[r, v] * Ci[v, u]
                s -= w * Jn[u, j]
            M[r, j] = s
    for sweep in range(40):
        rotated = False
        for r in range(m - 1):
            for c in range(r + 1, m):
                al = 0.0
                be = 0.0
                ga = 0.0
                for j in range(n):
                    al += M[r, j] * M[r, j]
                    be += M[c, j] * M[c, j]
                    ga += M[r, j] * M[c, j]
                if abs(ga) > 1e-15 * math.sqrt(al * be) and ga != 0.0:
                    rotated = True
                    zeta = (be - al) / (2.0 * ga)
                    t = (1.0 if zeta >= 0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                    cs = 1.0 / math.sqrt(1.0 + t * t)
                    sn = cs * t
                    for j in range(n):
                        x = M[r, j]
                        y = M[c, j]
                        M[r, j] = cs * x - sn * y
                        M[c, j] = sn * x + cs * y
        if not rotated:
            break
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for r in range(m):
        nr = 0.0
        for j in range(n):
            nr += M[r, j] * M[r, j]
        nr = math.sqrt(nr)
        if nr > s1:
            s1, s2, s3 = nr, s1, s2
        elif nr > s2:
            s2, s3 = nr, s2
        elif nr > s3:
            s3 = nr
    if p == 1:
        return s1
    if p == 2:
        return s1 * s2
    return s1 * s2 * s3


@njit(**NJIT_INLINE)
def _amsi_one(o, z, m, code, tm, pts, ranks, cp, Jn, Ji, C, Ci, A, Bm, G, Mw, L, out_V):
    """V_i of every AMSI point and E for one configuration (eqs. 6, 13-17), N = I - J_t^+ J_t
    the null space of the task's tm rows J_t (the hand position's m rows for the position task).

    Uses M_i M_i^T = J_i N J_i^T = J_i J_i^T - (J_i J_t^T) (J_t J_t^T)^-1 (J_t J_i^T), so no
    pseudo-inverse and no SVD. Returns NaN when J_t is singular (the caller falls back to SVD).
    """
    n = o.shape[0] - 1
    task_jacobian_one(o, z, code, m, z[n, 0], z[n, 1], z[n, 2], Jn)
    _gram(Jn, Jn, tm, C)
    if not _inv_spd(C, tm, Ci, GRAM_RTOL, GRAM_PIVOT, L):
        return np.nan
    E = 0.0
    for i in range(pts.shape[0]):
        jacobian_one(o, z, pts[i], m, Ji)
        _gram(Ji, Ji, m, A)
        _gram2(Ji, m, Jn, tm, Bm)
        for r in range(m):
            for c in range(m):
                s = A[r, c]
                for u in range(tm):
                    for v in range(tm):
                        s -= Bm[r, u] * Ci[u, v] * Bm[c, v]
                G[r, c] = s
        e = _elem_sym(G, m, ranks[i])
        # Digits lost: the subtraction A - B C^-1 B^T cancels tr(A)/tr(G), and the Gram matrix
        # squares the conditioning sigma_1^2/sigma_p^2 ~ tr(G)^p/e_p. Where the two together
        # could cost more than ~1e-11 relative, hand the configuration to the SVD path.
        trA = 0.0
        trG = 0.0
        for r in range(m):
            trA += A[r, r]
            trG += G[r, r]
        if e > 0.0 and trG > 0.0 and e * trG > GRAM_LOSS * trA * trG ** ranks[i]:
            V = cp[i] * math.sqrt(e)
        else:
            V = cp[i] * _sv_product(Ji, Bm, Ci, Jn, m, tm, ranks[i], Mw)
        out_V[i] = V
        E += V
    return E


@njit(**NJIT_INLINE)
def _grid_code(x, y, grid, x0, y0, h):
    """Band code of the grid cell holding (x, y): 0 inside, k in 1..nk band u_k, nk+1 beyond the
    bands, -1 where the cell straddles a band boundary. Off the grid: beyond the bands."""
    fx = (x - x0) / h
    fy = (y - y0) / h
    if fx < 0.0 or fy < 0.0 or fx >= grid.shape[0] or fy >= grid.shape[1]:
        return 127
    return grid[int(fx), int(fy)]


@njit(**NJIT_INLINE)
def _specified_point(o, fa, fb, t):
    """The point at fraction t from the origin of frame fa to that of frame fb (m)."""
    return (o[fa, 0] + t * (o[fb, 0] - o[fa, 0]), o[fa, 1] + t * (o[fb, 1] - o[fa, 1]),
            o[fa, 2] + t * (o[fb, 2] - o[fa, 2]))


@njit(**NJIT_INLINE)
def _potential_one(o, seg_from, seg_to, seg_pen, per_link, m, poly, halves, grid, gx0, gy0, gh,
                   v0, v, dh):
    """Potential U of eqs. 9-10 for one configuration: the sum of a(s_ij) over specified points
    (a spatial object: the boxes as :func:`amsipd.core.bands.box_halves` gives them)."""
    U = 0.0
    nk = v.shape[0]
    reach = nk * dh  # beyond the last band a(s) = 0: the boxes' distances matter below it only
    for s in range(seg_from.shape[0]):
        fa = seg_from[s]
        fb = seg_to[s]
        pen = seg_pen[s]
        for jj in range(per_link):
            x, y, zz = _specified_point(o, fa, fb, (jj + 0.5) / per_link)
            if m == 3:
                d = boxes_sdist_below(x, y, zz, halves, 0.0 if pen else reach)
            else:
                code = _grid_code(x, y, grid, gx0, gy0, gh) if gh > 0.0 else -1
                if code == 0:
                    U += v0
                elif code > 0:
                    if code <= nk and not pen:
                        U += v[code - 1]
                    continue
                else:
                    d = polygon_sdist(x, y, poly)
                    U += band_value(d, pen, v0, v, dh)
                continue
            U += band_value(d, pen, v0, v, dh)
    return U


@njit(**NJIT)
def index_batch(q, chain, m, code, tm, pts, ranks, cp, seg_from, seg_to, seg_pen, per_link,
                poly, boxes, grid, gx0, gy0, gh, v0, v, dh, out_E, out_U, out_V):
    """E (eqs. 13-17) in the null space of the task's tm rows (kind ``code``,
    :mod:`amsipd.core.task_kernels`), U (eqs. 9-10) and V_i for a batch q (N, n). E is NaN where
    J_t is singular (the caller recomputes those rows by SVD)."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 1, 3))
    Jn = np.empty((tm, n))
    Ji = np.empty((m, n))
    C = np.empty((tm, tm))
    Ci = np.empty((tm, tm))
    A = np.empty((m, m))
    Bm = np.empty((m, tm))
    G = np.empty((m, m))
    Mw = np.empty((m, n))
    L = np.empty((tm, tm))
    halves = np.empty(boxes.shape)
    box_halves(boxes, halves)
    for b in range(N):
        frames_one(q[b], chain, o, z)
        out_E[b] = _amsi_one(o, z, m, code, tm, pts, ranks, cp, Jn, Ji, C, Ci, A, Bm, G, Mw, L,
                             out_V[b])
        out_U[b] = _potential_one(o, seg_from, seg_to, seg_pen, per_link, m, poly, halves, grid,
                                  gx0, gy0, gh, v0, v, dh)


@njit(**NJIT)
def polygon_field(poly, x0, y0, h, nx, ny):
    """Exact signed distance sampled on the grid x0 + i h, y0 + j h (i < nx, j < ny)."""
    out = np.empty((nx, ny))
    for i in range(nx):
        for j in range(ny):
            out[i, j] = polygon_sdist(x0 + i * h, y0 + j * h, poly)
    return out


@njit(**NJIT)
def dls_project(q, targets, chain, m, code, tm, lo, hi, iters, damping, out_err, out_rot):
    """Damped-least-squares projection of each q (N, n) onto the task's target x_d (N,
    target_w), all tm rows (:mod:`amsipd.core.task_kernels`), in place:
    q += J_t^T (J_t J_t^T + lambda^2 I)^-1 e_t, clamped to [lo, hi]. out_err (N,) gets the final
    position error (m), out_rot (N,) the orientation error (rad; 0 for the position task)."""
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
            _gram(J, J, tm, C)
            for r in range(tm):
                C[r, r] += lam2
            if not _inv_spd(C, tm, Ci, 1e-14, 1e-14, L):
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


@njit(**NJIT_INLINE)
def sdf_sample(sdf, geom, x, y):
    """The signed distance (m) at (x, y) from a sampled field: bilinear between cell centres
    ``geom`` = (x0, y0, h, far): cell [i, j] is centred at (x0 + (i + 0.5) h, y0 + (j + 0.5) h);
    off the field, ``far`` (the field's clamp: nothing known there)."""
    h = geom[2]
    fx = (x - geom[0]) / h - 0.5
    fy = (y - geom[1]) / h - 0.5
    nx = sdf.shape[0]
    ny = sdf.shape[1]
    if fx < -0.5 or fy < -0.5 or fx > nx - 0.5 or fy > ny - 0.5:
        return geom[3]
    fx = min(max(fx, 0.0), nx - 1.0)
    fy = min(max(fy, 0.0), ny - 1.0)
    i = min(int(fx), nx - 2) if nx > 1 else 0
    j = min(int(fy), ny - 2) if ny > 1 else 0
    tx = fx - i
    ty = fy - j
    i1 = min(i + 1, nx - 1)
    j1 = min(j + 1, ny - 1)
    return ((1 - tx) * ((1 - ty) * sdf[i, j] + ty * sdf[i, j1])
            + tx * ((1 - ty) * sdf[i1, j] + ty * sdf[i1, j1]))


PEN_SAMPLE_M = 0.005  # the hand link's clearance is sampled at most this far apart (m)


@njit(**NJIT_INLINE)
def _object_sdist(x, y, zz, m, poly, boxes, sdf, sdf_geom):
    """Signed distance (m) of a point to the object: boxes, a sampled field or a polygon."""
    if m == 3:
        return boxes_sdist(x, y, zz, boxes)
    if sdf_geom[2] > 0.0:
        return sdf_sample(sdf, sdf_geom, x, y)
    return polygon_sdist(x, y, poly)


@njit(**NJIT)
def clearance_batch(q, chain, m, seg_from, seg_to, seg_pen, per_link, poly, boxes,
                    sdf, sdf_geom, out_body, out_hand):
    """Smallest signed distance (m) to the object for a batch: out_body over the specified
    points of the segments that count bands, out_hand along the penetration-only (hand) link
    (+inf where there are none). Exact to the polygon or boxes; from the sampled field ``sdf``
    (an object map, :func:`sdf_sample`) where ``sdf_geom[2]`` (its cell) is > 0.

    The hand link is judged along its length, not at its specified points only: from its joint
    to its last specified point (the rest touches the surface by design, docs/spec.md section 1)
    every PEN_SAMPLE_M at most, so that an object smaller than the points' spacing (a tenth of
    the link) cannot slip between them. The body's bands (docs/spec.md sections 1-2) keep it many
    spacings away."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 1, 3))
    last = (per_link - 0.5) / per_link
    for b in range(N):
        frames_one(q[b], chain, o, z)
        body = np.inf
        hand = np.inf
        for s in range(seg_from.shape[0]):
            fa = seg_from[s]
            fb = seg_to[s]
            if seg_pen[s]:
                length = math.sqrt((o[fb, 0] - o[fa, 0]) ** 2 + (o[fb, 1] - o[fa, 1]) ** 2
                                   + (o[fb, 2] - o[fa, 2]) ** 2)
                ns = max(per_link, int(math.ceil(last * length / PEN_SAMPLE_M)) + 1)
                for jj in range(ns):
                    x, y, zz = _specified_point(o, fa, fb, last * jj / (ns - 1))
                    hand = min(hand, _object_sdist(x, y, zz, m, poly, boxes, sdf, sdf_geom))
            else:
                for jj in range(per_link):
                    x, y, zz = _specified_point(o, fa, fb, (jj + 0.5) / per_link)
                    body = min(body, _object_sdist(x, y, zz, m, poly, boxes, sdf, sdf_geom))
        out_body[b] = body
        out_hand[b] = hand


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
