"""What a run records for its report (``amsipd run --out``), in bounded memory however long it
runs, and how an output that runs out of disk stops.

- :class:`FrameRecords`: the frame loop's per-frame rows, handed to a sink (the report's
  ``log.csv``, :class:`amsipd.offline.runlog.RunLog`, given by the composition root) by a thread
  of its own; the frame loop only appends to a bounded queue. A decimated copy of the rows
  (preallocated) and of the camera views and object maps stays in memory for the figures.
- An output that stops (a full disk) says so in one line: :func:`amsipd.viz.mcap.output_stopped`.
"""

from __future__ import annotations

import collections
import logging
import threading

import numpy as np

from ..viz.mcap import output_stopped
from .realtime import sched_fifo

log = logging.getLogger("amsipd")

ROWS_KEPT = 8192  # the in-memory copy of the rows (arrays()): 4 min at 33 Hz, then decimated
VIEWS_KEPT = 16  # camera views and object maps kept (fig_camera shows 6, fig_map 4)
PENDING_MAX = 2000  # rows waiting for the writer thread (a minute); past it they are dropped
WRITE_EVERY_S = 0.5  # the writer thread's period: log.csv is at most this much behind
CLOSE_S = 10.0  # how long close() waits for the writer thread's last batch
COLUMNS = ("t", "q", "E", "U", "S", "S_ga", "q_target", "q_best")


class FrameRecords:
    """Per-frame records of a run: path time (s), the actual q (rad), its E, U, S, the imaginary
    arm's S, the q_d the actual arm is pulled towards (rad) and the GA's best at t* (rad).

    ``sink`` (or None) gets every row, in batches, from this object's thread: ``sink.add(rows)``
    with ``rows`` a list of tuples in :data:`COLUMNS` order, ``sink.close()`` at :meth:`close`.
    An OSError from ``add`` means the sink's file stopped (a full disk): one line, and the sink
    keeps being fed (it may still count what it could not write); any other exception stops the
    feeding, with one line. ``realtime`` (the daemon's section) puts the thread at SCHED_FIFO
    below the loops, as the other threads that hold the GIL for Python work.

    In memory, whatever the run's length: :meth:`arrays` (at most ``rows_kept`` rows spread over
    the whole run: every row until full, then every second one, and so on), ``views`` and
    ``maps`` (a camera view and the object map every ``every_s`` of path time, at most
    ``views_kept``, thinned the same way)."""

    def __init__(self, sink=None, *, realtime=None, rows_kept: int = ROWS_KEPT,
                 views_kept: int = VIEWS_KEPT, every_s: float = 2.0,
                 pending_max: int = PENDING_MAX, write_every_s: float = WRITE_EVERY_S):
        self.sink, self.realtime = sink, realtime
        self.views: list = []  # (t_path, image, polylines_px)
        self.maps: list = []  # (t_path, band grid, known, origin_m, cell_m)
        self.every_s, self.views_kept = every_s, views_kept
        self.rows_kept = rows_kept - rows_kept % 2
        self.frames = 0  # every frame added
        self.dropped = 0  # rows the writer thread had no room for
        self.written = 0  # rows the sink took
        self.error: str | None = None  # the sink failed (not a full disk): fed no more
        self.failures: list[str] = []  # the lines of the outputs that stopped
        self._kept: dict[str, np.ndarray] | None = None
        self._n_kept, self._stride = 0, 1
        self._nan: np.ndarray | None = None
        self._pending: collections.deque = collections.deque()
        self.pending_max, self.write_every_s = pending_max, write_every_s
        self._wake = threading.Event()
        self._closing = False
        self._told_dropped = False
        self._thread: threading.Thread | None = None
        if sink is not None:
            self._thread = threading.Thread(target=self._run, name="records", daemon=True)
            self._thread.start()

    # -- the frame loop's side ---------------------------------------------------------------
    def add(self, t_path, q, idx, res, perceived=None, known=None) -> None:
        """One frame; ``perceived`` the newest perception result and ``known`` a callable giving
        the map's known cells, kept every ``every_s`` of path time for the report's figures.
        Never waits: a row that finds the writer's queue full is dropped (``dropped``)."""
        if self._nan is None or self._nan.shape != q.shape:
            self._nan = np.full(q.shape, np.nan)
            self._nan.setflags(write=False)
        row = (float(t_path), q.copy(), float(idx.E), float(idx.U), float(idx.S),
               float("nan") if res is None else float(res.S),
               q.copy() if res is None else res.q_target.copy(),
               self._nan if res is None or res.q_best is None else res.q_best.copy())
        self._keep(row)
        if self.sink is not None:
            if len(self._pending) >= self.pending_max:
                self.dropped += 1
            else:
                self._pending.append(row)
        if perceived is not None and perceived.frame is not None and \
                perceived.frame.image is not None and \
                (not self.views or t_path - self.views[-1][0] >= self.every_s):
            self.views.append((t_path, perceived.frame.image, perceived.polylines_px))
            wp = perceived.workpiece
            self.maps.append((t_path, wp.grid.copy(), None if known is None else known(),
                              wp.grid_origin_m, wp.grid_h_m))
            if len(self.views) > self.views_kept:  # every second one goes, the spacing doubles
                del self.views[1::2], self.maps[1::2]
                self.every_s *= 2

    def _keep(self, row: tuple) -> None:
        """Into the decimated copy: every ``_stride``-th frame; when full, every second row
        goes and the stride doubles (the copy spans the whole run)."""
        k = self.frames
        self.frames = k + 1
        if k % self._stride:
            return
        if self._kept is None:  # np.full writes every page: resident now, no growth later
            cap = self.rows_kept
            self._kept = {c: np.full((cap,) + np.shape(v), np.nan) for c, v in zip(COLUMNS, row)}
        if self._n_kept == self.rows_kept:
            half = self.rows_kept // 2
            for a in self._kept.values():
                a[:half] = a[0::2]
            self._n_kept, self._stride = half, 2 * self._stride
            if k % self._stride:
                return
        i = self._n_kept
        for c, v in zip(COLUMNS, row):
            self._kept[c][i] = v
        self._n_kept = i + 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The kept rows as arrays (copies), keys :data:`COLUMNS`, oldest first."""
        if self._kept is None:
            return {c: np.zeros(0) for c in COLUMNS}
        return {c: a[:self._n_kept].copy() for c, a in self._kept.items()}

    # -- the writer thread -------------------------------------------------------------------
    def _run(self) -> None:
        if self.realtime is not None:
            sched_fifo(self.realtime, "records", below=4)
        while True:
            closing = self._closing
            if not closing:
                self._wake.wait(self.write_every_s)
                self._wake.clear()
            batch = []
            while self._pending:
                batch.append(self._pending.popleft())
            if batch:
                self._feed(batch)
            if self.dropped and not self._told_dropped:
                self._told_dropped = True
                log.warning("report: the frame records' writer fell %d rows behind: rows are "
                            "dropped from log.csv and the summary (counted: %d so far)",
                            self.pending_max, self.dropped)
            if closing and not self._pending:
                break
        try:
            self.sink.close()
        except OSError as e:
            self._stopped(e)
        except Exception as e:
            log.error("report: closing the frame records' sink: %s: %s", type(e).__name__, e)

    def _feed(self, batch: list) -> None:
        if self.error is not None:
            return
        try:
            self.sink.add(batch)
            self.written += len(batch)
        except OSError as e:  # the sink's file stopped (it says when): one line
            self._stopped(e)
        except Exception as e:
            self.error = f"{type(e).__name__}: {e}"
            log.error("report: the frame records stopped: %s (the arm goes on; the run exits 1 at "
                      "its end)", self.error)

    def _stopped(self, e: OSError) -> None:
        line = output_stopped(e.filename or "the report", e, "the report's log.csv",
                              getattr(e, "t_fail_s", None))
        self.failures.append(line)
        log.error("%s", line)

    def close(self, timeout_s: float = CLOSE_S) -> None:
        """Feed the last rows, close the sink, end the thread (bounded: past ``timeout_s`` it is
        left behind with a line). Idempotent."""
        t = self._thread
        if t is None:
            return
        self._closing = True
        self._wake.set()
        t.join(timeout_s)
        if t.is_alive():
            log.error("report: the frame records' writer did not finish within %.0f s: left "
                      "behind (log.csv may lack its last rows)", timeout_s)
        self._thread = None
