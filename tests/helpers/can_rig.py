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
import pytest

from drivers.pa10_can import Pa10CanDriver, ServoSim
from drivers.pa10_can import protocol as p
from drivers.pa10_can.protocol import close_bus, open_bus
from hal import ArmInfo

from canlib import HAS_VCAN, NO_VCAN, ROGUE_KINDS, ROGUE_SPEED_COUNTS, Rogue  # noqa: F401
from faultlib import free_port

from . import ROOT

DBC = ROOT / "drivers" / "pa10_can" / "pa10.dbc"
RT_PRIORITY = 10  # SCHED_FIFO of the rig's cycle loop, receive threads and hub: above any load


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
    decoded with its own cantools database (physical values: rad, rad/s), and its data."""

    def __init__(self, bus_config: dict):
        self.db = cantools.database.load_file(str(DBC))
        self.frames: list[tuple[float, int, str | None, dict, bytes]] = []
        self.error: Exception | None = None
        self.bus = open_bus(bus_config)
        self.notifier = can.Notifier(self.bus, [self], timeout=0.1)

    def on_message_received(self, m: can.Message) -> None:
        try:
            msg = self.db.get_message_by_frame_id(m.arbitration_id)
            self.frames.append((time.monotonic(), m.arbitration_id, msg.name,
                                msg.decode(bytes(m.data), decode_choices=False), bytes(m.data)))
        except Exception:  # noqa: BLE001 - not ours or malformed: kept undecoded
            self.frames.append((time.monotonic(), m.arbitration_id, None, {}, bytes(m.data)))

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


# --------------------------------------------------------------------------- the rig

RATE_HZ = 50.0  # test cycles: 3 missed cycles = 60 ms, clear of this shared machine's hiccups
Q0 = np.array([0.1, 0.4, -0.2, 0.8, 0.0, -0.5, 0.3])
MOVE = np.array([0.2, -0.1, 0.15, 0.0, 0.3, 0.0, -0.4])  # rad/s, inside every limit


@pytest.fixture(scope="module")
def arm(pa10):
    return ArmInfo.of(pa10.arm)


@pytest.fixture(scope="module")
def module_hub():
    hub = Hub()
    yield hub
    hub.kill()


@pytest.fixture(params=["virtual", "remote", "socketcan"])
def bus(request):
    if request.param == "socketcan" and not HAS_VCAN:
        pytest.skip(NO_VCAN)
    if request.param == "remote":
        return BusEnv("remote", request.getfixturevalue("module_hub"))
    return BusEnv(request.param)


@pytest.fixture(params=["virtual", "remote"])
def fault_bus(request):
    """The fault tests run on the virtual and the remote bus; "the hub goes away" kills a hub of
    the test's own."""
    if request.param == "remote":
        hub = Hub()
        yield BusEnv("remote", hub)
        hub.kill()
    else:
        yield BusEnv("virtual")


class Rig:
    """Servo simulator, driver and monitor on one bus; activated."""

    def __init__(self, bus: BusEnv, arm, activate=True, watchdog_cycles=3, **driver_config):
        self.bus = bus
        self.sim = in_fifo_thread(ServoSim(bus.config(), arm.lower_rad, arm.upper_rad, arm.vmax_rad_s, Q0,
                                           watchdog_cycles=watchdog_cycles).start)
        self.monitor = Monitor(bus.config())
        cfg = {"bus": bus.config(), "control_rate_hz": RATE_HZ, "rx_priority": RT_PRIORITY, **driver_config}
        self.driver = Pa10CanDriver(arm, cfg)
        self.driver.configure()
        if activate:
            self.driver.activate()

    def close(self):
        for f in (self.driver.shutdown, self.sim.close, self.monitor.close):
            try:
                f()
            except Exception:  # noqa: BLE001 - a bus taken away by the test
                pass

    def settle(self, s=0.15):
        time.sleep(s)

    def assert_nothing_moves(self, bus_up=True, ignore=frozenset()):
        """The servo is braked and at rest; on the bus, a STOP after the last moving command
        and every axis's last command at zero speed with its brake engaged (frames in
        ``ignore``, (id, data) pairs, are left out: a rogue's)."""
        t_end = time.monotonic() + 1.0
        while not self.sim.snapshot()["braked"] and time.monotonic() < t_end:
            time.sleep(0.01)
        snap = self.sim.snapshot()
        assert snap["braked"], snap
        assert not any(snap["qdot"]), snap["qdot"]
        if not bus_up:
            return
        frames = [f for f in self.monitor.frames if (f[1], f[4]) not in ignore]
        moving = [i for i, f in enumerate(frames) if f[2] and f[2].startswith("PA10_Cmd")
                  and (f[3]["SpeedCmd"] != 0 or f[3]["BrakeRelease"])]
        stops = [i for i, f in enumerate(frames) if f[2] == "PA10_Control"
                 and f[3]["ControlCommand"] == p.CTRL_STOP]
        assert stops and (not moving or stops[-1] > moving[-1]), "no STOP after the last motion"
        for a in p.AXES:
            last = [f for f in frames if f[2] == f"PA10_Cmd_{a}"][-1][3]
            assert last["SpeedCmd"] == 0 and last["BrakeRelease"] == 0 and last["DeadMan"] == 0, (a, last)


# For tests that are not about the 3-cycle watchdogs: this VM stalls for 30-100 ms by itself, and
# at 100 Hz a 3-cycle watchdog (the servo's or the driver's) then trips in a test about something
# else (seen in full runs: the lifecycle, the rate and the angle-limit tests, once each). The
# watchdog tests keep the real 3 cycles.
STALL_TOLERANT = {"watchdog_cycles": 20, "status_missing_cycles": 20}


@pytest.fixture
def rig_factory(arm):
    rigs = []

    def make(bus, **kw):
        rigs.append(Rig(bus, arm, **kw))
        return rigs[-1]
    yield make
    for r in rigs:
        r.close()
