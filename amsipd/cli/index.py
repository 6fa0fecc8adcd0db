"""``amsipd index --scene NAME --q Q1,...,Qn``: E, U, S and V_i (eqs. 13-19) at given
configurations."""

from __future__ import annotations

import json

import numpy as np

from ..errors import ConfigError
from ..runtime.exits import Exit
from .common import add_configurations, add_json, print_table


def register(sub) -> None:
    c = sub.add_parser("index", help="E, U, S (eqs. 13-19) at given configurations")
    c.add_argument("--scene", required=True, help="scene name (config/scenes/NAME.yaml) or path")
    add_configurations(c)
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..core.index import evaluate
    from ..core.world import load_world

    world = load_world(args.scene)
    for q in args.q:
        if len(q) != world.arm.n:
            raise ConfigError([f"--q {','.join(map(str, q))}: {len(q)} values for the {world.arm.n} "
                               f"joints of {world.arm.name} (allowed: {world.arm.n} angles in rad)"])
    res = evaluate(world.arm, world.scene, np.array(args.q))
    rows = [res.row(i) for i in range(len(args.q))]
    if args.json:
        print(json.dumps(rows[0] if len(rows) == 1 else rows))
    else:
        print_table(["q (rad)", "E", "U", "S", "V"],
                    [[",".join(f"{x:g}" for x in q), r["E"], r["U"], r["S"],
                      ",".join(f"{v:.6g}" for v in r["V"])] for q, r in zip(args.q, rows)])
    return Exit.OK
