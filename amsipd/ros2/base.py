"""What both backends of the daemon's ROS 2 stage share: the job hooks (the Path intake's
submission and the ended jobs' status, :class:`.path_job.JobStateFeed`) and the error count
that logs at most one line per ``ERROR_LOG_INTERVAL_S``."""

from __future__ import annotations

import logging
import time

from .path_job import JobStateFeed, PathIntake

log = logging.getLogger("amsipd.ros2")

ERROR_LOG_INTERVAL_S = 10.0


class StageBase:
    """``intake`` (None: no Path subscription); ``errors`` counts what failed, never raised."""

    def __init__(self, intake: PathIntake | None):
        self.intake = intake
        self.feed = JobStateFeed()
        self.errors = 0
        self.closed = False
        self._last_log = -float("inf")

    def use_jobs(self, submit, status=None) -> None:
        """The daemon's job submission (``JobManager.submit``: Paths become jobs from now) and
        its ``status(job id)`` (an ended job's final status on job_state)."""
        if self.intake is not None:
            self.intake.submit = submit
        self.feed.status = status

    def _error(self, what: str) -> None:
        self.errors += 1
        now = time.monotonic()
        if now - self._last_log >= ERROR_LOG_INTERVAL_S:
            log.warning("ros2: %s; %d errors so far", what, self.errors)
            self._last_log = now

    def close(self) -> None:  # each backend's own
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
