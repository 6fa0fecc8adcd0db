"""Camera calibration (amsipd.perception.calibration): the chessboard on rendered pictures under
perspective, the YAML files and their error lines, the lens model and the frame conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from amsipd.errors import ConfigError
from amsipd.perception.calibration import Calibration, apply_homography, calibrate_chessboard, pose_matrix
from amsipd.perception.render import RenderOptions, pinhole_calibration, render_chessboard

GRID = np.stack(np.meshgrid(np.linspace(40, 600, 15), np.linspace(40, 440, 11)), -1).reshape(-1, 2)
BOARD = dict(cols=9, rows=6, square_m=0.04)


@pytest.mark.parametrize("tilt,angle,origin_m", [((8.0, -5.0), 0.0, (-0.18, -0.12)), ((-6.0, 7.0), 0.35, (-0.12, -0.17)),
                                                   ((10.0, 3.0), -0.25, (-0.20, -0.05))])
def test_chessboard_under_perspective(tilt, angle, origin_m):
    """The recovered homography maps every pixel of the image to within 0.25 mm (a quarter
    pixel) of where the true camera sees it, in the board's frame."""
    truth = pinhole_calibration(0.6, (640, 480), tilt_deg=tilt)
    img = render_chessboard(truth, None, BOARD["cols"], BOARD["rows"], BOARD["square_m"], origin_m, angle,
                            RenderOptions(background=110, noise_sigma=3.0, blur_sigma_px=0.8, light_gradient=0.3))
    est = calibrate_chessboard(img, BOARD["cols"], BOARD["rows"], BOARD["square_m"], origin="board")
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    expected = (truth.pixels_to_plane(GRID) - origin_m) @ R  # camera plane -> the board's frame
    err = np.linalg.norm(est.pixels_to_plane(GRID) - expected, axis=1)
    assert err.max() < 0.25e-3, err.max()
    assert est.metres_per_pixel() == pytest.approx(truth.metres_per_pixel(), rel=2e-3)
    # the default origin: under the image centre, the same axes
    centred = calibrate_chessboard(img, BOARD["cols"], BOARD["rows"], BOARD["square_m"])
    assert np.allclose(centred.pixels_to_plane([[319.5, 239.5]]), 0.0, atol=1e-9)
    d = centred.pixels_to_plane(GRID) - est.pixels_to_plane(GRID)
    assert np.allclose(d, d[0], atol=1e-9)  # a translation only


def test_board_axes_turn_to_the_image():
    """A board lying at 90 deg: the axes are turned so that x is right and y up on the screen."""
    truth = pinhole_calibration(0.6, (640, 480), tilt_deg=(4.0, 4.0))
    img = render_chessboard(truth, None, 9, 6, 0.035, (0.12, -0.16), math.pi / 2 + 0.1)
    est = calibrate_chessboard(img, 9, 6, 0.035)
    c = np.array([319.5, 239.5])
    dx = est.pixels_to_plane([c + [20, 0]])[0] - est.pixels_to_plane([c])[0]
    dy = est.pixels_to_plane([c + [0, -20]])[0] - est.pixels_to_plane([c])[0]
    assert dx[0] > 0.9 * np.linalg.norm(dx) and dy[1] > 0.9 * np.linalg.norm(dy)


def test_no_board_is_a_clear_error():
    truth = pinhole_calibration(0.6)
    img = render_chessboard(truth, None, 9, 6, 0.04, (-0.18, -0.12))
    with pytest.raises(ConfigError, match="no chessboard of 7 x 5 inner corners found"):
        calibrate_chessboard(img, 7, 5, 0.04, source="pic.png")
    with pytest.raises(ConfigError, match="no chessboard"):
        calibrate_chessboard(np.full((480, 640), 128, np.uint8), 9, 6, 0.04)
    with pytest.raises(ConfigError, match="allowed: two different integers"):
        calibrate_chessboard(img, 6, 6, 0.04)
    with pytest.raises(ConfigError, match="uint8 image"):
        calibrate_chessboard(np.zeros((480, 640), np.float32), 9, 6, 0.04)


def test_yaml_round_trip(tmp_path):
    cal = pinhole_calibration(0.5, (800, 600), tilt_deg=(3.0, -2.0), distortion=[-0.1, 0.02, 0.001, 0.0, 0.005])
    path = cal.save(tmp_path / "sub" / "cam.yaml")
    back = Calibration.load(path)
    assert back.image_size == (800, 600)
    assert np.allclose(back.homography, cal.homography, rtol=1e-12, atol=0)
    assert np.allclose(back.intrinsics, cal.intrinsics) and np.allclose(back.distortion, cal.distortion)
    assert np.allclose(back.pixels_to_plane(GRID), cal.pixels_to_plane(GRID), atol=1e-12)


@pytest.mark.parametrize("text,field,what", [
    ("homography: [[1, 0, 0], [0, 1, 0]]\n", "homography", "has shape 2 x 3"),
    ("homography: [[1, 0, 0], [0, 1, 0], [1, 0, 0]]\n", "homography", "is singular"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, x]]\n", "homography", "not numbers"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, .inf]]\n", "homography", "not finite"),
    ("image_size: [640, 480]\n", "homography", "missing"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nimage_size: [640]\n", "image_size", "[640]"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nimage_size: [640.5, 480]\n", "image_size", "640.5"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\ndistortion: [0.1, 0, 0, 0]\n", "distortion", "without intrinsics"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nintrinsics: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n"
     "distortion: [0.1, 0, 0]\n", "distortion", "has 3 numbers"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nintrinsics: [[-5, 0, 320], [0, 500, 240], [0, 0, 1]]\n",
     "intrinsics", "fx, fy must be > 0"),
    ("homography: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nlens: fisheye\n", "lens", "unknown field"),
    ("- 1\n- 2\n", "<document>", "top level is list"),
    ("homography: [[1, 0\n", "<document>", "bad YAML"),
])
def test_yaml_errors_name_file_field_and_allowed(tmp_path, text, field, what):
    p = tmp_path / "cam.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        Calibration.load(p)
    lines = e.value.problems
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{p}: {field}: ") and what in lines[0] and "(allowed: " in lines[0], lines[0]


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        Calibration.load(tmp_path / "nope.yaml")


def test_pose_and_footprint():
    """work = pose @ homography @ pixel; the footprint is the image's outer edge through both."""
    cal = pinhole_calibration(0.6, (640, 480))
    P = pose_matrix(1.0, 2.0, math.pi / 2)
    centre = cal.pixels_to_work([[319.5, 239.5]], P)[0]
    assert np.allclose(centre, [1.0, 2.0], atol=1e-9)
    right = cal.pixels_to_work([[639.5, 239.5]], P)[0] - centre  # image right = camera +x = work +y
    assert np.allclose(right, [0.0, 0.3], atol=1e-9)
    fp = cal.footprint_m(P)
    assert fp.shape == (4, 2)
    assert np.allclose(np.sort(fp[:, 0]), [0.775, 0.775, 1.225, 1.225]) and np.allclose(np.sort(fp[:, 1]), [1.7, 1.7, 2.3, 2.3])
    assert np.allclose(cal.work_to_pixels(cal.pixels_to_work(GRID, P), P), GRID, atol=1e-9)
    assert np.allclose(apply_homography(np.linalg.inv(cal.homography), cal.pixels_to_plane(GRID)), GRID, atol=1e-9)
