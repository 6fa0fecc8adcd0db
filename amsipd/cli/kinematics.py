"""``amsipd kinematics --robot NAME --q Q1,...,Qn``: the hand, its position Jacobian and every
named point of a robot at given shapes."""

from __future__ import annotations

import json

import numpy as np

from ..errors import ConfigError
from ..runtime.exits import Exit
from .common import add_configurations, add_json


def register(sub) -> None:
    c = sub.add_parser("kinematics", help="hand position, its Jacobian and the named points at given joint angles")
    c.add_argument("--robot", required=True, help="robot name (config/robots/NAME.yaml) or path")
    add_configurations(c)
    add_json(c)
    c.set_defaults(func=cmd_kinematics)


def cmd_kinematics(args) -> int:
    """The hand, its position Jacobian and every named point of a robot at given shapes: a
    model checked against the robot's own software (docs/robots.md, "The kinematics tool")."""
    from ..core.kinematics import frames, jacobian
    from ..core.world import build_arm
    from ..schema.loading import load_robot, resolve

    arm = build_arm(load_robot(resolve(args.robot, "robot")))
    for q in args.q:
        if len(q) != arm.n:
            raise ConfigError([f"--q {','.join(map(str, q))}: {len(q)} values for the {arm.n} "
                               f"joints of {arm.name} (allowed: {arm.n} angles in rad, in the "
                               f"order {', '.join(arm.joint_names)})"])
    q = np.array(args.q, float)
    o, J = frames(arm, q), jacobian(arm, q, arm.n)
    rows = [{"q": q[i].tolist(), "hand": o[i, -1].tolist(), "jacobian": J[i].tolist(),
             "frames": {name: o[i, k].tolist() for name, k in arm.named_frames}}
            for i in range(len(q))]
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"q = {', '.join(f'{x:g}' for x in r['q'])} (rad; {', '.join(arm.joint_names)})")
            print(f"  hand {_vec(r['hand'])} m")
            for k, row in enumerate(r["jacobian"]):
                print(f"  J[{'xyz'[k]}] {_vec(row)} m/rad")
            for name, p in r["frames"].items():
                print(f"  {name:24} {_vec(p)} m")
    return Exit.OK



def _vec(v) -> str:
    return "(" + ", ".join(f"{x:+.6f}" for x in v) + ")"
