"""``amsipd surface`` and ``amsipd calibrate`` in-process (plus one subprocess for the real exit
code and no traceback), on images the tests render and write."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from amsipd.cli import main
from amsipd.perception.calibration import Calibration, pose_matrix
from amsipd.perception.render import RenderOptions, pinhole_calibration, render_chessboard, render_view
from helpers.perception_scene import HARD, distance_to_outline, options, workpiece_polygon

TRUTH = pinhole_calibration(0.6, (640, 480), tilt_deg=(6.0, -4.0))
POSE = pose_matrix(0.85, 1.25, 0.3)


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def user_error(capsys, *argv):
    rc, out, err = run(capsys, *argv)
    assert rc == 2, (rc, out, err)
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in err, lines
    return lines[0]


@pytest.fixture
def files(tmp_path):
    scene = tmp_path / "scene.png"
    cv2.imwrite(str(scene), render_view(TRUTH, POSE, [workpiece_polygon()], options=options(0, **HARD)))
    board = tmp_path / "board.png"
    cv2.imwrite(str(board), render_chessboard(TRUTH, None, 9, 6, 0.04, (-0.18, -0.12), 0.0,
                                             RenderOptions(background=110, noise_sigma=2.0, blur_sigma_px=0.8)))
    calib = TRUTH.save(tmp_path / "truth.yaml")
    return tmp_path, scene, board, calib


def test_surface_json_is_the_workpiece_in_metres(capsys, files):
    """The polylines are in camera-plane metres: through the pose they lie on the true outline."""
    _, scene, _, calib = files
    rc, out, err = run(capsys, "surface", str(scene), "--calib", str(calib), "--json")
    assert rc == 0, err
    r = json.loads(out)
    assert set(r) == {"polylines", "time_ms"} and r["time_ms"] > 0
    pts = np.concatenate([np.asarray(p, float) for p in r["polylines"]])
    assert len(pts) > 300
    work = pts @ POSE[:2, :2].T + POSE[:2, 2]
    dist = distance_to_outline(work, workpiece_polygon())
    assert dist.max() < 1.5e-3


def test_calibrate_then_surface(capsys, files):
    """A calibration from the chessboard picture, written and read back, gives the same surface
    (to a quarter pixel) as the true calibration, up to the board frame's translation."""
    tmp, scene, board, calib = files
    out_file = tmp / "cam" / "board.yaml"
    rc, out, err = run(capsys, "calibrate", str(board), "--pattern", "chessboard:9x6:0.04", "--out", str(out_file),
                       "--json")
    assert rc == 0, err
    info = json.loads(out)
    assert info["out"] == str(out_file) and info["image_size"] == [640, 480]
    est = Calibration.load(out_file)
    rc, text, _ = run(capsys, "surface", str(scene), "--calib", str(out_file))
    assert rc == 0 and "polyline(s)" in text and "mm/px" in text
    rc, out_est, _ = run(capsys, "surface", str(scene), "--calib", str(out_file), "--json")
    rc, out_true, _ = run(capsys, "surface", str(scene), "--calib", str(calib), "--json")
    a = np.concatenate([np.asarray(p) for p in json.loads(out_est)["polylines"]])
    b = np.concatenate([np.asarray(p) for p in json.loads(out_true)["polylines"]])
    shift = est.pixels_to_plane([[319.5, 239.5]])[0] - TRUTH.pixels_to_plane([[319.5, 239.5]])[0]
    assert a.shape == b.shape and np.abs(a - b - shift).max() < 0.25e-3


def test_cli_errors_are_one_line_exit_2(capsys, files):
    tmp, scene, board, calib = files
    cut = tmp / "cut.png"
    cut.write_bytes(scene.read_bytes()[:1500])
    assert "truncated PNG" in user_error(capsys, "surface", str(cut), "--calib", str(calib))
    assert "cannot read" in user_error(capsys, "surface", str(scene), "--calib", str(tmp / "none.yaml"))
    small = tmp / "small.png"
    cv2.imwrite(str(small), np.full((240, 320), 100, np.uint8))
    assert "320 x 240" in user_error(capsys, "surface", str(small), "--calib", str(calib))
    black = tmp / "black.png"
    cv2.imwrite(str(black), np.zeros((480, 640), np.uint8))
    assert "all black" in user_error(capsys, "surface", str(black), "--calib", str(calib))
    assert "not understood" in user_error(capsys, "calibrate", str(board), "--pattern", "9x6", "--out", str(tmp / "x.yaml"))
    assert "no chessboard" in user_error(capsys, "calibrate", str(scene), "--pattern", "chessboard:9x6:0.04",
                                         "--out", str(tmp / "x.yaml"))
    assert not (tmp / "x.yaml").exists()


def test_real_exit_code_and_no_traceback(files):
    tmp, scene, _, _ = files
    bad = tmp / "bad.yaml"
    bad.write_text("homography: [[1, 0, 0], [0, 1, 0]]\n")
    p = subprocess.run([sys.executable, "-m", "amsipd.cli", "surface", str(scene), "--calib", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == f"{bad}: homography: has shape 2 x 3 (allowed: a 3 x 3 list of finite numbers, invertible)"
