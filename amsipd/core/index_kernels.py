"""Compiled AMSIP index of a batch of configurations: the AMSI E of the points in the null space
of the task's rows (eqs. 6, 13-17) and the potential U of the object's bands (eqs. 9-10), with
the V_i of every point. The public API is :mod:`amsipd.core.index`; these take the plain arrays
of :class:`amsipd.core.model.ArmModel` and :class:`amsipd.core.model.SceneModel`, the chain's
frames from :func:`amsipd.core.chain_kernels.frames_one` and the task's rows from
:mod:`amsipd.core.task_kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bands import band_value, box_halves, boxes_sdist_below, polygon_sdist  # the one definition (eqs. 9-10)
from .chain_kernels import frames_one, specified_point
from .jit import NJIT, NJIT_INLINE
from .linalg_kernels import elem_sym, gram, gram2, gram_lower, inv_spd
from .task_kernels import jacobian_one, task_jacobian_one

# Accuracy guards. Below det / tr^m = GRAM_RTOL for C = J_n J_n^T (a near-singular hand; 5-6 task
# rows: a Cholesky pivot below GRAM_PIVOT times its diagonal entry, about 1.5 %) the row
# goes to numpy's pinv/SVD (about 1.4 % of random PA10 configurations); below
# e_p / (tr(G)^p tr(A)/tr(G)) = GRAM_LOSS a point's V_i is computed from M_i by Jacobi rotations.
GRAM_RTOL = 1e-4
GRAM_PIVOT = 1e-3
GRAM_LOSS = 1e-4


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
def amsi_one(o, z, m, code, tm, pts, ranks, cp, Jn, Ji, C, Ci, A, Bm, G, Mw, L, out_V):
    """V_i of every AMSI point and E for one configuration (eqs. 6, 13-17), N = I - J_t^+ J_t
    the null space of the task's tm rows J_t (the hand position's m rows for the position task).

    Uses M_i M_i^T = J_i N J_i^T = J_i J_i^T - (J_i J_t^T) (J_t J_t^T)^-1 (J_t J_i^T), so no
    pseudo-inverse and no SVD. Returns NaN when J_t is singular (the caller falls back to SVD).
    """
    n = o.shape[0] - 1
    task_jacobian_one(o, z, code, m, z[n, 0], z[n, 1], z[n, 2], Jn)
    if tm > 3:
        gram_lower(Jn, tm, C)  # what inv_spd reads of it
    else:
        gram(Jn, Jn, tm, C)
    if not inv_spd(C, tm, Ci, GRAM_RTOL, GRAM_PIVOT, L):
        return np.nan
    E = 0.0
    for i in range(pts.shape[0]):
        jacobian_one(o, z, pts[i], m, Ji)
        gram(Ji, Ji, m, A)
        gram2(Ji, m, Jn, tm, Bm)
        if tm > 3:
            # the axis and pose tasks' 5-6 rows: T = B C^-1 first (in Mw, which _sv_product
            # overwrites after), then G = A - T B^T on one triangle: m tm^2 + m(m+1)/2 tm
            # products, not m^2 tm^2 (162 against 324 for a 6-row task in 3-D)
            for r in range(m):
                for v in range(tm):
                    w = 0.0
                    for u in range(tm):
                        w += Bm[r, u] * Ci[u, v]
                    Mw[r, v] = w
            for r in range(m):
                for c in range(r, m):
                    s = A[r, c]
                    for v in range(tm):
                        s -= Mw[r, v] * Bm[c, v]
                    G[r, c] = s
                    G[c, r] = s
        else:  # the position task's rows: the order of today's figures, bit for bit
            for r in range(m):
                for c in range(m):
                    s = A[r, c]
                    for u in range(tm):
                        for v in range(tm):
                            s -= Bm[r, u] * Ci[u, v] * Bm[c, v]
                    G[r, c] = s
        e = elem_sym(G, m, ranks[i])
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
def potential_one(o, seg_from, seg_to, seg_pen, per_link, m, poly, halves, grid, gx0, gy0, gh,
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
            x, y, zz = specified_point(o, fa, fb, (jj + 0.5) / per_link)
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
        out_E[b] = amsi_one(o, z, m, code, tm, pts, ranks, cp, Jn, Ji, C, Ci, A, Bm, G, Mw, L,
                             out_V[b])
        out_U[b] = potential_one(o, seg_from, seg_to, seg_pen, per_link, m, poly, halves, grid,
                                  gx0, gy0, gh, v0, v, dh)
