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
from ..schema.telemetry import ALIVE, topic_of
from .session import Collector, Rates, check_robot, open_client, should_stop


def record(connect: str = DEFAULT_ENDPOINT, robot: str = "*", out: Path = Path("telemetry.jsonl"),
           duration_s: float | None = None, stop_event: threading.Event | None = None, *,
           mode: str = "client", progress: TextIO | None = None) -> int:
    """Write every sample under ``amsip/<robot>/**`` (and the liveliness changes of
    ``amsip/<robot>/alive``, payload ``{"alive": bool}``) to ``out`` as JSON lines
    ``{"key", "received_t", "payload"}`` until ``duration_s`` passes, ``stop_event`` is set or
    Ctrl-C; returns the number of lines written. A progress line (count, rate per topic) goes to
    stderr (or ``progress``) every second when that is a terminal."""
    check_robot(robot)
    out = Path(out)
    progress = sys.stderr if progress is None else progress
    show = bool(getattr(progress, "isatty", lambda: False)())
    session = open_client(connect, mode=mode)
    n = 0
    rates = Rates()
    col = None
    fh = None
    try:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fh = open(out, "w", encoding="utf-8")
        except OSError as e:
            raise AmsipError(f"{out}: cannot write the recording: {e.strerror}") from None
        col = Collector(session, robot)

        def write_pending() -> None:
            nonlocal n
            for k, rt, payload in col.drain():
                fh.write(json.dumps({"key": k, "received_t": rt, "payload": payload},
                                    separators=(",", ":")) + "\n")
                n += 1
                topic = topic_of(k)[1]
                if show and topic != ALIVE:
                    rates.add(topic, rt)

        t0 = last_flush = last_progress = time.monotonic()
        try:
            while not should_stop(t0, duration_s, stop_event):
                write_pending()
                now = time.monotonic()
                if now - last_flush >= 0.5:
                    fh.flush()
                    last_flush = now
                if show and now - last_progress >= 1.0:
                    r = rates.rates(time.time())
                    per = "  ".join(f"{t} {v:.1f} Hz" for t, v in sorted(r.items()))
                    progress.write(f"\rrecorded {n} samples  {per}\x1b[K")
                    progress.flush()
                    last_progress = now
                time.sleep(0.02)
        except KeyboardInterrupt:
            pass
        col.close()
        write_pending()  # what arrived before the undeclare
        col = None
    finally:
        if col is not None:
            col.close()
        try:
            session.close()
        except Exception:
            pass
        if fh is not None:
            fh.close()
        if show:
            progress.write(f"\rrecorded {n} samples to {out}\x1b[K\n")
            progress.flush()
    return n
