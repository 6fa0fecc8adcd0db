"""Every exit code of ``amsipd``, one place, each with its one-line meaning (:data:`MEANING`;
docs/daemon.md, "Exit codes", is generated from it: ``python -m amsipd.runtime.exits
--markdown``). A fault's code wins over OUTPUT: a run that lost an output and then faulted
exits with the fault's. The CLI returns these, never bare numbers."""

from __future__ import annotations

import enum
import sys


class Exit(enum.IntEnum):
    OK = 0
    OUTPUT = 1
    CONFIG = 2
    DRIVER_START = 3
    OPTIMIZER = 4
    DRIVER_FAULT = 5
    CAMERA = 6
    LOOP = 7
    PATH = 8
    PROTECTIVE_STOP = 9
    INTERRUPTED = 130

    @property
    def meaning(self) -> str:
        return MEANING[self]


MEANING: dict[Exit, str] = {
    Exit.OK: "done: a clean stop (--duration reached, SIGTERM or SIGINT to `amsipd run`), or a "
             "command that succeeded",
    Exit.OUTPUT: "an output could not be written (a full disk: run.mcap, log.csv, the report, a "
                 "recording) and the run went on to its end, the arm unaffected; or a command "
                 "failed with one line `amsipd: ...`",
    Exit.CONFIG: "bad configuration or command line: a file, --set, an argument, or a telemetry "
                 "endpoint that cannot open (one line per problem, before the arm moves)",
    Exit.DRIVER_START: "the arm driver did not configure or activate",
    Exit.OPTIMIZER: "the optimizer failed, died or stalled",
    Exit.DRIVER_FAULT: "the arm driver faulted while active, or the arm's state went stale",
    Exit.CAMERA: "the camera failed or its grab() stalled",
    Exit.LOOP: "a loop of the daemon (control, frames, telemetry) raised or stalled",
    Exit.PATH: "the arm could not follow the path (path tolerance; a joint limit ahead)",
    Exit.PROTECTIVE_STOP: "a protective stop: the daemon judged the actual arm in collision "
                          "(S < 0) and stopped it",
    Exit.INTERRUPTED: "a command other than `amsipd run` interrupted by Ctrl-C (128 + SIGINT)",
}


def markdown_table() -> str:
    """The exit codes as a Markdown table (code | name | meaning)."""
    rows = ["| code | name | meaning |", "| ---: | --- | --- |"]
    rows += [f"| {int(e)} | `{e.name}` | {e.meaning} |" for e in Exit]
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    if sys.argv[1:] != ["--markdown"]:
        print("usage: python -m amsipd.runtime.exits --markdown", file=sys.stderr)
        sys.exit(Exit.CONFIG)
    sys.stdout.write(markdown_table())
