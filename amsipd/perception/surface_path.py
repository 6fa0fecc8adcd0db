"""The hand path from the camera: r_d(t) is the point at arclength v t along
the extracted surface from the start point, r_d(t*) the same at the preview time.

Each frame's surface (the extraction's polylines in work-plane metres) is stitched onto the
path's arclength at the anchor r_d(s_now): the piece of surface nearest to it, walked in the
path's direction, gets the arclength s_now at the anchor's projection. So the arclength is
carried from frame to frame without drift from the view's motion, and the path reaches as far
ahead as the camera sees. The scene file's polyline is not used here: it stays the ground truth
for the figures and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..core.model import HandPath
from ..core.pathgeom import corner_indices, polyline_at


@dataclass(frozen=True)
class SurfacePathConfig:
    """``start_m`` the path's start point on the surface (m); ``direction`` the way the hand
    sets off from it; ``speed_m_s`` the path speed v; ``length_m`` the path's whole length;
    ``behind_m`` how much surface behind the anchor is kept; ``simplify_m`` the Douglas-Peucker
    tolerance of the kept surface (its corners stay vertices); ``max_jump_m`` a surface whose
    nearest point is further than this from the anchor is not the one the hand is on;
    ``sharpen`` restores the corners that the image's blur rounds (:func:`sharpen_corners`)."""

    start_m: tuple[float, float]
    direction: tuple[float, float]
    speed_m_s: float
    length_m: float
    behind_m: float = 0.05
    simplify_m: float = 0.0003
    max_jump_m: float = 0.01
    sharpen: bool = True


def _project(poly: np.ndarray, p: np.ndarray) -> tuple[int, float, float]:
    """(segment k, fraction t, distance) of the point of ``poly`` (V, 2) nearest to ``p``."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    ll = np.maximum(np.sum(d * d, axis=1), 1e-18)
    t = np.clip(np.sum((p - a) * d, axis=1) / ll, 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * d - p, axis=1)
    k = int(np.argmin(dist))
    return k, float(t[k]), float(dist[k])


class SurfacePath:
    """The newest hand path (:attr:`path`, a :class:`HandPath` covering the surface seen
    around and ahead of the anchor; None before the first frame that shows the start point);
    :attr:`version` counts the updates."""

    def __init__(self, cfg: SurfacePathConfig):
        self.cfg = cfg
        self.path: HandPath | None = None
        self.version = 0
        self.misses = 0  # frames whose surface did not pass near the anchor

    def anchor(self, s_now_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(point, unit tangent) of the path at arclength ``s_now_m`` (the start at first)."""
        if self.path is None:
            d = np.asarray(self.cfg.direction, float)
            return np.asarray(self.cfg.start_m, float), d / np.linalg.norm(d)
        p = self.path.at_arclength(s_now_m)
        q = self.path.at_arclength(s_now_m + 1e-3)
        if np.linalg.norm(q - p) < 1e-6:  # at the end of what was seen: the last segment
            q, p = self.path.vertices_m[-1], self.path.vertices_m[-2]
        return self.path.at_arclength(s_now_m), (q - p) / np.linalg.norm(q - p)

    def update(self, polylines_m, closed, s_now_m: float) -> bool:
        """Stitch one frame's surface (polylines (k, 2) m, ``closed`` flags) at the hand's path
        arclength ``s_now_m`` (m). Returns whether the path was updated."""
        cfg = self.cfg
        s_now_m = min(max(s_now_m, 0.0), cfg.length_m)  # the path ends where it ends
        p, tangent = self.anchor(s_now_m)
        best = None
        for poly, is_closed in zip(polylines_m, closed):
            poly = np.asarray(poly, float)
            if is_closed:
                poly = np.vstack([poly, poly[:1]])
            if len(poly) < 2:
                continue
            k, t, dist = _project(poly, p)
            if best is None or dist < best[3]:
                best = (poly, k, t, dist, is_closed)
        if best is None or best[3] > cfg.max_jump_m:
            self.misses += 1
            return False
        poly, k, t, _, is_closed = best
        if np.dot(poly[k + 1] - poly[k], tangent) < 0:  # walk the way the path goes
            poly = poly[::-1]
            k, t = len(poly) - 2 - k, 1.0 - t
        if is_closed:  # unroll the loop so that the walk starts at the anchor's segment
            poly = np.vstack([poly[k:-1], poly[:k + 1]])
            k = 0
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s_abs = s_now_m + cum - (cum[k] + t * seg[k])
        pts = _cut(poly, s_abs, s_now_m - cfg.behind_m, cfg.length_m)
        if len(pts) < 2:
            self.misses += 1
            return False
        if cfg.sharpen:
            pts = sharpen_corners(pts)
        pts = _simplified(pts, cfg.simplify_m)
        # arclengths along the kept polyline, with the anchor's projection at s_now exactly (so
        # the next frame's anchor is where this one's was: no drift from the simplification)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        k, t, _ = _project(pts, p)
        s_abs = s_now_m + cum - (cum[k] + t * seg[k])
        self.path = HandPath(pts, s_abs, cfg.speed_m_s, cfg.length_m / cfg.speed_m_s)
        self.version += 1
        return True


def _cut(poly: np.ndarray, s_abs: np.ndarray, lo_m: float, hi_m: float) -> np.ndarray:
    """The piece of polyline ``poly`` (V, 2) between arclengths ``lo_m`` and ``hi_m`` (its
    vertices' arclengths ``s_abs``, increasing), with the cut points interpolated."""
    lo, hi = max(lo_m, s_abs[0]), min(hi_m, s_abs[-1])
    if hi <= lo:
        return poly[:0]
    inner = poly[(s_abs > lo) & (s_abs < hi)]
    ends = np.stack([np.interp([lo, hi], s_abs, poly[:, 0]), np.interp([lo, hi], s_abs, poly[:, 1])], axis=1)
    return np.vstack([ends[:1], inner, ends[1:]])


def _simplified(pts: np.ndarray, eps_m: float) -> np.ndarray:
    """The polyline's Douglas-Peucker vertices (corners kept), first and last included."""
    if eps_m <= 0 or len(pts) < 3:
        return pts
    out = cv2.approxPolyDP(pts.astype(np.float32).reshape(-1, 1, 2), eps_m, False).reshape(-1, 2)
    # approxPolyDP keeps points of the input: take them back in double precision
    kept = np.unique(np.argmin(np.linalg.norm(pts[None] - out[:, None], axis=2), axis=1))
    return pts[np.union1d(kept, [0, len(pts) - 1])]


def _line_fit(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(centroid, unit direction, rms residual m) of the total-least-squares line."""
    c = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - c, full_matrices=False)
    return c, vt[0], float(sv[-1] / np.sqrt(len(pts)))


def sharpen_corners(pts: np.ndarray, gap_m: float = 0.008, fit_m: float = 0.025,
                    max_shift_m: float = 0.005, max_rms_m: float = 0.0008) -> np.ndarray:
    """The polyline ``pts`` (V, 2) m with each corner (:func:`corner_indices`) that the image's
    blur has rounded replaced by the intersection of the straight sides around it.

    Each side is a total-least-squares line through the polyline sampled every millimetre from
    ``gap_m`` to ``gap_m + fit_m`` away from the corner (less where the next corner is nearer);
    the points within ``gap_m`` of the corner give way to the intersection. A corner is left as
    it is unless both sides are straight (rms residual <= ``max_rms_m``) and the intersection is
    within ``max_shift_m`` of the corner vertex: a surface that is really round stays round, and
    no point moves further than that."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    idx = corner_indices(pts, cum)
    if idx.size == 0:
        return pts
    sc = cum[idx]
    bounds = np.concatenate([[cum[0]], (sc[1:] + sc[:-1]) / 2, [cum[-1]]])
    corners: list[tuple[float, np.ndarray]] = []
    for k, (i, s_c) in enumerate(zip(idx, sc)):
        lo, hi = max(s_c - gap_m - fit_m, bounds[k]), min(s_c + gap_m + fit_m, bounds[k + 1])
        if s_c - gap_m - lo < 0.008 or hi - s_c - gap_m < 0.008:
            continue  # too little straight side to fit
        c1, d1, r1 = _line_fit(polyline_at(pts, cum, np.arange(lo, s_c - gap_m, 0.001)))
        c2, d2, r2 = _line_fit(polyline_at(pts, cum, np.arange(s_c + gap_m, hi, 0.001)))
        det = d1[0] * (-d2[1]) - d1[1] * (-d2[0])
        if max(r1, r2) > max_rms_m or abs(det) < 1e-3:
            continue
        a = ((c2 - c1)[0] * (-d2[1]) - (c2 - c1)[1] * (-d2[0])) / det
        x = c1 + a * d1
        if np.linalg.norm(x - pts[i]) <= max_shift_m:
            corners.append((s_c, x))
    if not corners:
        return pts
    keep = np.ones(len(pts), bool)
    out_s, out_p = [], []
    for s_c, x in corners:
        keep &= np.abs(cum - s_c) >= gap_m
        out_s.append(s_c)
        out_p.append(x)
    s_all = np.concatenate([cum[keep], out_s])
    p_all = np.vstack([pts[keep], out_p])
    return p_all[np.argsort(s_all, kind="stable")]
