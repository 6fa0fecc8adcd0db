"""Writing MCAP files, and how a file that runs out of disk stops.

- :func:`mcap_options`: foxglove-sdk's MCAP writer options: lz4 chunks or none
  (:data:`MCAP_COMPRESSIONS`; zstd chunk writes stalled up to 3 ms).
- :class:`GuardedFile`: a binary file for a writer that must never see a failed write
  (foxglove-sdk's MCAP writer logs a line for every message after one): the first failure is
  kept, the file closed, every later write taken and dropped.
- :func:`output_stopped`: the one line for an output that stops (every output of a run or of
  ``amsipd record`` says it so), and :func:`close_dropping` to close a file whose write failed.
"""

from __future__ import annotations

import time
from pathlib import Path

MCAP_COMPRESSIONS = ("lz4", "none")


def mcap_options(compression: str):
    """foxglove-sdk's ``MCAPWriteOptions`` for ``compression`` ("lz4" or "none")."""
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    return MCAPWriteOptions(compression=MCAPCompression.Lz4 if compression == "lz4" else None,
                            profile="")


def close_dropping(fh) -> None:
    """Close a file whose write failed without trying its buffered bytes again (closing the
    raw file first: the buffered layers then see it closed and do not flush)."""
    raw = getattr(getattr(fh, "buffer", fh), "raw", fh)
    for f in (raw, fh):
        try:
            f.close()
        except (OSError, ValueError):
            pass


RUN_GOES_ON = "the arm goes on and the run exits 1 at its end"


def output_stopped(path, err: OSError, what: str, t_fail_s: float | None = None,
                   goes_on: str = RUN_GOES_ON) -> str:
    """The line an output that stops logs, once: the file, the reason, when the write failed
    and when it was noticed (monotonic s), what ends and what goes on."""
    now = time.monotonic()
    t = now if t_fail_s is None else t_fail_s
    return (f"output stopped: {path}: {err.strerror or err} (errno {err.errno}) at monotonic "
            f"{t:.6f} s: {what} ends there; {goes_on} (detected at monotonic {now:.6f} s)")



class GuardedFile:
    """A binary file (``write``, ``seek``, ``tell``, ``flush``, ``close``) that stops at its
    first failed write: the failure is kept (``failure``: the OSError, with ``t_fail_s`` the
    monotonic time), the file closed, and every later write is taken and dropped, so that the
    writer on top (foxglove-sdk's MCAP writer) never enters its failed state, whose every later
    message is a log line (250 a second). Positions go on counting what was given."""

    def __init__(self, path):
        self.path = str(path)
        self.fh = open(path, "wb")
        self.failure: OSError | None = None
        self._pos = self._end = 0

    def _fail(self, e: OSError) -> None:
        if self.failure is None:
            self.failure = OSError(e.errno, e.strerror, self.path)
            self.failure.t_fail_s = time.monotonic()
            fh, self.fh = self.fh, None
            close_dropping(fh)  # what the buffer held would not fit either

    def write(self, data) -> int:
        n = len(data)
        if self.failure is None:
            try:
                self.fh.write(data)
            except OSError as e:
                self._fail(e)
        self._pos += n
        self._end = max(self._end, self._pos)
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        self._pos = (offset if whence == 0 else self._pos + offset if whence == 1 else
                     self._end + offset)
        if self.failure is None:
            try:
                self.fh.seek(self._pos)
            except OSError as e:
                self._fail(e)
        return self._pos

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self.failure is None:
            try:
                self.fh.flush()
            except OSError as e:
                self._fail(e)

    def close(self) -> None:
        if self.failure is None and self.fh is not None:
            fh, self.fh = self.fh, None
            try:
                fh.close()
            except OSError as e:
                self.fh = fh
                self._fail(e)

    @property
    def name(self) -> str:
        return Path(self.path).name
