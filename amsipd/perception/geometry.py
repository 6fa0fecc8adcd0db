"""Planar polygons: point-in-polygon, clipping, and exact area coverage on a pixel or cell grid
(the renderer's anti-aliasing and the object map's rasterising share it)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of points (N, 2) against a polygon (E, 2): (N,) bool."""
    p = np.asarray(pts, float)
    a = np.asarray(poly, float)
    b = np.roll(a, -1, axis=0)
    x, y = p[:, None, 0], p[:, None, 1]
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    return (np.count_nonzero(crosses & (x < xc), axis=1) % 2) == 1


def signed_area(poly: np.ndarray) -> float:
    """The shoelace area of a polygon (P, 2): > 0 counter-clockwise in a y-up frame."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def clip_polygon(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of ``subject`` (P, 2) inside the convex polygon ``clip``
    (C, 2) (either orientation). Returns (Q, 2), Q = 0 when nothing is left."""
    clip = np.asarray(clip, float)
    if signed_area(clip) < 0:
        clip = clip[::-1]
    out = [tuple(p) for p in np.asarray(subject, float)]
    for i in range(len(clip)):
        if not out:
            break
        a, b = clip[i], clip[(i + 1) % len(clip)]
        ex, ey = b - a

        def side(p):
            return ex * (p[1] - a[1]) - ey * (p[0] - a[0])

        src, out = out, []
        for j in range(len(src)):
            p, q = src[j - 1], src[j]
            sp, sq = side(p), side(q)
            if sq >= 0:
                if sp < 0:
                    t = sp / (sp - sq)
                    out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
                out.append(q)
            elif sp >= 0:
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return np.array(out, float).reshape(-1, 2)


def clip_segments(a: np.ndarray, b: np.ndarray, clip: np.ndarray):
    """Cyrus-Beck: segments a -> b (S, 2) clipped to a convex polygon; (t0, t1) (S,) each, the
    part a + t (b - a), t0 <= t <= t1 (empty where t0 >= t1)."""
    if signed_area(clip) < 0:
        clip = clip[::-1]
    t0 = np.zeros(len(a))
    t1 = np.ones(len(a))
    d = b - a
    for i in range(len(clip)):
        c0, c1 = clip[i], clip[(i + 1) % len(clip)]
        n = np.array([-(c1[1] - c0[1]), c1[0] - c0[0]])  # inward normal of a CCW polygon
        num = (a - c0) @ n
        den = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -num / den
        entering = den > 0
        leaving = den < 0
        t0 = np.where(entering, np.maximum(t0, t), t0)
        t1 = np.where(leaving, np.minimum(t1, t), t1)
        t1 = np.where((den == 0) & (num < 0), -1.0, t1)
    return t0, t1



def _crossings(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, d: np.ndarray, edges: np.ndarray):
    """The parameters t in (0, 1) where segments a + t d cross the integers strictly between
    lo and hi: (edge index, t) arrays."""
    k0 = np.floor(lo) + 1
    n = np.maximum(0, np.ceil(hi) - k0).astype(np.int64)[edges]
    e = np.repeat(edges, n)
    k = k0[e] + (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
    return e, (k - a[e]) / d[e]


def polygon_coverage(polygons_px: Sequence[np.ndarray], width: int, height: int, holes: bool = False) -> np.ndarray:
    """The exact area fraction (height, width) float32 of each pixel covered by polygons (in
    pixel coordinates: pixel (r, c) is centred at x = c, y = r).

    ``holes`` False: the union of the polygons (each taken counter-clockwise; overlaps clamp to
    1). True: the polygons keep their own orientation, so that outlines of opposite sense cancel
    (the outer borders and the holes of ``cv2.findContours``); coverage = |winding| clamped to 1.

    Signed-area accumulation (as font rasterisers do): every edge is cut where it crosses a
    pixel column or row; each piece adds its height, split by where it lies in its pixel, to an
    accumulation row whose running sum along x is the covered area. Exact to rounding, so the
    ground truth of an anti-aliased image is the polygon itself.
    """
    ax, ay, bx, by = [], [], [], []
    for poly in polygons_px:
        p = np.asarray(poly, float) + 0.5  # pixel (r, c) is the unit square [c, c + 1] x [r, r + 1]
        if len(p) < 3:
            continue
        if not holes and signed_area(p) < 0:
            p = p[::-1]
        q = np.roll(p, -1, axis=0)
        ax.append(p[:, 0]), ay.append(p[:, 1]), bx.append(q[:, 0]), by.append(q[:, 1])
    acc = np.zeros(height * (width + 1))
    if not ax:
        return np.zeros((height, width), np.float32)
    a = np.stack([np.concatenate(ax), np.concatenate(ay)], 1)
    b = np.stack([np.concatenate(bx), np.concatenate(by)], 1)
    keep = (a[:, 1] != b[:, 1]) & (np.maximum(a[:, 1], b[:, 1]) > 0) & (np.minimum(a[:, 1], b[:, 1]) < height)
    a, b = a[keep], b[keep]
    d = b - a
    E = np.arange(len(a))
    ex, tx = _crossings(np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0]), a[:, 0], d[:, 0], E[d[:, 0] != 0])
    ey, ty = _crossings(np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1]), a[:, 1], d[:, 1], E)
    e = np.concatenate([E, E, ex, ey])
    t = np.concatenate([np.zeros(len(E)), np.ones(len(E)), tx, ty])
    order = np.lexsort((t, e))
    e, t = e[order], t[order]
    same = e[:-1] == e[1:]
    pe, t0, t1 = e[:-1][same], t[:-1][same], t[1:][same]
    p0 = a[pe] + t0[:, None] * d[pe]
    p1 = a[pe] + t1[:, None] * d[pe]
    mid = 0.5 * (p0 + p1)
    col = np.floor(mid[:, 0]).astype(np.int64)
    row = np.floor(mid[:, 1]).astype(np.int64)
    dy = p1[:, 1] - p0[:, 1]
    ok = (row >= 0) & (row < height) & (col < width)
    col, row, dy, xm = col[ok], row[ok], dy[ok], mid[ok, 0] - col[ok]
    left = col < 0  # wholly left of the image: all of its height reaches every pixel of the row
    xm = np.where(left, 0.0, xm)
    col = np.maximum(col, 0)
    base = row * (width + 1) + col
    acc += np.bincount(base, weights=dy * (1.0 - xm), minlength=acc.size)
    acc += np.bincount(base + 1, weights=dy * xm, minlength=acc.size)
    cov = np.cumsum(acc.reshape(height, width + 1), axis=1)[:, :width]
    return np.minimum(np.abs(cov), 1.0).astype(np.float32)
