"""Every exit code of ``amsipd``, one place, each member with its meaning as its comment
(docs/daemon.md, "Exit codes", is generated from these lines). A fault's code wins over
OUTPUT: a run that lost an output and then faulted exits with the fault's. The CLI returns
these members, never bare numbers."""

from __future__ import annotations

import enum


class Exit(enum.IntEnum):
    OK = 0  # a clean stop (--duration reached, SIGTERM or SIGINT to `amsipd run`), or a command
    #         that succeeded
    OUTPUT = 1  # an output could not be written (a full disk: run.mcap, log.csv, the report, a
    #             recording): one line when it stopped, the run went on to its end or its stop,
    #             the arm unaffected; or a command failed with one line `amsipd: ...`
    CONFIG = 2  # bad configuration or command line: a file, --set, an argument, or a telemetry
    #             endpoint that cannot open (one line per problem, before the arm moves)
    DRIVER_START = 3  # the driver did not configure or activate
    OPTIMIZER = 4  # the optimizer failed, died or stalled
    DRIVER_FAULT = 5  # the driver faulted while active, or the arm state went stale
    CAMERA = 6  # the camera failed or its grab() stalled
    LOOP = 7  # a loop of the daemon (control, frames, telemetry) raised or stalled
    PATH = 8  # the arm could not follow the path (path tolerance; a joint limit ahead)
    PROTECTIVE_STOP = 9  # the daemon's own judgement: the actual arm is in collision (S < 0)
    INTERRUPTED = 130  # a command other than `amsipd run` stopped by Ctrl-C (128 + SIGINT)
