"""The ``pa10_can`` driver's bus log (its ``log`` key): every frame sent and received, written by
python-can's own writer in a thread of its own.
"""

from __future__ import annotations

import logging
import queue
import threading
from pathlib import Path

import can

log = logging.getLogger("amsipd.drivers.pa10_can")


class BusLog:
    """Every frame sent and received, written by python-can's own writer (ASC or BLF, by the
    file's suffix) in a thread of its own: the control thread and the Notifier only queue."""

    def __init__(self, path: Path):
        self.path = path
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.errors = 0  # frames the writer refused (e.g. BLF: a channel that is no number)
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._writer = can.Logger(str(self.path))
        self._thread = threading.Thread(target=self._run, daemon=True, name="pa10_can bus log")
        self._thread.start()

    def _run(self) -> None:
        while (msg := self.queue.get()) is not None:
            try:
                self._writer.on_message_received(msg)
            except Exception as e:  # noqa: BLE001 - a frame the writer cannot take: counted
                self.errors += 1
                if self.errors == 1:
                    log.warning("bus log %s: a frame was not written: %s: %s", self.path,
                                type(e).__name__, e)

    def stop(self) -> None:
        if self._thread is not None:
            self.queue.put(None)
            self._thread.join(2.0)
            self._writer.stop()
            self._thread = None
