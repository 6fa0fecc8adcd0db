"""What the commands share: the argument types, the parser with one-line errors, the output
directory check, the table printer and the logging set-up.

Each argument type raises ArgumentTypeError with what is wrong and what is allowed; the parser
prints it as one line and exits 2."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from hal.text import log_to_stderr

from ..errors import ConfigError
from ..runtime.exits import Exit


def floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"{text!r} has a value that is not finite (allowed: "
                                         "finite numbers)")
    return values


def finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite (allowed: a finite number)")
    return v


def positive_seconds(text: str) -> float:
    v = finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not > 0 (allowed: seconds > 0)")
    return v


def count(low: int, high: int | None = None):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < low or (high is not None and v > high):
            rng = f">= {low}" if high is None else f"{low}..{high}"
            raise argparse.ArgumentTypeError(f"{v} is out of range (allowed: {rng})")
        return v
    return parse


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``amsipd COMMAND: what is wrong``, exit 2."""

    def error(self, message: str):
        self.exit(Exit.CONFIG, f"{self.prog}: {message}\n")


def add_configurations(parser: argparse.ArgumentParser) -> None:
    """``--q Q1,...,Qn``, repeatable: the joint angles of one configuration each."""
    parser.add_argument("--q", type=floats, action="append", required=True, metavar="Q1,...,Qn",
                        help="joint angles in rad; repeat for several configurations")


def add_json(parser: argparse.ArgumentParser) -> None:
    """``--json``: the command's result as one JSON document on stdout."""
    parser.add_argument("--json", action="store_true", help="the result as JSON on stdout")


def takes_json(parser: argparse.ArgumentParser) -> bool:
    """Whether the command, or every action of a command with actions (``job``), takes --json."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if subs:
        return all(takes_json(p) for s in subs for p in s.choices.values())
    return any("--json" in a.option_strings for a in parser._actions)


def writable_dir(path: str) -> Path:
    """Create ``path`` and check that a file can be written there, before any work starts."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".amsipd-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError([f"--out {path}: <argument>: cannot write there: {e.strerror} (allowed: "
                           "a directory you can write)"]) from None
    return out


def print_table(headers: list[str], rows: list[list], out=None) -> None:
    cells = [[h for h in headers]] + [[f"{c:.6g}" if isinstance(c, float) else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    for k, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)), file=out)
        if k == 0:
            print("  ".join("-" * w for w in widths), file=out)


def setup_logging(level: str = "INFO") -> None:
    """Log to stderr, one line per event (journald adds its own timestamps), every record's
    control characters escaped (:class:`hal.text.OneLineFormatter`): nothing a record carries,
    a client's text included, can start a line that looks like one of ours."""
    log_to_stderr(level)
