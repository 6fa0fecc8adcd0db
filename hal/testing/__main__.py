"""``python -m hal.testing [NAME ...]``: the conformance suite over the installed drivers (all by
default), one line per driver; exit 0 when every driver run passed, 1 when one failed, 2 for a
name that is not installed. A driver that does not load (its extra not installed) is skipped when
it was not named, and fails when it was."""

from __future__ import annotations

import argparse
import sys

from . import check_names, run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hal.testing", description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help="installed drivers (default: all)")
    ap.add_argument("--check", action="append", metavar="CHECK",
                    help=f"only this check (repeatable): arm {', '.join(check_names('arm'))}; "
                         f"camera {', '.join(check_names('camera'))}")
    ap.add_argument("-v", "--verbose", action="store_true", help="one more line per check")
    args = ap.parse_args(argv)
    try:
        reports = run(args.names or None, args.check)
    except ValueError as e:
        print(f"python -m hal.testing: {e}", file=sys.stderr)
        return 2
    bad = False
    for r in reports:
        print(r.line(), flush=True)
        if args.verbose:
            for o in r.outcomes:
                print(f"    {'pass' if o.ok else 'FAIL'}  {o.check:<20} {o.seconds:5.2f} s  {o.text}")
        bad |= not r.ok and (r.skipped is None or bool(args.names))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
