"""``amsipd kinematics --robot NAME --q Q1,...,Qn``: the hand, its position Jacobian and every
named point of a robot at given shapes."""

from __future__ import annotations

import json

import numpy as np

from ..errors import ConfigError
from ..runtime.exits import Exit
from .common import add_configurations, add_json, floats


def register(sub) -> None:
    c = sub.add_parser("kinematics", help="hand position, its Jacobian and the named points at given "
                       "joint angles; the TCP's position, rotation and 6 x n Jacobian")
    c.add_argument("--robot", required=True, help="robot name (config/robots/NAME.yaml) or path")
    add_configurations(c)
    c.add_argument("--tool", type=floats, metavar="X,Y,Z,ROLL,PITCH,YAW",
                   help="the TCP in the tip's frame: position in m, fixed-axis roll, pitch, yaw "
                        "in deg (URDF's rpy); default the tip itself")
    add_json(c)
    c.set_defaults(func=cmd_kinematics)


def cmd_kinematics(args) -> int:
    """The hand, its position Jacobian and every named point of a robot at given shapes: a
    model checked against the robot's own software (docs/robots.md, "The kinematics tool");
    and the TCP (the tip, or the tip with ``--tool``): its position, rotation and 6 x n
    Jacobian (linear rows, then angular, base frame)."""
    from ..core.kinematics import frames, jacobian
    from ..core.task import jacobian6, tcp_pose
    from ..core.world import build_arm
    from ..schema.loading import load_robot, resolve

    robot = load_robot(resolve(args.robot, "robot"))
    arm = build_arm(robot)
    for q in args.q:
        if len(q) != arm.n:
            raise ConfigError([f"--q {','.join(map(str, q))}: {len(q)} values for the {arm.n} "
                               f"joints of {arm.name} (allowed: {arm.n} angles in rad, in the "
                               f"order {', '.join(arm.joint_names)})"])
    tool = None
    if args.tool is not None:
        if len(args.tool) != 6:
            raise ConfigError([f"--tool {','.join(map(str, args.tool))}: {len(args.tool)} values "
                               f"(allowed: 6, X,Y,Z in m and ROLL,PITCH,YAW in deg)"])
        tool = (args.tool[:3], args.tool[3:])
    try:
        tcp_arm = build_arm(robot, tool)
    except ValueError as exc:
        raise ConfigError([f"--tool: {exc}"]) from None
    q = np.array(args.q, float)
    o, J = frames(arm, q), jacobian(arm, q, arm.n)
    p, R = tcp_pose(tcp_arm, q)
    J6 = jacobian6(tcp_arm, q)
    rows = [{"q": q[i].tolist(), "hand": o[i, -1].tolist(), "jacobian": J[i].tolist(),
             "frames": {name: o[i, k].tolist() for name, k in arm.named_frames},
             "tcp": p[i, : arm.m].tolist(), "rotation": R[i].tolist(), "jacobian6": J6[i].tolist()}
            for i in range(len(q))]
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"q = {', '.join(f'{x:g}' for x in r['q'])} (rad; {', '.join(arm.joint_names)})")
            print(f"  hand {_vec(r['hand'])} m")
            for k, row in enumerate(r["jacobian"]):
                print(f"  J[{'xyz'[k]}] {_vec(row)} m/rad")
            for name, pt in r["frames"].items():
                print(f"  {name:24} {_vec(pt)} m")
            print(f"  tcp  {_vec(r['tcp'])} m" + ("" if tool is None else " (with --tool)"))
            for k, row in enumerate(r["rotation"]):
                print(f"  R[{k}] {_vec(row)}")
            for k, row in enumerate(r["jacobian6"]):
                unit = "m/rad" if k < 3 else "rad/rad"
                print(f"  J6[{('vx', 'vy', 'vz', 'wx', 'wy', 'wz')[k]}] {_vec(row)} {unit}")
    return Exit.OK



def _vec(v) -> str:
    return "(" + ", ".join(f"{x:+.6f}" for x in v) + ")"
