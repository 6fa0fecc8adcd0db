"""``amsipd surface IMAGE --calib FILE``: the object's surface in a camera image, sub-pixel, in
metres (the body: :func:`amsipd.perception.commands.surface`)."""

from __future__ import annotations

from ..runtime.exits import Exit
from .common import add_json


def register(sub) -> None:
    c = sub.add_parser("surface", help="the object's surface in a camera image, in metres (sub-pixel)")
    c.add_argument("image", metavar="IMAGE")
    c.add_argument("--calib", required=True, metavar="FILE", help="calibration YAML (amsipd calibrate)")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..perception.commands import surface

    return Exit(surface(args))
