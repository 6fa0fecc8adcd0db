"""A job's own record with ``amsipd run --out DIR``: ``DIR/jobs/<id>/log.csv`` (the frames of its
path, as the run's log.csv, streamed by a :class:`amsipd.runtime.records.FrameRecords` to the
sink the composition root gives: the runtime imports no offline code) and ``summary.json`` at
its end (the sink's figures over its frames: tracking, S, orientation; its status: state, end
reason, times; the approach's figures). Ending never waits in the frame loop: the last rows and
the summary are written by a thread of their own."""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

from .records import FrameRecords

log = logging.getLogger("amsipd")


class JobRecorder:
    """One job's records under ``out``/jobs/<id>/. ``sink_factory(world, path)`` gives (the
    sink of the frame records, a callable returning its summary dict)."""

    def __init__(self, job_id: str, world, out: Path, sink_factory, realtime=None):
        self.dir = Path(out) / "jobs" / job_id
        self.dir.mkdir(parents=True, exist_ok=True)
        self.sink, self._summary = sink_factory(world, self.dir / "log.csv")
        self.records = FrameRecords(self.sink, realtime=realtime, rows_kept=2, views_kept=0)
        self.thread: threading.Thread | None = None

    def row(self, s, idx, res) -> None:
        """One frame of the job's path (the frame loop's sample, index and optimizer result)."""
        self.records.add(s.t_path, s.q, idx, res)

    def close(self, status: dict, figures: dict) -> None:
        """The job ended: its last rows and summary.json, from a thread (never waited for here)."""
        self.thread = threading.Thread(target=self._finish, args=(dict(status), dict(figures)),
                                       name="job-records", daemon=True)
        self.thread.start()

    def _finish(self, status: dict, figures: dict) -> None:
        self.records.close()
        try:
            figs = self._summary() if self.records.frames else {}
        except Exception as e:  # noqa: BLE001 - the summary says what it could not count
            figs = {"error": f"{type(e).__name__}: {e}"}
        summary = {"job": status, **figs, **figures, "rows_written": self.records.written,
                   "outputs_stopped": self.records.failures}
        try:
            (self.dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
        except OSError as e:
            log.error("output stopped: %s: %s", self.dir / "summary.json", e.strerror)

    def join(self, timeout_s: float) -> None:
        if self.thread is not None:
            self.thread.join(timeout_s)
