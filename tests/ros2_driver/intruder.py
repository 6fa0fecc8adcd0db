"""A node that does not belong, in a process of its own: it publishes ``--speed`` rad/s on every
joint on the controller's command topic at 100 Hz (as a second commander of the robot would),
on rmw_zenoh (``--router-port``) or rclpy (``--domain``), until SIGTERM; prints
``publishing`` once its publisher exists.

    python tests/ros2_driver/intruder.py --backend rclpy --domain 7 --node rogue_commander
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parents[2] / "bench")]

from graphs import NAMES, RclpyCommander, ZenohCommander  # noqa: E402


class _Graph:  # what a Commander reads of its graph
    def __init__(self, args):
        self.endpoint = f"tcp/127.0.0.1:{args.router_port}"
        self.where = {"domain_id": args.domain}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--backend", choices=("zenoh", "rclpy"), required=True)
    ap.add_argument("--router-port", type=int, default=0)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--node", default="rogue_commander")
    ap.add_argument("--speed", type=float, default=0.05)
    args = ap.parse_args()
    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    c = (ZenohCommander if args.backend == "zenoh" else RclpyCommander)(_Graph(args), args.node, args.speed)
    c.start()
    print(f"publishing on {len(NAMES)} joints as /{args.node}", flush=True)
    done.wait()
    c.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
