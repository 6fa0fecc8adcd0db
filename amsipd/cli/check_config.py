"""``amsipd check-config FILE...``: validate daemon, scene and robot files, the numeric core's
path check and the drivers' own checks included."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hal.text import one_line

from ..runtime.exits import Exit
from .common import add_json


def register(sub) -> None:
    c = sub.add_parser("check-config", help="validate robot and scene YAML files")
    c.add_argument("files", nargs="+", metavar="FILE")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..core.checks import path_problems
    from ..core.world import load_world
    from ..schema.check import check_file, is_daemon_file, scene_of

    from ..runtime.service import driver_problems
    from ..schema.daemon import load_daemon_config

    problems = []
    for f in args.files:
        found = check_file(f)
        if not found and (scene := scene_of(f)) is not None:
            found = path_problems(load_world(scene), f)  # what needs the numeric core
        if not found and is_daemon_file(f):
            found = driver_problems(load_daemon_config(Path(f)), Path(f))  # the drivers' own checks
        problems += found
    if args.json:
        print(json.dumps({"ok": not problems, "problems": problems}))
    else:
        for p in problems:
            print(one_line(p), file=sys.stderr)
        if not problems:
            print(f"{len(args.files)} file(s) valid")
    return Exit.CONFIG if problems else Exit.OK
