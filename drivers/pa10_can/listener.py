"""The receive side of the ``pa10_can`` driver: the python-can Notifier's listener
(:class:`StatusListener`), which the driver reads and raises from.
"""

from __future__ import annotations

import threading
import time

import can

from . import protocol as p

REJECTS = ("bad_frame", "unknown_id", "out_of_range", "stale", "foreign_controller", "foreign_status",
           "decode_error")
CONTROLLER_IDS = frozenset(p.CONTROLLER_IDS)


class StatusListener(can.Listener):
    """The Notifier's listener: the newest valid status of each axis with its receive time
    (``latest[j] = (monotonic s, Status)``, replaced whole: safe to read from any thread), and a
    count of every frame by what became of it (``counts``). It never blocks and never raises.

    A frame that only a second node can have sent is recorded in ``intrusion`` (the first one,
    in words: its id and data in hex, the axis, the cycle) for the driver to raise: any frame on
    the controller's ids (a python-can bus never gives a node its own frames), and on a status id
    a frame that is not a classic 8-byte data frame, a status answering a sync this driver has not
    sent, or a second status of one axis answering the same sync."""

    def __init__(self, lower_counts, upper_counts, speed_max_counts, sink=None):
        self.codec = p.codec()
        self.lo, self.hi, self.smax = lower_counts, upper_counts, speed_max_counts
        self.latest: list[tuple[float, p.Status] | None] = [None] * p.N_AXES
        self.counts = dict.fromkeys(("status", *REJECTS), 0)
        self.error: BaseException | None = None
        self.sync_sent = -1  # the counter of the last sync sent (expect() before sending it)
        self.sink = sink  # a bus log's queue, or None
        self.session = 0  # the driver's session (for the intrusion message)
        self.cycle = 0  # the driver's write() cycles since activation (for the intrusion message)
        self.intrusion: str | None = None  # the first frame of a second node, in words
        self.intrusion_cycle: int | None = None  # ``cycle`` when it came
        self._cv = threading.Condition()
        self._asked = bytearray(256)  # 1: this driver has sent a sync with this counter
        self._answered = bytearray(256)  # per sync counter, bit j: axis j answered it
        self._first = bytearray(256 * p.N_AXES * 8)  # that answer's data (for the message)

    def on_message_received(self, msg: can.Message) -> None:
        if self.sink is not None:
            self.sink.put(msg)
        try:
            kind = self._take(msg)
        except Exception:  # noqa: BLE001 - a frame must never stop the receive thread
            kind = "decode_error"
        self.counts[kind] += 1

    def on_error(self, exc: Exception) -> None:
        """The bus failed under the Notifier (a closed bus, a hub that went away): kept for the
        driver to raise; the short sleep keeps a dead bus from spinning the receive thread."""
        if self.error is None:
            self.error = exc
        time.sleep(0.05)

    def _take(self, msg: can.Message) -> str:
        if msg.is_error_frame or msg.is_extended_id:
            return "bad_frame"  # a bus error, or an id space this protocol does not use
        i = msg.arbitration_id
        if i in CONTROLLER_IDS:
            return self._intruder("foreign_controller", msg, self._command_why(msg))
        j = i - p.STATUS_BASE_ID
        if not 0 <= j < p.N_AXES:
            return "unknown_id"
        if msg.is_remote_frame or msg.is_fd or msg.dlc != 8 or len(msg.data) != 8:
            return self._intruder("foreign_status", msg, "a status the servo never sends (it sends "
                                  "classic data frames of 8 bytes)")
        st = self.codec.decode_status(j, msg.data)
        e, bit = st.echo, 1 << j
        if not self._asked[e]:
            return self._intruder("foreign_status", msg, f"axis {p.AXES[j]} answering sync "
                                  f"0x{e:02X}, which this driver has not sent")
        at = (e * p.N_AXES + j) * 8
        if self._answered[e] & bit:
            first = " ".join(f"{b:02X}" for b in self._first[at:at + 8])
            return self._intruder("foreign_status", msg, f"a second status of axis {p.AXES[j]} "
                                  f"answering sync 0x{e:02X} (the first: {first})")
        self._answered[e] |= bit
        self._first[at:at + 8] = msg.data
        if not self.lo[j] <= st.angle <= self.hi[j] or abs(st.speed) > self.smax[j]:
            return "out_of_range"
        sent = self.sync_sent
        age = (sent - e) & 0xFF
        prev = self.latest[j]
        if age >= 128 or (prev is not None and age >= (sent - prev[1].echo) & 0xFF):
            return "stale"  # answers no recent sync of ours, or no newer one than the status kept
        with self._cv:
            self.latest[j] = (time.monotonic(), st)
            if prev is None or self._answered[e] == p.ALL_AXES_MASK:  # a waiter may be done
                self._cv.notify_all()
        return "status"

    def _command_why(self, msg: can.Message) -> str:
        data = msg.data or b""
        if msg.arbitration_id in p.CMD_IDS and len(data) >= 4:
            return (f"a command to axis {p.AXES[msg.arbitration_id - p.CMD_BASE_ID]} (alive "
                    f"{data[2]}, session 0x{data[3]:02X}; ours 0x{self.session:02X}) that this "
                    "driver did not send")
        return "a controller's frame that this driver did not send"

    def _intruder(self, kind: str, msg: can.Message, why: str) -> str:
        """Record the first frame of a second node (built once: the rest are counted only)."""
        if self.intrusion is None:
            self.intrusion_cycle = self.cycle
            sync = f"sync 0x{self.sync_sent:02X}" if self.sync_sent >= 0 else "no sync"
            self.intrusion = (f"a second node is on the bus: it sent {p.frame_text(msg)}: {why} "
                              f"(in cycle {self.cycle} after activation, after {sync} of ours)")
            with self._cv:
                self._cv.notify_all()
        return kind

    def expect(self, k: int) -> None:
        """Sync ``k`` is about to be sent: no axis has answered it yet."""
        self._answered[k] = 0
        self._asked[k] = 1
        self.sync_sent = k

    def wait(self, done, timeout_s: float) -> bool:
        """Wait until ``done(latest)`` holds, at most ``timeout_s`` (and no longer once a second
        node was seen: the caller raises it)."""
        with self._cv:
            return self._cv.wait_for(lambda: self.intrusion is not None or done(self.latest),
                                     timeout_s) and self.intrusion is None
