"""``amsipd plot FILE.jsonl|FILE.mcap --out DIR``: figures (Fig. 11/15 style) from a
recording."""

from __future__ import annotations

from pathlib import Path

from ..runtime.exits import Exit


def register(sub) -> None:
    c = sub.add_parser("plot", help="figures (Fig. 11/15 style) from a recording")
    c.add_argument("recording", metavar="FILE.jsonl|FILE.mcap")
    c.add_argument("--out", required=True, metavar="DIR")
    c.set_defaults(func=run)


def run(args) -> int:
    from ..clients.plot import plot

    for f in plot(Path(args.recording), Path(args.out)):
        print(f"wrote {f}")
    return Exit.OK
