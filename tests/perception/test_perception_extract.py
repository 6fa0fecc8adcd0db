"""Surface extraction (amsipd.perception.extract) on images the tests render, against the
renderer's true boundary: the acceptance of issue 10, every bad frame kind, and the renderer
itself (exact area coverage, so that the ground truth is the polygon)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from amsipd.perception.accuracy import surface_accuracy
from amsipd.perception.calibration import Calibration
from amsipd.perception.extract import ExtractConfig, Status, extract_surface, load_image
from amsipd.perception.geometry import polygon_coverage, signed_area
from amsipd.perception.render import RenderOptions, render_view, true_boundary_px
from helpers.perception_scene import (HARD, OBSTACLE, TILT_DEG, VIEWS, camera, distance_to_outline, options, pose,
                              workpiece_polygon)


def measure(calib, P, polys, opts, config=ExtractConfig()):
    img = render_view(calib, P, polys, options=opts)
    res = extract_surface(img, calib, P, config)
    assert res.ok, res.message
    truth = true_boundary_px(calib, P, polys)
    return res, surface_accuracy(res.polylines_px, res.closed, truth, calib.image_size)


# --------------------------------------------------------------------------- acceptance


@pytest.mark.parametrize("condition", ["all", "noise", "blur", "light", "clean"])
def test_acceptance_accuracy(condition):
    """Mean distance <= 0.5 px, max <= 2 px, coverage >= 98 %, on every view and seed, with a
    slight perspective (6 and 4 deg of tilt) and the conditions together or one at a time."""
    kw = {"all": HARD, "noise": dict(noise_sigma=HARD["noise_sigma"]), "blur": dict(blur_sigma_px=HARD["blur_sigma_px"]),
          "light": dict(light_gradient=HARD["light_gradient"], vignette=HARD["vignette"]), "clean": {}}[condition]
    polys = [workpiece_polygon(), OBSTACLE]
    runs = [(camera(), s) for s in range(3)]
    if condition == "all":  # every view, three noise seeds each, two tilts
        runs = [(camera(tilt), s) for tilt in (TILT_DEG, (-4.0, 7.0)) for s in range(3 * len(VIEWS))]
    for calib, seed in runs:
        res, acc = measure(calib, pose(seed), polys, options(seed, **kw))
        where = f"{condition} view {seed % len(VIEWS)} seed {seed}: {acc}"
        assert acc.samples > 1000, where
        assert acc.mean_px <= 0.5, where
        assert acc.max_px <= 2.0, where
        assert acc.coverage >= 0.98, where


def test_sub_pixel_beats_the_pixel_grid():
    """The refinement does the work: the contour pixels of a plain threshold lie about half a
    pixel off, the refined surface several times nearer."""
    calib = camera()
    P = pose(0)
    polys = [workpiece_polygon()]
    img = render_view(calib, P, polys, options=options(1, **HARD))
    _, acc = measure(calib, P, polys, options(1, **HARD))
    _, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    plain = [c.reshape(-1, 2).astype(float) for c in cs if len(c) > 50]
    w, h = calib.image_size
    plain = [p[(p[:, 0] > 0) & (p[:, 1] > 0) & (p[:, 0] < w - 1) & (p[:, 1] < h - 1)] for p in plain]
    coarse = surface_accuracy(plain, [False] * len(plain), true_boundary_px(calib, P, polys), calib.image_size)
    assert coarse.mean_px > 0.4
    assert acc.mean_px < coarse.mean_px / 3


def test_polylines_in_metres_lie_on_the_workpiece():
    """The metres go through the calibration and the pose: every surface point is within
    1 mm (about a pixel) of the true outline in the work plane."""
    calib = camera()
    P = pose(2)
    poly = workpiece_polygon()
    res, _ = measure(calib, P, [poly], options(2, **HARD))
    pts = np.concatenate(res.polylines_m)
    dist = distance_to_outline(pts, poly)
    assert dist.max() < 1.5e-3, dist.max()
    assert np.median(dist) < 0.2e-3


def test_outline_cut_by_the_border_closes_along_it():
    """An object cut by the image border: the surface is open and ends at the border, the
    outline closes along the image's edge, and its inside is the object's side."""
    calib = camera()
    P = pose(0)
    poly = workpiece_polygon()
    img = render_view(calib, P, [poly], options=options(0, **HARD))
    res = extract_surface(img, calib, P)
    assert res.ok and not any(res.closed)
    w, h = calib.image_size
    for line in res.polylines_px:
        ends = np.concatenate([line[:1], line[-1:]])
        gap = np.minimum.reduce([ends[:, 0] + 0.5, w - 0.5 - ends[:, 0], ends[:, 1] + 0.5, h - 0.5 - ends[:, 1]])
        assert np.all(gap < 3.0), ends
    cov = polygon_coverage(res.outlines_px, w, h, holes=True)
    dark = render_view(calib, P, [poly]) < 130  # the truth: the same view in even light
    assert 0.2 < dark.mean() < 0.8
    assert np.mean((cov > 0.5) == dark) > 0.995


def test_holes_and_a_bright_object():
    """A hole in the object comes out as a second outline of opposite sense; a bright object on
    a dark ground is found with object_dark=False."""
    calib = Calibration(np.diag([0.001, 0.001, 1.0]), (640, 480))  # 1 mm/px, camera plane = image
    outer = np.array([[0.1, 0.1], [0.5, 0.1], [0.5, 0.4], [0.1, 0.4]])
    hole = np.array([[0.2, 0.2], [0.35, 0.22], [0.3, 0.3]])
    for dark in (True, False):
        lv = (60.0, 200.0) if dark else (200.0, 60.0)
        opts = RenderOptions(background=lv[1], object_level=lv[0], noise_sigma=3, blur_sigma_px=1.0)
        img = render_view(calib, None, [outer, hole], [lv[0], lv[1]], opts)
        res = extract_surface(img, calib, None, ExtractConfig(object_dark=dark))
        assert res.ok and len(res.outlines_px) == 2 and all(res.closed)
        areas = sorted(signed_area(o) for o in res.outlines_px)
        assert areas[0] < 0 < areas[1]  # opposite senses
        true_areas = [abs(signed_area(hole)) * 1e6, abs(signed_area(outer)) * 1e6]  # px^2 at 1 mm/px
        assert sorted(abs(a) for a in areas) == pytest.approx(true_areas, rel=0.01)
        truth = np.concatenate([true_boundary_px(calib, None, [outer]), true_boundary_px(calib, None, [hole])])
        acc = surface_accuracy(res.polylines_px, res.closed, truth, calib.image_size)
        assert acc.mean_px < 0.3 and acc.max_px < 2.0 and acc.coverage > 0.98, acc


def test_lens_distortion_is_removed_from_the_points():
    """With intrinsics and distortion the points are undistorted: the same accuracy in the
    work plane as without a lens (the image itself is not resampled)."""
    calib = camera(distortion=[-0.12, 0.03, 0.0005, -0.0003, 0.0])
    assert calib.has_lens
    P = pose(3)
    poly = workpiece_polygon()
    res, acc = measure(calib, P, [poly, OBSTACLE], options(3, noise_sigma=2.0, blur_sigma_px=1.0))
    assert acc.mean_px <= 0.5 and acc.max_px <= 2.0 and acc.coverage >= 0.98, acc
    undist = calib.undistort_pixels(calib.distort_pixels(np.array([[10.0, 20.0], [600.0, 400.0]])))
    assert np.allclose(undist, [[10.0, 20.0], [600.0, 400.0]], atol=1e-3)


# --------------------------------------------------------------------------- bad frames


def _frames(calib):
    w, h = calib.image_size
    return {
        Status.NO_FRAME: None,
        Status.EMPTY: np.zeros((0, 0), np.uint8),
        Status.ALL_BLACK: np.zeros((h, w), np.uint8),
        Status.ALL_WHITE: np.full((h, w, 3), 255, np.uint8),
        Status.WRONG_SIZE: np.full((h // 2, w // 2), 128, np.uint8),
        Status.WRONG_TYPE: np.zeros((h, w), np.float32),
        Status.UNIFORM: np.full((h, w), 128, np.uint8),
    }


def test_each_bad_frame_kind_gives_its_status():
    calib = camera()
    for status, img in _frames(calib).items():
        res = extract_surface(img, calib)
        assert res.status is status, (status, res.status, res.message)
        assert not res.ok and res.message and res.polylines_m == () and res.outlines_m == ()
    for img in ([[1, 2], [3, 4]], np.zeros((480, 640, 2), np.uint8), np.zeros((480, 640), np.uint16)):
        assert extract_surface(img, calib).status is Status.WRONG_TYPE


def test_a_dark_speckled_frame_is_not_all_black():
    """A nearly black frame with an object in it is still read (all black is a dead camera,
    not a dark scene)."""
    calib = camera(tilt_deg=(0, 0))
    img = render_view(calib, pose(0), [workpiece_polygon()], options=RenderOptions(background=45, object_level=12,
                                                                                    noise_sigma=1))
    assert extract_surface(img, calib, pose(0)).ok


def test_uniform_frame_with_a_level_is_all_object_or_free():
    calib = camera()
    cfg = ExtractConfig(uniform_level=130)
    dark = extract_surface(np.full((480, 640), 60, np.uint8), calib, None, cfg)
    bright = extract_surface(np.full((480, 640), 200, np.uint8), calib, None, cfg)
    assert dark.ok and len(dark.outlines_px) == 1 and dark.polylines_px == ()
    assert polygon_coverage(dark.outlines_px, 640, 480).min() == pytest.approx(1.0)
    assert bright.ok and bright.outlines_px == ()


def test_bad_files(tmp_path):
    calib = camera()
    img = render_view(calib, pose(0), [workpiece_polygon()], options=options(0, **HARD))
    good_png, good_jpg = tmp_path / "a.png", tmp_path / "a.jpg"
    cv2.imwrite(str(good_png), img)
    cv2.imwrite(str(good_jpg), img)
    assert load_image(good_png)[1] is Status.OK and load_image(good_jpg)[1] is Status.OK
    cases = {"cut.png": good_png.read_bytes()[:2000], "cut.jpg": good_jpg.read_bytes()[:3000],
             "junk.png": b"not an image at all" * 10, "empty.png": b""}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        image, status, message = load_image(p)
        assert image is None and status in (Status.UNDECODABLE, Status.EMPTY) and name in message, (name, status)
        assert extract_surface(image, calib).status is Status.NO_FRAME
    assert load_image(tmp_path / "missing.png")[1] is Status.UNDECODABLE


# --------------------------------------------------------------------------- the renderer


def test_coverage_is_exact_area():
    """polygon_coverage sums to the polygon's area inside the image and matches a 64x
    supersampled fill, also for polygons reaching past every side of the image."""
    rng = np.random.default_rng(5)
    for _ in range(5):
        pts = rng.uniform(-10, 50, (9, 2)).astype(np.float32)
        poly = cv2.convexHull(pts).reshape(-1, 2).astype(float)
        cov = polygon_coverage([poly], 40, 30)
        S = 64
        canvas = np.zeros((30 * S, 40 * S), np.uint8)
        cv2.fillPoly(canvas, [np.round(((poly + 0.5) * S - 0.5) * 16).astype(np.int32)], 255, shift=4)
        ref = cv2.resize(canvas, (40, 30), interpolation=cv2.INTER_AREA) / 255.0
        assert np.abs(cov - ref).max() < 0.04
        assert abs(cov.sum() - ref.sum()) < 0.02 * max(1.0, ref.sum())
    square = np.array([[2.3, 3.1], [10.7, 3.1], [10.7, 8.45], [2.3, 8.45]])
    assert polygon_coverage([square], 20, 15).sum() == pytest.approx(8.4 * 5.35, abs=1e-4)


def test_render_is_anti_aliased_at_sub_pixel_edges():
    """An edge at u = 300.3 gives the pixel across it the area-weighted grey level."""
    calib = Calibration(np.eye(3), (640, 480))
    img = render_view(calib, None, [np.array([[300.3, -50], [700, -50], [700, 600], [300.3, 600]])],
                      options=RenderOptions(background=200, object_level=60))
    # pixel 300 spans 299.5 .. 300.5: 0.2 of it dark
    assert img[100, 300] == round(200 - 0.2 * 140)
    assert img[100, 299] == 200 and img[100, 301] == 60
