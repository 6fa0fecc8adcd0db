"""``amsipd watch``: a live terminal view of one daemon's telemetry."""

from __future__ import annotations

from ..runtime.exits import Exit
from .common import positive_seconds, setup_logging


def add_follow(c) -> None:
    """The options of a command that follows one daemon's telemetry (watch, record)."""
    c.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    c.add_argument("--robot", default="*", metavar="ID", help="robot_id (default: all)")
    c.add_argument("--duration", type=positive_seconds, default=None, metavar="S")
    c.add_argument("--zid", default=None, metavar="ZENOH_ID",
                   help="follow the daemon with this Zenoh id (default: the one whose config "
                        "queryable answers for the robot; when several do: exit 2, name them)")


def register(sub) -> None:
    c = sub.add_parser("watch", help="live terminal view of a running daemon's telemetry")
    add_follow(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..clients.watch import watch

    setup_logging("WARNING")
    watch(connect=args.connect, robot=args.robot, duration_s=args.duration, zid=args.zid)
    return Exit.OK
