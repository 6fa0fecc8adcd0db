"""``amsipd simulate --scene NAME --out DIR``: a whole scene offline in simulated time (33 Hz),
with its log, summary and figures."""

from __future__ import annotations

import json
import sys

from ..runtime.exits import Exit
from .common import add_json, count, print_table, writable_dir


def register(sub) -> None:
    c = sub.add_parser("simulate", help="run a whole scene offline in simulated time (33 Hz)")
    c.add_argument("--scene", required=True, help="scene name (config/scenes/NAME.yaml) or path")
    c.add_argument("--out", required=True, help="output folder: log.csv, summary.json, figures")
    c.add_argument("--optimizer", choices=["ga", "scan"], default="ga",
                   help="ga: the 1-step GA (default); scan: global exploration every frame")
    c.add_argument("--scan-every", type=count(0), default=0, metavar="K",
                   help="global exploration every K-th frame as the reference S_max (0: never)")
    c.add_argument("--seed", type=count(0, 2**32 - 1), default=0)
    c.add_argument("--no-safety", action="store_true",
                   help="the paper's law as written: no safety layer, pull towards the GA's best")
    c.add_argument("--progress", action="store_true", help="progress bar even when not a terminal")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..core.world import load_world
    from ..offline.simulate import simulate_to

    world = load_world(args.scene)
    writable_dir(args.out)
    summary = simulate_to(world, args.out, optimizer=args.optimizer, scan_every=args.scan_every,
                          seed=args.seed, safety=not args.no_safety,
                          progress=not args.json and sys.stderr.isatty() or args.progress)
    if args.json:
        print(json.dumps(summary))
    else:
        print_table(["summary", "value"], [[k, v if v is not None else "-"] for k, v in summary.items()])
        print(f"wrote {args.out}/log.csv, summary.json and fig_*.png")
    return Exit.OK
