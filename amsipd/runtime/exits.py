"""The daemon's exit codes, one place (README, "Failure rules"). A fault's code wins over
OUTPUT: a run that lost an output and then faulted exits with the fault's."""

from __future__ import annotations

import enum


class Exit(enum.IntEnum):
    OK = 0  # a clean stop: --duration reached, SIGTERM or SIGINT
    OUTPUT = 1  # an output of the run (--out: run.mcap, log.csv, the report) could not be
    #             written, e.g. a full disk: one line when it stopped; the run went on to its end
    #             or its stop, the arm unaffected (amsipd.cli.cmd_run decides it)
    CONFIG = 2  # bad configuration: file, --set, or a telemetry endpoint that cannot open
    DRIVER_START = 3  # the driver did not configure or activate
    OPTIMIZER = 4  # the optimizer failed, died or stalled
    DRIVER_FAULT = 5  # the driver faulted while active, or the arm state went stale
    CAMERA = 6  # the camera failed or its grab() stalled
    LOOP = 7  # a loop of the daemon (control, frames, telemetry) raised or stalled
    PATH = 8  # the arm could not follow the path (path tolerance; a joint limit ahead)
    PROTECTIVE_STOP = 9  # the daemon's own judgement: the actual arm is in collision (S < 0)
