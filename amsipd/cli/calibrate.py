"""``amsipd calibrate IMAGE --pattern ... --out FILE``: a camera calibration from a picture of a
chessboard on the work plane (the body: :func:`amsipd.perception.commands.calibrate`)."""

from __future__ import annotations

from ..runtime.exits import Exit
from .common import add_json


def register(sub) -> None:
    c = sub.add_parser("calibrate", help="camera calibration from a picture of a chessboard on the work plane")
    c.add_argument("image", metavar="IMAGE")
    c.add_argument("--pattern", required=True, metavar="chessboard:COLSxROWS:SQUARE_M",
                   help="inner corners and square side (m), e.g. chessboard:9x6:0.025")
    c.add_argument("--out", required=True, metavar="FILE", help="calibration YAML to write")
    c.add_argument("--origin", choices=["image_centre", "board"], default="image_centre",
                   help="camera-plane origin: under the image centre (default) or at the board's corner")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..perception.commands import calibrate

    return Exit(calibrate(args))
