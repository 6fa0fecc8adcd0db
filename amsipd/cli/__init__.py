"""The ``amsipd`` command line. A user error prints one clear line per problem and exits 2; no
traceback. Exit codes are :class:`amsipd.runtime.exits.Exit`, with their meanings there.

One module per command beside this one: each registers its parser (``register(sub)``) and
gives it the function that runs it; this module only puts them together and maps the errors
to exit codes."""

from __future__ import annotations

import sys

from hal import HalError
from hal.text import one_line

from ..errors import AmsipError, ConfigError
from ..runtime.exits import Exit
from . import (calibrate, check_config, index, job, kinematics, plot, record, run, scan,
               show_config, simulate, surface, tune, warm_up, watch)
from .common import Parser, setup_logging, takes_json

__all__ = ["COMMANDS", "build_parser", "main", "setup_logging"]

# in the order `amsipd --help` lists them
COMMANDS = (check_config, index, kinematics, scan, simulate, tune, run, job, warm_up, watch,
            record, show_config, surface, calibrate, plot)


def build_parser() -> Parser:
    p = Parser(prog="amsipd", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for command in COMMANDS:
        command.register(sub)
    json_ones = [name for name, c in sub.choices.items() if takes_json(c)]
    p.description += f" These take --json for machine-readable output: {', '.join(json_ones)}."
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """Let ``--q -0.5,1`` through: argparse would read ``-0.5,1`` as an option."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a in ("--q", "--s", "--t"):
            nxt = next(it, None)
            out.append(a if nxt is None else f"{a}={nxt}")
        else:
            out.append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return args.func(args)
    except ConfigError as e:  # a problem line may quote a value or a name from outside
        for line in e.problems:
            print(one_line(line), file=sys.stderr)
        return Exit.CONFIG
    except (AmsipError, HalError) as e:
        print(one_line(f"amsipd: {e}"), file=sys.stderr)
        return Exit.OUTPUT
    except OSError as e:  # an output that cannot be written (disk full, a file vanished)
        print(one_line(f"amsipd: {getattr(e, 'filename', None) or 'output'}: {e.strerror or e}"),
              file=sys.stderr)
        return Exit.OUTPUT
    except KeyboardInterrupt:
        return Exit.INTERRUPTED
