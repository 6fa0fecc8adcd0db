"""Test rig for the CAN driver: the three buses as one interface (a new connection to the same
bus per call), a python-can-remote hub on a free loopback port, an independent monitor that
decodes every frame with its own copy of the DBC, and a cycle loop on absolute deadlines."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools
import numpy as np

from drivers.pa10_can.protocol import close_bus, open_bus

ROOT = Path(__file__).resolve().parent.parent
DBC = ROOT / "drivers" / "pa10_can" / "pa10.dbc"
HAS_VCAN = Path("/sys/class/net/vcan0").exists()
RT_PRIORITY = 10  # SCHED_FIFO of the rig's cycle loop, receive threads and hub: above any load
NO_VCAN = ("no vcan0 on this machine: its kernel has no SocketCAN (SPEC section 6); the same test "
           "bodies run where `ip link add dev vcan0 type vcan && ip link set up vcan0` works")


def fifo(priority: int = RT_PRIORITY) -> None:
    """This thread (or a child process, before exec) on SCHED_FIFO where permitted, as the daemon's
    control thread: a loaded machine cannot then delay the rig's cycles or its receive threads
    long enough to look like a bus fault."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        pass


def in_fifo_thread(fn, *args):
    """``fn(*args)`` in a SCHED_FIFO thread (threads it starts inherit it); its result."""
    out: list = []

    def run():
        fifo()
        out.append(fn(*args))
    t = threading.Thread(target=run)
    t.start()
    t.join()
    return out[0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Hub:
    """``python -m can_remote`` on 127.0.0.1 and a free port, in its own process."""

    def __init__(self):
        self.port = free_port()
        self.url = f"ws://127.0.0.1:{self.port}/"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0",
             "-H", "127.0.0.1", "-p", str(self.port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=fifo)
        t_end = time.monotonic() + 15
        while True:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > t_end:
                    self.kill()
                    raise RuntimeError(f"the can_remote hub did not start on port {self.port}")
                time.sleep(0.05)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)


@dataclass
class BusEnv:
    """One bus: ``config()`` is a new connection's mapping for ``can.Bus(**mapping)``."""

    kind: str
    hub: Hub | None = None
    # no trailing digits: BLF takes a channel name's trailing number as the channel (uint16)
    channel: str = field(default_factory=lambda: f"test-{uuid.uuid4().hex[:8]}-bus")

    def config(self) -> dict:
        if self.kind == "virtual":
            return {"interface": "virtual", "channel": self.channel}
        if self.kind == "remote":
            return {"interface": "remote", "channel": self.hub.url, "bitrate": 1_000_000}
        return {"interface": "socketcan", "channel": "vcan0"}

    def take_away(self, driver) -> None:
        """The bus goes away under the driver: the hub is killed; a virtual or SocketCAN bus is
        closed under it."""
        if self.kind == "remote":
            self.hub.kill()
        else:
            driver._bus.shutdown()


class Monitor(can.Listener):
    """An independent client of the bus: every frame with its receive time (monotonic),
    decoded with its own cantools database (physical values: rad, rad/s)."""

    def __init__(self, bus_config: dict):
        self.db = cantools.database.load_file(str(DBC))
        self.frames: list[tuple[float, int, str | None, dict]] = []
        self.error: Exception | None = None
        self.bus = open_bus(bus_config)
        self.notifier = can.Notifier(self.bus, [self], timeout=0.1)

    def on_message_received(self, m: can.Message) -> None:
        try:
            msg = self.db.get_message_by_frame_id(m.arbitration_id)
            self.frames.append((time.monotonic(), m.arbitration_id, msg.name,
                                msg.decode(bytes(m.data), decode_choices=False)))
        except Exception:  # noqa: BLE001 - not ours or malformed: kept undecoded
            self.frames.append((time.monotonic(), m.arbitration_id, None, {}))

    def on_error(self, exc: Exception) -> None:
        self.error = exc
        time.sleep(0.05)  # a bus that is gone: do not spin

    def named(self, prefix: str) -> list[tuple[float, int, str, dict]]:
        return [f for f in self.frames if f[2] and f[2].startswith(prefix)]

    def close(self) -> None:
        self.notifier.stop(1.0)
        close_bus(self.bus)


def cycle(driver, n: int, qdot, rate_hz: float, each=None):
    """Up to ``n`` cycles of read() then write(qdot) on absolute deadlines, in a SCHED_FIFO
    thread; ``each(k)`` runs before cycle k; ``qdot`` may be a function of k. Returns (cycles
    done, the exception that ended it or None)."""
    return in_fifo_thread(_cycle, driver, n, qdot, rate_hz, each)


def _cycle(driver, n, qdot, rate_hz, each):
    period = 1.0 / rate_hz
    t = time.monotonic()
    for k in range(n):
        if each is not None:
            each(k)
        try:
            driver.read()
            driver.write(np.asarray(qdot(k) if callable(qdot) else qdot, dtype=float))
        except Exception as e:  # noqa: BLE001 - the test looks at what it was
            return k, e
        t += period
        time.sleep(max(0.0, t - time.monotonic()))
    return n, None


def sim_process(config: Path, *options: str) -> subprocess.Popen:
    """``pa10-servo-sim --config FILE OPTIONS`` in its own process, returned once it is on the
    bus (its first line on stderr); stdout then holds its JSON summary."""
    exe = Path(sys.executable).with_name("pa10-servo-sim")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "drivers.pa10_can.servo_sim"]
    proc = subprocess.Popen([*cmd, "--config", str(config),
                             "--robot", str(ROOT / "config" / "robots" / "pa10.yaml"),
                             "--priority", str(RT_PRIORITY), *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    ready, _, _ = select.select([proc.stderr], [], [], 30.0)
    line = proc.stderr.readline() if ready else ""
    if "axes on" not in line:
        proc.kill()
        raise RuntimeError(f"pa10-servo-sim did not start: {line!r}")
    return proc
