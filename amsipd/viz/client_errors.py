"""What a Foxglove client sends is foreign: foxglove-sdk logs each bad message with its text.
While a server runs, :data:`CLIENT_ERRORS` (a filter on the SDK's WebSocket loggers) escapes and
cuts that text and lets through at most one line per client per ``CLIENT_ERROR_INTERVAL_S``,
with the count; what it held back is reported in one line per interval
(:meth:`ClientErrors.flush`).
"""

from __future__ import annotations

import functools
import logging
import re
import threading
import time

from hal.text import foreign

log = logging.getLogger("amsipd.foxglove")

CLIENT_ERROR_INTERVAL_S = 10.0  # at most one line per client per interval about its messages
# the loggers foxglove-sdk (0.30, through pyo3-log) logs its WebSocket clients' doings on
SDK_WEBSOCKET_LOGGERS = ("foxglove.websocket.server", "foxglove.websocket.connected_client",
                         "foxglove.websocket.connected_client.poller",
                         "foxglove.websocket.connected_client.send_lossy",
                         "foxglove.websocket.advertise")


_CLIENT = re.compile(r"(?<![\w.:])(\d{1,3}(?:\.\d{1,3}){3}|\[[0-9A-Fa-f:.]+\]):\d{1,5}(?![\w.])")


class _Client:
    __slots__ = ("total", "held", "line_t")

    def __init__(self):
        self.total = self.held = 0
        self.line_t = -float("inf")


class ClientErrors(logging.Filter):
    """What foxglove-sdk logs about its clients' messages (WARNING and above on its WebSocket
    loggers), made safe: the text (which carries what the client sent) escaped and cut
    (:func:`hal.text.foreign`), and at most one line per client (its address in the text; one
    bucket for lines that name none) per ``interval_s``, carrying the client's count; at most
    ``max_lines`` such lines per interval for all clients together (a client that connects
    again has a new address: a flood of connections gets no more). What is held back is
    counted and reported by :meth:`flush` in one line per interval. Records below WARNING pass
    untouched (the formatter still escapes them). Thread-safe: the SDK logs from its threads.

    A flood: building each record costs the process about 50 us of Python (pyo3-log), twice the
    SDK's own work on a bad message (measured: 74 and 23 us a message; in the flood bench the
    viewer process used 3.2 s of CPU in 5 s, 0.7 s without the records). So after
    ``flood_messages`` in an interval the SDK's per-message records are turned off for the rest
    of it: pyo3-log asks the logger's ``isEnabledFor`` before it builds a record, and the
    answer is no (counted, not told apart by client) until :meth:`flush` turns them on again."""

    def __init__(self, interval_s: float = CLIENT_ERROR_INTERVAL_S, max_lines: int = 3,
                 max_clients: int = 1024, flood_messages: int = 100, clock=time.monotonic):
        super().__init__()
        self.interval_s, self.max_lines, self.max_clients = interval_s, max_lines, max_clients
        self.flood_messages = flood_messages
        self.clock = clock
        self.lock = threading.Lock()
        self.clients: dict[str, _Client] = {}
        self.total = 0
        self.flooding = False
        self.unattributed = 0  # records not built while flooding
        self._flood_t = -float("inf")
        self._window_t = -float("inf")
        self._window_lines = self._window_count = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING:
            return True
        try:
            text = record.getMessage()
        except Exception:  # a record whose arguments do not fit its format: still one line
            text = f"{record.msg!r} % {record.args!r}"
        m = _CLIENT.search(text)
        who = m.group(0) if m else "a client"
        now = self.clock()
        with self.lock:
            self.total += 1
            c = self.clients.get(who)
            if c is None:
                if len(self.clients) >= self.max_clients:
                    who = "other clients"
                c = self.clients.setdefault(who, _Client())
            c.total += 1
            if now - self._window_t >= self.interval_s:
                self._window_t, self._window_lines, self._window_count = now, 0, 0
            self._window_count += 1
            if self._window_count >= self.flood_messages and not self.flooding:
                self.flooding, self._flood_t = True, now
            if now - c.line_t < self.interval_s or self._window_lines >= self.max_lines:
                c.held += 1
                return False
            since, c.held, c.line_t = c.held + 1, 0, now
            self._window_lines += 1
            total = c.total
        record.msg = "%s (client %s: %d bad message(s) since its last line, %d in all; at most one line per %g s)"
        record.args = (foreign(text, 300), who, since, total, self.interval_s)
        return True

    def is_enabled_for(self, logger: logging.Logger, level: int) -> bool:
        """The SDK loggers' ``isEnabledFor`` (:meth:`install`): no, and counted, for a record
        of WARNING and above while flooding."""
        if self.flooding and level >= logging.WARNING:
            with self.lock:
                self.total += 1
                self.unattributed += 1
            return False
        return logging.Logger.isEnabledFor(logger, level)

    def flush(self, force: bool = False) -> None:
        """One line for the messages held back from clients whose interval is over (every
        client with ``force``) and those not told apart while flooding; the SDK's records on
        again once a flood's interval is over; clients that said nothing for an interval
        forgotten."""
        now = self.clock()
        held = []
        with self.lock:
            for who, c in list(self.clients.items()):
                if now - c.line_t < self.interval_s and not force:
                    continue
                if c.held:
                    held.append((who, c.held, c.total))
                    c.held, c.line_t = 0, now
                else:
                    del self.clients[who]
            unattributed = 0
            if self.flooding and (force or now - self._flood_t >= self.interval_s):
                self.flooding, unattributed, self.unattributed = False, self.unattributed, 0
                self._window_t = -float("inf")  # a new interval: a flood that goes on is seen again
        if held or unattributed:
            held.sort(key=lambda h: -h[1])
            shown = "; ".join(f"{w}: {n} ({t} in all)" for w, n, t in held[:5])
            more = f"; and {len(held) - 5} more clients" if len(held) > 5 else ""
            flood = (f"{'; and ' if held else ''}{unattributed} more from clients, not told apart: "
                     f"more than {self.flood_messages} in {self.interval_s:g} s turned the SDK's "
                     f"record of each off (it costs about 50 us a message)") if unattributed else ""
            log.warning("foxglove: bad client messages not logged (at most one line per client "
                        "per %g s): %s%s%s", self.interval_s, shown, more, flood)

    def install(self) -> None:
        """Put the filter and the flood check on the SDK's WebSocket loggers (idempotent)."""
        for name in SDK_WEBSOCKET_LOGGERS:
            lg = logging.getLogger(name)
            lg.addFilter(self)
            lg.isEnabledFor = functools.partial(self.is_enabled_for, lg)  # type: ignore[method-assign]


CLIENT_ERRORS = ClientErrors()  # one per process: the SDK's loggers are the process's
