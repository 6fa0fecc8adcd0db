"""``amsipd record --out FILE.jsonl|FILE.mcap``: record one daemon's telemetry."""

from __future__ import annotations

from pathlib import Path

from ..runtime.exits import Exit
from .common import setup_logging
from .watch import add_follow


def register(sub) -> None:
    c = sub.add_parser("record", help="record a daemon's telemetry to JSON lines or MCAP")
    add_follow(c)
    c.add_argument("--out", required=True, action="append", metavar="FILE.jsonl|FILE.mcap",
                   help="JSON lines, or MCAP for a name ending in .mcap (repeatable: "
                        "every file gets the same samples)")
    c.add_argument("--compression", choices=("lz4", "none"), default="lz4",
                   help="MCAP chunk compression (zstd stalled writes: not offered)")
    c.set_defaults(func=run)


def run(args) -> int:
    from ..clients.record import record

    setup_logging("WARNING")
    outs = [Path(o) for o in args.out]
    failures: list[str] = []
    n = record(connect=args.connect, robot=args.robot, out=outs, duration_s=args.duration,
               zid=args.zid, compression=args.compression, failures=failures)
    print(f"recorded {n} samples to {', '.join(map(str, outs))}")
    return Exit.OUTPUT if failures else Exit.OK  # a file that stopped said so in its one line
