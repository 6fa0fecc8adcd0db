"""How far an extracted surface lies from the true one, in pixels (the extraction's
targets: mean <= 0.5 px, max <= 2 px, coverage of the visible true boundary >= 98 %)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Accuracy:
    """``mean_px``/``max_px`` distance from the extracted surface (its polylines sampled every
    ``spacing`` px, so it is length-weighted) to the true boundary; ``coverage`` the fraction of
    the visible true boundary (farther than ``border_px`` from the image's edge) within
    ``tol_px`` of the extracted surface; ``samples`` extracted samples measured."""

    mean_px: float
    max_px: float
    coverage: float
    samples: int

    def as_dict(self) -> dict:
        return {"mean_px": self.mean_px, "max_px": self.max_px, "coverage": self.coverage,
                "samples": self.samples}


def densify(polylines: Sequence[np.ndarray], closed: Sequence[bool] | None = None, spacing: float = 0.1) -> np.ndarray:
    """Points (N, 2) along polylines, at most ``spacing`` apart (each closed one back to its start)."""
    out = []
    for i, p in enumerate(polylines):
        p = np.asarray(p, float)
        if len(p) == 0:
            continue
        if closed is not None and closed[i] and len(p) > 2:
            p = np.vstack([p, p[:1]])
        if len(p) == 1:
            out.append(p)
            continue
        a, b = p[:-1], p[1:]
        n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(int))
        seg = np.repeat(np.arange(len(a)), n)
        t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
        out.append(a[seg] + t[:, None] * (b[seg] - a[seg]))
        out.append(p[-1:])
    return np.concatenate(out) if out else np.zeros((0, 2))


def surface_accuracy(polylines_px: Sequence[np.ndarray], closed: Sequence[bool], truth_px: np.ndarray,
                     image_size: tuple[int, int], tol_px: float = 1.0, border_px: float = 3.0,
                     spacing: float = 0.1) -> Accuracy:
    """Compare an extracted surface with the true boundary.

    Parameters: ``polylines_px``/``closed`` as in an Extraction; ``truth_px`` (M, 2) samples of
    the true boundary about ``spacing`` apart (:func:`~amsipd.perception.render.true_boundary_px`,
    reaching a little beyond the image); ``image_size`` (width, height); ``tol_px`` the distance
    within which a true sample counts as covered; ``border_px`` true samples nearer the image's
    edge than this are not asked to be covered.
    Returns: :class:`Accuracy` (NaN mean and max when nothing was extracted).
    """
    ext = densify(polylines_px, closed, spacing)
    w, h = image_size
    truth = np.asarray(truth_px, float)
    visible = ((truth[:, 0] >= border_px - 0.5) & (truth[:, 0] <= w - 0.5 - border_px)
               & (truth[:, 1] >= border_px - 0.5) & (truth[:, 1] <= h - 0.5 - border_px))
    if len(ext) == 0 or len(truth) == 0:
        cov = 0.0 if visible.any() else 1.0
        return Accuracy(float("nan"), float("nan"), cov, 0)
    d_ext, _ = cKDTree(truth).query(ext)
    if visible.any():
        d_true, _ = cKDTree(ext).query(truth[visible], distance_upper_bound=tol_px)
        cov = float(np.mean(d_true <= tol_px))
    else:
        cov = 1.0
    return Accuracy(float(d_ext.mean()), float(d_ext.max()), cov, int(len(ext)))
