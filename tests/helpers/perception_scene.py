"""Shared pieces of the perception tests: the paper's planar workpiece seen by a simulated
camera (0.6 m wide views, 640 x 480) from poses along the hand path, and the conditions of the
acceptance (noise, blur, uneven light, a slight perspective)."""

from __future__ import annotations

import functools

import numpy as np

from amsipd.core.world import load_world
from amsipd.perception.calibration import pose_matrix
from amsipd.perception.render import RenderOptions, pinhole_calibration

# views that hold the block's corners, its sides and the underside, turned so that edges are
# slanted on the pixel grid: (x_m, y_m, theta_rad)
VIEWS = [(0.85, 1.25, 0.3), (1.2, 0.8, -0.2), (1.6, 1.3, 0.5), (0.9, 0.7, 0.1), (1.45, 1.45, -0.4), (0.4, 1.35, 0.8)]
# a small obstacle with acute and obtuse corners, in the free space under the block
OBSTACLE = np.array([[1.15, 0.52], [1.34, 0.47], [1.29, 0.62]])
HARD = dict(noise_sigma=4.0, blur_sigma_px=1.2, light_gradient=0.6, vignette=0.3)
TILT_DEG = (6.0, 4.0)


@functools.lru_cache(maxsize=1)
def workpiece_polygon() -> np.ndarray:
    """The scene file's object polygon (m)."""
    return np.asarray(load_world("paper-planar4").scene.polygon_m, float)


def camera(tilt_deg=TILT_DEG, **kw):
    return pinhole_calibration(0.6, (640, 480), tilt_deg=tilt_deg, **kw)


def pose(i: int) -> np.ndarray:
    return pose_matrix(*VIEWS[i % len(VIEWS)])


def options(seed: int, **kw) -> RenderOptions:
    return RenderOptions(seed=seed, **kw)


def distance_to_outline(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance (N,) from points (N, 2) to the nearest side of a closed polygon (P, 2)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    d = b - a
    t = np.clip(np.einsum("nkj,kj->nk", pts[:, None] - a[None], d) / np.sum(d * d, axis=1), 0, 1)
    return np.linalg.norm(pts[:, None] - (a[None] + t[..., None] * d[None]), axis=2).min(axis=1)
