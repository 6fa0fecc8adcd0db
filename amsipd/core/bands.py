"""The object's signed distance and the potential bands of eqs. 9-10, one definition for all.

- :func:`polygon_sdist` and :func:`boxes_sdist`: the signed distance (m) of a point to a simple
  polygon's boundary (even-odd rule; < 0 strictly inside) and to a union of axis-aligned boxes
  (exact outside, < 0 inside): compiled scalar kernels that the index's kernels inline
  (:mod:`amsipd.core.kernels`), and :func:`polygon_sdist_points` / :func:`boxes_sdist_points`
  for arrays of points (the viewer, the ground truth).
- :func:`band_code`: the band of eq. 9 of a signed distance d: 0 inside (d < 0), k = 1..nk in
  band u_k for (k-1) dh <= d < k dh, nk + 1 beyond. The boundary is decided by the products
  k dh, not by the quotient d / dh, which can round across it (0.3 / 0.1 < 3; a float32 0.13
  over 0.13 gives 1.0): a distance is in the band the inequality of eq. 9 puts it in, in
  float64, whatever its type. :func:`band_codes` is the same for an array (the object map's
  grid, the viewer's points), :func:`band_value` the value a(s) it gives (the index).

The test oracle :mod:`amsipd.offline.reference` is written apart from these on purpose.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import jit  # noqa: F401  (numba's cache keyed by all the kernel sources: before any @njit)

NJIT = dict(cache=True, nogil=True, fastmath=True, error_model="numpy")
NJIT_INLINE = dict(NJIT, inline="always")
# no fastmath where a boundary is decided: d >= k dh must be the comparison written
NJIT_EXACT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**NJIT_INLINE)
def polygon_sdist(x, y, poly):
    """Exact signed distance (m) from (x, y) to a simple polygon's boundary: < 0 strictly inside."""
    nv = poly.shape[0]
    best = np.inf
    inside = False
    for k in range(nv):
        ax = poly[k, 0]
        ay = poly[k, 1]
        bx = poly[(k + 1) % nv, 0]
        by = poly[(k + 1) % nv, 1]
        ex = bx - ax
        ey = by - ay
        wx = x - ax
        wy = y - ay
        t = (wx * ex + wy * ey) / (ex * ex + ey * ey)
        t = min(1.0, max(0.0, t))
        dx = wx - t * ex
        dy = wy - t * ey
        dd = dx * dx + dy * dy
        if dd < best:
            best = dd
        if (ay > y) != (by > y):
            xc = ax + (y - ay) * ex / ey
            if x < xc:
                inside = not inside
    dist = math.sqrt(best)
    if inside and dist > 0.0:
        return -dist
    return dist


@njit(**NJIT_INLINE)
def boxes_sdist(x, y, zz, boxes):
    """Signed distance (m) to a union of axis-aligned boxes (B, 2, 3): exact outside, < 0 inside."""
    best = np.inf
    for k in range(boxes.shape[0]):
        qx = abs(x - 0.5 * (boxes[k, 0, 0] + boxes[k, 1, 0])) - 0.5 * (boxes[k, 1, 0] - boxes[k, 0, 0])
        qy = abs(y - 0.5 * (boxes[k, 0, 1] + boxes[k, 1, 1])) - 0.5 * (boxes[k, 1, 1] - boxes[k, 0, 1])
        qz = abs(zz - 0.5 * (boxes[k, 0, 2] + boxes[k, 1, 2])) - 0.5 * (boxes[k, 1, 2] - boxes[k, 0, 2])
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        oz = max(qz, 0.0)
        sd = math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)
        if sd < best:
            best = sd
    return best


@njit(**NJIT_INLINE)
def box_halves(boxes, out):
    """Centres out[k, 0] and half sizes out[k, 1] (m) of boxes (B, 2, 3) of min/max corners, as
    :func:`boxes_sdist` computes them (for :func:`boxes_sdist_below`, once per batch)."""
    for k in range(boxes.shape[0]):
        for i in range(3):
            out[k, 0, i] = 0.5 * (boxes[k, 0, i] + boxes[k, 1, i])
            out[k, 1, i] = 0.5 * (boxes[k, 1, i] - boxes[k, 0, i])


@njit(**NJIT_INLINE)
def boxes_sdist_below(x, y, zz, halves, reach):
    """:func:`boxes_sdist` (m) where it is below ``reach`` (m), else +inf, of the boxes given by
    :func:`box_halves`: the potential's bands end at n_k dh (the hand link's at 0), and a box
    whose bound max(q) >= reach (the signed distance is at least that) is passed by without
    its square root. The boxes it keeps give the same number as :func:`boxes_sdist`: the
    smallest one, computed the same way."""
    best = np.inf
    for k in range(halves.shape[0]):
        qx = abs(x - halves[k, 0, 0]) - halves[k, 1, 0]
        qy = abs(y - halves[k, 0, 1]) - halves[k, 1, 1]
        qz = abs(zz - halves[k, 0, 2]) - halves[k, 1, 2]
        bound = max(qx, max(qy, qz))
        if bound >= reach:
            continue
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        oz = max(qz, 0.0)
        sd = math.sqrt(ox * ox + oy * oy + oz * oz) + min(bound, 0.0)
        if sd < best:
            best = sd
    return best if best < reach else np.inf


@njit(**dict(NJIT_EXACT, inline="always"))
def band_code(d, dh, nk):
    """The band code of eq. 9 of a signed distance ``d`` (m), bands of width ``dh`` (m), ``nk``
    of them: 0 inside (d < 0), k = 1..nk for (k-1) dh <= d < k dh, nk + 1 beyond (nk dh <= d)."""
    d = float(d)
    if d < 0.0:
        return 0
    if d >= nk * dh:
        return nk + 1
    k = int(d / dh)  # the quotient, then corrected by the products
    if k > 0 and d < k * dh:
        k -= 1
    elif d >= (k + 1) * dh:
        k += 1
    return k + 1


@njit(**dict(NJIT_EXACT, inline="always"))
def band_value(d, pen_only, v0, v, dh):
    """a(s) of eq. 9 for a signed distance ``d`` (m): v0 inside, v_k in band u_k, 0 beyond the
    bands; a penetration-only point (the hand link, docs/spec.md section 1) only v0 or 0."""
    if d < 0.0:
        return v0
    if pen_only:
        return 0.0
    k = band_code(d, dh, v.shape[0])
    if k <= v.shape[0]:
        return v[k - 1]
    return 0.0


@njit(**NJIT_EXACT)
def _band_codes(d, dh, nk, out):
    for i in range(d.shape[0]):
        out[i] = band_code(d[i], dh, nk)


@njit(**NJIT_EXACT)
def _band_values(d, pen_only, v0, v, dh, out):
    for i in range(d.shape[0]):
        out[i] = band_value(d[i], pen_only[i], v0, v, dh)


@njit(**NJIT)
def _polygon_sdist_points(poly, pts, out):
    for i in range(pts.shape[0]):
        out[i] = polygon_sdist(pts[i, 0], pts[i, 1], poly)


@njit(**NJIT)
def _boxes_sdist_points(boxes, pts, out):
    for i in range(pts.shape[0]):
        out[i] = boxes_sdist(pts[i, 0], pts[i, 1], pts[i, 2], boxes)


def band_codes(d_m, dh_m: float, nk: int, dtype=np.int64) -> np.ndarray:
    """:func:`band_code` of every signed distance of ``d_m`` (any shape, float32 or float64)."""
    d = np.asarray(d_m)
    if d.dtype not in (np.float32, np.float64):
        d = d.astype(np.float64)
    flat = np.ascontiguousarray(d).reshape(-1)
    out = np.empty(flat.shape[0], np.int64)
    _band_codes(flat, float(dh_m), int(nk), out)
    return out.reshape(d.shape).astype(dtype, copy=False)


def band_values(d_m, pen_only, v0: float, v, dh_m: float) -> np.ndarray:
    """:func:`band_value` of every signed distance of ``d_m`` with ``pen_only`` (same shape, or
    one that broadcasts to it)."""
    d = np.asarray(d_m, float)
    pen = np.ascontiguousarray(np.broadcast_to(np.asarray(pen_only, np.bool_), d.shape)).reshape(-1)
    out = np.empty(d.size)
    _band_values(np.ascontiguousarray(d).reshape(-1), pen, float(v0), np.asarray(v, float),
                 float(dh_m), out)
    return out.reshape(d.shape)


def _per_point(kernel, obj_m, pts_m, dim: int) -> np.ndarray:
    p = np.asarray(pts_m, float)
    flat = np.ascontiguousarray(p.reshape(-1, dim))
    out = np.empty(flat.shape[0])
    kernel(np.ascontiguousarray(obj_m, dtype=float), flat, out)
    return out.reshape(p.shape[:-1])


def polygon_sdist_points(poly_m, pts_m) -> np.ndarray:
    """:func:`polygon_sdist` (m) of points (..., 2) to the polygon (k, 2): shape (...)."""
    return _per_point(_polygon_sdist_points, poly_m, pts_m, 2)


def boxes_sdist_points(boxes_m, pts_m) -> np.ndarray:
    """:func:`boxes_sdist` (m) of points (..., 3) to the boxes (B, 2, 3): shape (...)."""
    return _per_point(_boxes_sdist_points, boxes_m, pts_m, 3)


def warm() -> None:
    """Load (or compile) the array kernels for the types the daemon's processes call them with."""
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    polygon_sdist_points(poly, np.zeros((1, 2)))
    boxes_sdist_points(np.zeros((1, 2, 3)), np.zeros((1, 3)))
    for dtype in (np.float32, np.float64):
        band_codes(np.zeros(1, dtype), 0.1, 3)
    band_values(np.zeros(1), np.zeros(1, bool), -1.0, np.array([-1.0]), 0.1)
