"""Compiled small dense linear algebra of one configuration, on the fixed-size work arrays the
batch kernels preallocate: Gram products, the inverse of a small symmetric matrix (cofactors up
to 3 x 3, Cholesky for the 4-6 rows of the axis and pose tasks, each refusing a near-singular
one), and the elementary symmetric functions of a Gram matrix's eigenvalues (the AMSI's
products of singular values, eq. 15). The index (:mod:`amsipd.core.index_kernels`) and the
projection onto the hand target (:func:`amsipd.core.kernels.dls_project`) inline them.
"""

from __future__ import annotations

import math

from numba import njit

from .jit import NJIT_INLINE


@njit(**NJIT_INLINE)
def gram(A, B, m, out):
    """out = A B^T for (m, n) matrices."""
    gram2(A, m, B, m, out)


@njit(**NJIT_INLINE)
def gram_lower(A, m, out):
    """The lower triangle (diagonal included) of out = A A^T for an (m, n) matrix: what
    :func:`inv_spd`'s Cholesky (m >= 4) reads; each entry as :func:`gram` computes it."""
    n = A.shape[1]
    for r in range(m):
        for c in range(r + 1):
            s = 0.0
            for j in range(n):
                s += A[r, j] * A[c, j]
            out[r, c] = s


@njit(**NJIT_INLINE)
def gram2(A, ra, B, rb, out):
    """out (ra, rb) = A B^T of the first ra rows of A and rb rows of B, (., n) each."""
    n = A.shape[1]
    for r in range(ra):
        for c in range(rb):
            s = 0.0
            for j in range(n):
                s += A[r, j] * B[c, j]
            out[r, c] = s


@njit(**NJIT_INLINE)
def inv_sym(C, m, out, rtol):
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
def inv_spd(C, t, out, rtol, pivot, L):
    """Inverse of a symmetric positive (t, t) matrix into out: t <= 3 by cofactors
    (:func:`inv_sym`, det < rtol tr^t refused), t = 4..6 (the axis and pose tasks' rows) by
    Cholesky (L (t, t) its workspace), refused (False) where a pivot is below ``pivot`` times
    its diagonal entry (a measure that the rows' units - m and rad - do not change)."""
    if t <= 3:
        return inv_sym(C, t, out, rtol)
    # (only C's lower triangle is read from here on)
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
    # C^-1 column by column: L y = e_c, then L^T x = y, in place in out[:, c]. Row by row over
    # all columns (the columns' chains interleave), each entry's operations in the order of its
    # column's solve; y[k, c] = 0 for k < c adds nothing. (L[i, i] is read at each division: one
    # divisor shared by a row's divisions would let fastmath turn them into a reciprocal's
    # products, other numbers than the division's.)
    for i in range(t):
        for c in range(i + 1):
            s = 1.0 if i == c else 0.0
            for k in range(c, i):
                s -= L[i, k] * out[k, c]
            out[i, c] = s / L[i, i]
        for c in range(i + 1, t):
            out[i, c] = 0.0
    for i in range(t - 1, -1, -1):
        for c in range(t):
            s = out[i, c]
            for k in range(i + 1, t):
                s -= L[k, i] * out[k, c]
            out[i, c] = s / L[i, i]
    return True


@njit(**NJIT_INLINE)
def elem_sym(G, m, p):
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
