"""Planar polygons: point-in-polygon, clipping, and exact area coverage on a pixel or cell grid
(the renderer's anti-aliasing and the object map's rasterising share it)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from ..core import jit  # noqa: F401  (numba's cache keyed by all the kernel sources: before any @njit)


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



@njit(cache=True, nogil=True)
def _accumulate(ax, ay, bx, by, acc, width, height):
    """Add the edges a -> b (pixel-corner coordinates: pixel (r, c) is [c, c + 1] x [r, r + 1])
    to the accumulation rows ``acc`` (height * (width + 1)): every edge is walked piece by
    piece between the pixel columns and rows it crosses; a piece adds its height, split by
    where it lies in its pixel, so that the running sum along a row is the covered area."""
    w1 = width + 1
    for e in range(ax.shape[0]):
        x0, y0, x1, y1 = ax[e], ay[e], bx[e], by[e]
        dx, dy = x1 - x0, y1 - y0
        if dy == 0.0 or max(y0, y1) <= 0.0 or min(y0, y1) >= height:
            continue
        inf = 1e300
        if dx > 0:
            tx, dtx = (math.floor(x0) + 1 - x0) / dx, 1.0 / dx
        elif dx < 0:
            tx, dtx = (math.ceil(x0) - 1 - x0) / dx, -1.0 / dx
        else:
            tx, dtx = inf, inf
        if dy > 0:
            ty, dty = (math.floor(y0) + 1 - y0) / dy, 1.0 / dy
        else:
            ty, dty = (math.ceil(y0) - 1 - y0) / dy, -1.0 / dy
        t = 0.0
        while t < 1.0:
            tn = min(tx, ty, 1.0)
            mx = x0 + 0.5 * (t + tn) * dx
            my = y0 + 0.5 * (t + tn) * dy
            row = math.floor(my)
            col = math.floor(mx)
            if 0 <= row < height and col < width:
                hgt = (tn - t) * dy
                base = int(row) * w1
                if col < 0:  # left of the image: all of its height reaches the whole row
                    acc[base] += hgt
                else:
                    xm = mx - col
                    acc[base + int(col)] += hgt * (1.0 - xm)
                    acc[base + int(col) + 1] += hgt * xm
            if tn == tx:
                tx += dtx
            if tn == ty:
                ty += dty
            t = tn


def polygon_coverage(polygons_px: Sequence[np.ndarray], width: int, height: int, holes: bool = False) -> np.ndarray:
    """The exact area fraction (height, width) float32 of each pixel covered by polygons (in
    pixel coordinates: pixel (r, c) is centred at x = c, y = r).

    ``holes`` False: the union of the polygons (each taken counter-clockwise; overlaps clamp to
    1). True: the polygons keep their own orientation, so that outlines of opposite sense cancel
    (the outer borders and the holes of ``cv2.findContours``); coverage = |winding| clamped to 1.

    Signed-area accumulation (as font rasterisers do, :func:`_accumulate`), exact to rounding,
    so the ground truth of an anti-aliased image is the polygon itself.
    """
    acc = np.zeros(height * (width + 1))
    for poly in polygons_px:
        p = np.asarray(poly, float) + 0.5
        if len(p) < 3:
            continue
        if not holes and signed_area(p) < 0:
            p = p[::-1]
        q = np.roll(p, -1, axis=0)
        _accumulate(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), np.ascontiguousarray(q[:, 0]),
                    np.ascontiguousarray(q[:, 1]), acc, width, height)
    cov = np.cumsum(acc.reshape(height, width + 1), axis=1)[:, :width]
    return np.minimum(np.abs(cov), 1.0).astype(np.float32)
