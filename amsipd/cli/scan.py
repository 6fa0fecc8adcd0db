"""``amsipd scan --scene NAME (--s M | --t S | --vertices)``: the global exploration (the
paper's maximum value) at a point of the path."""

from __future__ import annotations

import json
import time

from ..errors import ConfigError
from ..runtime.exits import Exit
from .common import add_json, count, finite, print_table

MAX_GRID = {"planar": 1001, "dh": 200_000, "urdf": 200_000}  # a larger exploration runs out of memory here


def register(sub) -> None:
    c = sub.add_parser("scan", help="global exploration (the paper's maximum value) on the path")
    c.add_argument("--scene", required=True, help="scene name (config/scenes/NAME.yaml) or path")
    where = c.add_mutually_exclusive_group(required=True)
    where.add_argument("--s", type=finite, metavar="ARCLENGTH_M", help="arclength along the path (m)")
    where.add_argument("--t", type=finite, metavar="TIME_S", help="time along the path (s)")
    where.add_argument("--vertices", action="store_true", help="every vertex of the path (A, B, ...)")
    c.add_argument("--grid", type=count(2), default=None,
                   help="planar: N x N grid over (q1, q2) (default 361); chains: N random starts (default 20000)")
    c.add_argument("--seed", type=count(0, 2**32 - 1), default=0, help="seed of the random starts (chains)")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..core.scan import REFERENCE_GRID, scan
    from ..core.world import load_world

    world = load_world(args.scene)
    path = world.scene.path
    grid = args.grid or REFERENCE_GRID[world.arm.kind]
    if grid > MAX_GRID[world.arm.kind]:
        raise ConfigError([f"--grid {grid}: <argument>: too large for {world.arm.kind} arms "
                           f"(allowed: 2..{MAX_GRID[world.arm.kind]})"])
    if args.vertices:
        points = [(chr(ord("A") + i) if i < 26 else str(i), float(s)) for i, s in enumerate(path.cum_s_m)]
    elif args.s is not None:
        points = [("s", args.s)]
    else:
        points = [("t", args.t * path.speed_m_s)]
    results = []
    for label, s in points:
        if not 0.0 <= s <= path.length_m + 1e-9:
            raise ConfigError([f"--s/--t: arclength {s:g} m is off the path of {world.scene.name} "
                               f"(allowed: 0..{path.length_m:g} m, 0..{path.duration_s:g} s)"])
        t0 = time.perf_counter()
        r = scan(world, path.at_arclength(s), grid=grid, seed=args.seed)
        results.append((label, s, r, time.perf_counter() - t0))
    if args.json:
        out = [dict(r.as_dict(), s=s, wall_time_s=dt) for _, s, r, dt in results]
        print(json.dumps(out if args.vertices else out[0]))
    else:
        print(f"global exploration of {world.scene.name} ({world.arm.name}, "
              f"{'grid ' + str(grid) + ' x ' + str(grid) + ' x 2 branches' if world.arm.kind == 'planar' else str(grid) + ' random starts'})")
        print_table(["point", "s (m)", "target (m)", "S_max", "E", "U", "q (rad)", "time (s)"],
                    [[lab, s, ",".join(f"{x:.3f}" for x in r.target), r.S_max, r.E, r.U,
                      ",".join(f"{x:.3f}" for x in r.q), dt] for lab, s, r, dt in results])
    return Exit.OK
