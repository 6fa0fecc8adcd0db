"""systemd's notify protocol (sd_notify(3)): READY=1, WATCHDOG=1, STATUS=, STOPPING=1, RELOADING=1.

A datagram on the AF_UNIX socket named by $NOTIFY_SOCKET (an abstract socket when it starts with
'@'). Without $NOTIFY_SOCKET every call is a no-op, so the daemon runs the same in a terminal.
"""

from __future__ import annotations

import os
import socket
import time


class Notifier:
    def __init__(self, env=None):
        env = os.environ if env is None else env
        path = env.get("NOTIFY_SOCKET", "")
        self.address = ("\0" + path[1:]) if path.startswith("@") else path
        self.sock = None
        if self.address:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            # never block: WATCHDOG=1 goes out from the main thread, and a receiver that stops
            # reading fills the queue (net.unix.max_dgram_qlen, often 10) after a few seconds; a
            # lost ping is better than a supervisor stuck in sendto
            self.sock.setblocking(False)
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        ours = not pid or pid == str(os.getpid())
        self.watchdog_s = int(usec) / 1e6 if usec.isdigit() and int(usec) > 0 and ours else None

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def send(self, *fields: str) -> None:
        """Send one datagram of newline-separated ``KEY=value`` fields without blocking (errors,
        a full queue included, are swallowed: telling systemd must never take the daemon down
        or hold up the control loop)."""
        if self.sock is None:
            return
        try:
            self.sock.sendto("\n".join(fields).encode(), self.address)
        except OSError:
            pass

    def ready(self, status: str = "") -> None:
        self.send("READY=1", *([f"STATUS={status}"] if status else []))

    def watchdog(self) -> None:
        self.send("WATCHDOG=1")

    def status(self, text: str) -> None:
        self.send(f"STATUS={text}")

    def stopping(self) -> None:
        self.send("STOPPING=1")

    def reloading(self) -> None:
        self.send("RELOADING=1", f"MONOTONIC_USEC={time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000}")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
