"""Synthetic camera images with known ground truth: the simulated camera and the tests.

The scene is a set of polygons in work-plane metres (the object, obstacles; a chessboard's
squares) seen from a camera pose (3 x 3, camera plane -> work plane) through a
:class:`~amsipd.perception.calibration.Calibration`. Rendering is anti-aliased by exact area
coverage (:func:`polygon_coverage`): a pixel's grey level mixes the levels it sees by the area
each covers, so the true boundary is the polygon itself to rounding. Then: uneven light (a gain field),
blur, a lens (when the calibration has one), noise, rounding to uint8.

:func:`true_boundary_px` gives the visible boundary of the polygons' union in pixels, for
measuring the accuracy of the extraction; :func:`pinhole_calibration` the exact calibration of
a simulated camera, with an optional slight perspective (a tilt).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .calibration import Calibration, apply_homography
from .geometry import clip_polygon, clip_segments, points_in_polygon, polygon_coverage

@dataclass(frozen=True)
class RenderOptions:
    """How an image is rendered.

    ``background`` grey level of free space, ``object_level`` of the polygons (0-255; a
    polygon's own level may be given to :func:`render_view`); ``noise_sigma`` Gaussian noise
    (grey levels); ``blur_sigma_px`` Gaussian blur (px, 0: none); ``light_gradient`` the relative
    change of the light's gain across the image width along ``light_angle_deg`` (0.5: 0.75 to
    1.25); ``vignette`` the relative loss of gain at the image corners; ``seed`` of the
    noise.
    """

    background: float = 200.0
    object_level: float = 60.0
    noise_sigma: float = 0.0
    blur_sigma_px: float = 0.0
    light_gradient: float = 0.0
    light_angle_deg: float = 30.0
    vignette: float = 0.0
    seed: int | None = 0


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def pinhole_calibration(view_w_m: float = 0.6, image_size: tuple[int, int] = (640, 480),
                        tilt_deg: tuple[float, float] = (0.0, 0.0), height_m: float = 0.5,
                        distortion: Sequence[float] | None = None) -> Calibration:
    """The exact calibration of a simulated pinhole camera looking at the plane.

    Parameters: ``view_w_m`` the width of the plane the image spans without tilt (m);
    ``image_size`` (width, height) px; ``tilt_deg`` rotations of the camera about its x and y
    axes (deg; a slight perspective); ``height_m`` the distance from the camera to the plane
    along the optical axis (m), which sets how strong a tilt's perspective is; ``distortion``
    k1 k2 p1 p2 [k3] (then the intrinsics are kept as well).
    The optical axis meets the plane at the camera-plane origin, the image centre; image up is
    camera-plane +y.
    Returns: a :class:`Calibration`.
    """
    w, h = image_size
    f = w * height_m / view_w_m
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    R_wc = _rot_x(math.radians(tilt_deg[0])) @ _rot_y(math.radians(tilt_deg[1])) @ np.diag([1.0, -1.0, -1.0])
    C = -height_m * (R_wc @ np.array([0, 0, 1.0]))  # on the optical axis through the origin
    R = R_wc.T
    t = -R @ C
    H_plane_to_px = K @ np.column_stack([R[:, 0], R[:, 1], t])
    H = np.linalg.inv(H_plane_to_px)
    if distortion is None:
        return Calibration(H, (w, h))
    return Calibration(H, (w, h), K, np.asarray(distortion, float))


def view_region_m(calib: Calibration, pose, margin_px: float) -> np.ndarray:
    """A convex work-plane polygon holding what the image sees, widened by margin_px."""
    w, h = calib.image_size
    n = 16 if calib.has_lens else 1
    border = calib.border_px(n)
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    border = c + (border - c) * (1 + 2 * margin_px / np.array([w, h]))
    pts = calib.pixels_to_work(border, pose).astype(np.float32)
    return cv2.convexHull(pts).reshape(-1, 2).astype(float)


# --------------------------------------------------------------------------- images


def _gain(w: int, h: int, o: RenderOptions) -> np.ndarray | None:
    if not (o.light_gradient or o.vignette):
        return None
    u = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / (w / 2)
    v = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / (w / 2)
    a = math.radians(o.light_angle_deg)
    g = 1.0 + 0.5 * o.light_gradient * (u[None, :] * math.cos(a) + v[:, None] * math.sin(a))
    r2 = (u[None, :] ** 2 + v[:, None] ** 2) / (1 + (h / w) ** 2)
    return (g * (1.0 - o.vignette * r2)).astype(np.float32)


def render_view(calib: Calibration, pose, polygons_m: Sequence[np.ndarray], levels: Sequence[float] | None = None,
                options: RenderOptions = RenderOptions()) -> np.ndarray:
    """The grey image (H, W) uint8 the camera sees from ``pose`` (3, 3; None: identity).

    ``polygons_m`` work-plane polygons (k, 2) m painted in order over the background (so a later
    one covers an earlier one); ``levels`` their grey levels (default ``options.object_level``).
    """
    o = options
    w, h = calib.image_size
    levels = [o.object_level] * len(polygons_m) if levels is None else list(levels)
    if calib.has_lens:  # render the ideal (undistorted) view over the region the lens maps in
        ideal = calib.undistort_pixels(calib.border_px(32))
        x0, y0 = np.floor(ideal.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(ideal.max(axis=0)).astype(int) + 2
    else:
        x0, y0, x1, y1 = 0, 0, w, h
    cw, ch = int(x1 - x0), int(y1 - y0)
    region = view_region_m(calib, pose, margin_px=8.0 + (max(cw - w, ch - h) if calib.has_lens else 0))
    H_w2p = np.linalg.inv(calib.homography if pose is None else np.asarray(pose, float) @ calib.homography)
    img = np.full((ch, cw), o.background, np.float32)
    # painter's order: consecutive polygons of one level are one union, composited over the rest
    k = 0
    while k < len(polygons_m):
        j = k
        while j + 1 < len(polygons_m) and levels[j + 1] == levels[k]:
            j += 1
        parts = [clip_polygon(np.asarray(poly, float), region) for poly in polygons_m[k:j + 1]]
        parts = [apply_homography(H_w2p, q) - [x0, y0] for q in parts if len(q) >= 3]
        if parts:
            cover = polygon_coverage(parts, cw, ch)
            img += cover * (np.float32(levels[k]) - img)
        k = j + 1
    if calib.has_lens:
        grid = np.stack(np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float)), -1)
        src = calib.undistort_pixels(grid.reshape(-1, 2)).reshape(h, w, 2) - [x0, y0]
        img = cv2.remap(img, src[..., 0].astype(np.float32), src[..., 1].astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    gain = _gain(w, h, o)
    if gain is not None:
        img = img * gain
    if o.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), o.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if o.noise_sigma > 0:
        rng = np.random.default_rng(o.seed)
        img = img + rng.normal(0.0, o.noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def true_boundary_px(calib: Calibration, pose, polygons_m: Sequence[np.ndarray], spacing_px: float = 0.1,
                     margin_px: float = 4.0) -> np.ndarray:
    """Samples (N, 2) px of the visible boundary of the union of ``polygons_m`` (work-plane m),
    about ``spacing_px`` apart, within ``margin_px`` of the image (outside it too, so that a
    distance measured near the image border finds its true edge)."""
    region = view_region_m(calib, pose, margin_px)
    step_m = spacing_px * calib.metres_per_pixel() * 0.8
    out = []
    polys = [np.asarray(p, float) for p in polygons_m]
    for k, poly in enumerate(polys):
        a, b = poly, np.roll(poly, -1, axis=0)
        t0, t1 = clip_segments(a, b, region)
        for i in np.nonzero(t1 > t0)[0]:
            L = np.linalg.norm(b[i] - a[i]) * (t1[i] - t0[i])
            t = np.linspace(t0[i], t1[i], max(2, int(math.ceil(L / step_m)) + 1))
            pts = a[i] + t[:, None] * (b[i] - a[i])
            keep = np.ones(len(pts), bool)
            for j, other in enumerate(polys):
                if j != k:
                    keep &= ~points_in_polygon(pts, other)
            out.append(pts[keep])
    if not out:
        return np.zeros((0, 2))
    pts = np.concatenate(out)
    return calib.work_to_pixels(pts, pose)


def chessboard_polygons(cols: int, rows: int, square_m: float, origin_m=(0.0, 0.0), angle_rad: float = 0.0):
    """A chessboard of cols x rows inner corners on white paper with a margin of one square, in
    work-plane metres: (polygons, levels) for :func:`render_view`. Inner corner (i, j) lies at
    origin + R(angle) (i, j) square_m."""
    c, s_ = math.cos(angle_rad), math.sin(angle_rad)
    R = np.array([[c, -s_], [s_, c]])
    o = np.asarray(origin_m, float)

    def place(x0, y0, x1, y1):
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) * square_m @ R.T + o

    polys = [place(-2, -2, cols + 1, rows + 1)]
    levels = [235.0]
    for j in range(-1, rows):
        for i in range(-1, cols):
            if (i + j) % 2 == 0:
                polys.append(place(i, j, i + 1, j + 1))
                levels.append(25.0)
    return polys, levels


def render_chessboard(calib: Calibration, pose, cols: int, rows: int, square_m: float, origin_m=(0.0, 0.0),
                      angle_rad: float = 0.0, options: RenderOptions = RenderOptions(background=110.0)) -> np.ndarray:
    """The image (H, W) uint8 of a chessboard lying on the work plane (:func:`chessboard_polygons`)."""
    polys, levels = chessboard_polygons(cols, rows, square_m, origin_m, angle_rad)
    return render_view(calib, pose, polys, levels, options)
