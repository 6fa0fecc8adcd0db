"""A node that does not belong, in a process of its own, started ahead and armed by a line on
its standard input (so that its interpreter's start, seconds on a loaded machine, is not part of
what a test times): ``--role commander`` publishes ``--speed`` rad/s on every joint on the
controller's command topic at 100 Hz (a second commander of the robot); ``--role forger`` is a
second joint_state_broadcaster (the stand-in robot of ``--config`` as node /forger, its joints
0.05 rad off the config's start shape). On rmw_zenoh (``--router-port``) or rclpy (``--domain``).
Prints ``ready`` once imported, ``publishing`` once its publisher exists; runs until SIGTERM.

    python tests/ros2_driver/intruder.py --backend rclpy --domain 7 --role commander
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent), str(HERE.parents[1] / "bench")]


from drivers.ros2_control.robot import from_config  # noqa: E402
from graphs import FORGED_OFFSET_RAD, NAMES, RclpyCommander, ZenohCommander  # noqa: E402
from helpers import ROOT  # noqa: E402


class _Graph:  # what a Commander reads of its graph
    def __init__(self, args):
        self.endpoint = f"tcp/127.0.0.1:{args.router_port}"
        self.where = {"domain_id": args.domain}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--backend", choices=("zenoh", "rclpy"), required=True)
    ap.add_argument("--role", choices=("commander", "forger"), required=True)
    ap.add_argument("--router-port", type=int, default=0)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--config", type=Path, help="forger: the daemon YAML of the run")
    ap.add_argument("--speed", type=float, default=0.05)
    args = ap.parse_args()
    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    if args.role == "commander":
        node = (ZenohCommander if args.backend == "zenoh" else RclpyCommander)(
            _Graph(args), "rogue_commander", args.speed)
    else:
        node = from_config(args.config, ROOT / "config" / "robots" / "pa10.yaml", 100.0, args.backend)
        node.q += FORGED_OFFSET_RAD
        node.node_name, node.command_topic = "forger", "/forger/commands"
    if args.backend == "rclpy":  # the import's CPU (0.5 s) before the run, not in it
        from drivers.ros2_control.rclpy_backend import import_rclpy

        import_rclpy("LOCALHOST")
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    print("ready", flush=True)
    if sys.stdin.readline().strip() != "go":
        return 0
    node.start()
    print(f"publishing ({args.role}, {len(NAMES)} joints)", flush=True)
    done.wait()
    node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
