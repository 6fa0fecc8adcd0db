"""The bodies of ``amsipd surface`` and ``amsipd calibrate`` (``amsipd/cli/surface.py`` and
``amsipd/cli/calibrate.py`` wire their parsers). A user error raises ConfigError with one
line, ``WHAT: field: what is wrong (allowed: ...)``, which the CLI prints and exits 2 on."""

from __future__ import annotations

import json
import re

import numpy as np

from hal.image_size import MAX_FILE_BYTES, MAX_PIXELS, SIZED, ImageRefused, check_image_file

from ..errors import ConfigError
from .calibration import Calibration, calibrate_chessboard
from .extract import extract_surface, load_image, warm_up

PATTERN = "chessboard:COLSxROWS:SQUARE_M, e.g. chessboard:9x6:0.025 (inner corners, square side in m)"


IMAGES = (f"a complete image file of at most {MAX_PIXELS / 1e6:g} megapixels and {MAX_FILE_BYTES >> 20} "
          f"MiB: {SIZED}")


def _image(path: str) -> np.ndarray:
    """The image file as grey, its size read from its header first (hal.image_size): a file
    whose header claims more than MAX_PIXELS, or longer than MAX_FILE_BYTES, or of a format
    not sized before decoding, is refused without being decoded."""
    try:
        check_image_file(path)
    except ImageRefused as e:
        why = str(e) if "(allowed:" in str(e) else f"{e} (allowed: {IMAGES})"
        raise ConfigError([f"{path}: image: {why}"]) from None
    except OSError:
        pass  # load_image says what
    img, status, message = load_image(path)
    if img is None:
        raise ConfigError([f"{path}: image: {message.removeprefix(f'{path}: ')} ({status.value}; "
                           f"allowed: {IMAGES})"])
    return img


def surface(args) -> int:
    """``amsipd surface IMAGE --calib FILE [--json]``: the object's surface in the image, in
    camera-plane metres, by :func:`~amsipd.perception.extract.extract_surface` (the daemon's
    code). Prints ``{"polylines": [[[x, y], ...], ...], "time_ms": ...}`` with --json, else a
    line per polyline. Returns 0. Raises: ConfigError for a bad calibration file, an unreadable
    image or a frame the extraction rejects."""
    calib = Calibration.load(args.calib)
    img = _image(args.image)
    warm_up()  # time_ms is then what a frame costs in the running daemon
    res = extract_surface(img, calib)
    if not res.ok:
        raise ConfigError([f"{args.image}: image: {res.message} ({res.status.value})"])
    if args.json:
        print(json.dumps({"polylines": [np.round(p, 6).tolist() for p in res.polylines_m],
                          "time_ms": round(res.time_ms, 3)}))
        return 0
    print(f"{args.image}: {len(res.polylines_m)} polyline(s), {res.points} points, {res.time_ms:.2f} ms "
          f"({calib.metres_per_pixel() * 1e3:.3f} mm/px)")
    for i, (p, closed) in enumerate(zip(res.polylines_m, res.closed)):
        length = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
        print(f"  {i}: {len(p)} points, {length:.4f} m, {'closed' if closed else 'open'}, "
              f"from ({p[0, 0]:.4f}, {p[0, 1]:.4f}) to ({p[-1, 0]:.4f}, {p[-1, 1]:.4f}) m")
    return 0


def parse_pattern(text: str) -> tuple[int, int, float]:
    """``chessboard:COLSxROWS:SQUARE_M`` -> (cols, rows, square_m). Raises: ConfigError."""
    m = re.fullmatch(r"chessboard:(\d+)[xX](\d+):([0-9.eE+-]+)", text.strip())
    try:
        cols, rows, square = int(m.group(1)), int(m.group(2)), float(m.group(3))
    except (AttributeError, ValueError):
        raise ConfigError([f"--pattern {text}: pattern: not understood (allowed: {PATTERN})"]) from None
    if cols < 2 or rows < 2 or cols == rows or not square > 0:
        raise ConfigError([f"--pattern {text}: pattern: {cols} x {rows} corners of {square} m (allowed: two "
                           f"different counts >= 2 and a side > 0; {PATTERN})"])
    return cols, rows, square


def calibrate(args) -> int:
    """``amsipd calibrate IMAGE --pattern chessboard:COLSxROWS:SQUARE_M --out FILE``: the
    homography from a picture of a chessboard lying on the work plane, written as a calibration
    YAML file. Returns 0. Raises: ConfigError for a bad pattern, an unreadable image or no board
    found."""
    cols, rows, square = parse_pattern(args.pattern)
    img = _image(args.image)
    calib = calibrate_chessboard(img, cols, rows, square, origin=args.origin, source=args.image)
    path = calib.save(args.out)
    if args.json:
        print(json.dumps({"out": str(path), "image_size": list(calib.image_size),
                          "homography": np.asarray(calib.homography).tolist(),
                          "m_per_px": calib.metres_per_pixel()}))
    else:
        print(f"{path}: {cols} x {rows} corners of {square} m, {calib.image_size[0]} x {calib.image_size[1]} px, "
              f"{calib.metres_per_pixel() * 1e3:.4f} mm/px at the image centre")
    return 0
