"""``amsipd record``: a daemon's telemetry to JSON lines."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import TextIO

from ..errors import AmsipError
from ..schema.network import DEFAULT_ENDPOINT
from ..schema.telemetry import topic_of
from .session import Follower, Rates, alive_of, subscription, until_stopped


def record(connect: str = DEFAULT_ENDPOINT, robot: str = "*", out: Path = Path("telemetry.jsonl"),
           duration_s: float | None = None, stop_event: threading.Event | None = None, *,
           mode: str = "client", progress: TextIO | None = None, zid: str | None = None) -> int:
    """Write the samples of one daemon per robot under ``amsip/<robot>/**`` (and its liveliness
    changes, payload ``{"alive": bool}``) to ``out`` as JSON lines ``{"key", "received_t",
    "payload"}`` until ``duration_s`` passes, ``stop_event`` is set or Ctrl-C; returns the number
    of lines written. The daemon followed is the one with Zenoh id ``zid``, or the first seen
    (:class:`Follower`); what others publish there is counted and reported, not written. A
    progress line (count, rate per topic) goes to stderr (or ``progress``) every second when
    that is a terminal."""
    out = Path(out)
    progress = sys.stderr if progress is None else progress
    show = bool(getattr(progress, "isatty", lambda: False)())
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fh = open(out, "w", encoding="utf-8")
    except OSError as e:
        raise AmsipError(f"{out}: cannot write the recording: {e.strerror}") from None
    n = 0
    rates = Rates()
    follow = Follower(zid)

    def write_pending(col) -> None:
        nonlocal n
        for k, rt, payload in col.drain():
            if not follow.accept(k, payload):
                continue
            fh.write(json.dumps({"key": k, "received_t": rt, "payload": payload},
                                separators=(",", ":")) + "\n")
            n += 1
            if show and alive_of(k) is None:
                rates.add(topic_of(k)[1], rt)

    try:
        with subscription(connect, robot, mode) as col:
            last_flush = last_progress = time.monotonic()
            for now in until_stopped(duration_s, stop_event, 0.02):
                write_pending(col)
                if now - last_flush >= 0.5:
                    fh.flush()
                    last_flush = now
                if show and now - last_progress >= 1.0:
                    r = rates.rates(time.time())
                    per = "  ".join(f"{t} {v:.1f} Hz" for t, v in sorted(r.items()))
                    progress.write(f"\rrecorded {n} samples  {per}\x1b[K")
                    progress.flush()
                    last_progress = now
            write_pending(col)  # what arrived before the undeclare
    finally:
        fh.close()
        if show:
            progress.write(f"\rrecorded {n} samples to {out}\x1b[K\n")
        if follow.note():
            progress.write(f"amsipd record: {follow.note()}\n")
        progress.flush()
    return n
