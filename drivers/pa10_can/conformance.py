"""The CAN driver's rig for the conformance suite (:mod:`hal.testing`): python-can's ``virtual``
bus in this process, the servo simulator on it, and a listener of its own that reads what the
driver commands from the frames on the bus (the last command of each axis; a STOP, a command
without brake release or dead-man, is zero), never from the servo's state (whose watchdog
would brake an arm the driver forgot to stop)."""

from __future__ import annotations

import threading
import uuid

import can
import numpy as np

from hal import ArmInfo

from . import protocol as p
from .servos import ServoSim

ARM = ArmInfo("pa10", p.AXES, np.full(p.N_AXES, -3.0), np.full(p.N_AXES, 3.0),
              np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0]))
RATE_HZ = 50.0
# a loaded machine stalls for tens of ms: the watchdogs at 20 (servo) and 10 (driver) cycles
# keep a stall from passing for a silent device; the suite's own silence still shows in 0.2 s
WATCHDOG_CYCLES = 20
MISSING_CYCLES = 10


class _Commands(can.Listener):
    """The speed each axis was last commanded on the bus (rad/s)."""

    def __init__(self):
        self.codec = p.codec()
        self.speed = np.zeros(p.N_AXES)
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        i = msg.arbitration_id
        try:
            if i == p.CONTROL_ID and self.codec.decode_control(msg.data)[0] == p.CTRL_STOP:
                with self.lock:
                    self.speed[:] = 0.0
            elif i in p.CMD_IDS:
                j = i - p.CMD_BASE_ID
                mode, _, counts, _, _ = self.codec.decode_command(j, msg.data)
                moving = mode & p.MODE_RUN == p.MODE_RUN
                with self.lock:
                    self.speed[j] = counts / p.SPEED_COUNTS_PER_RAD_S if moving else 0.0
        except Exception:  # noqa: BLE001 - not a frame of the protocol: not a command
            pass


class ArmRig:
    """:class:`hal.testing.arm.ArmRig` for :class:`~drivers.pa10_can.Pa10CanDriver`."""

    arm = ARM
    rate_hz = RATE_HZ

    def __init__(self):
        bus = {"interface": "virtual", "channel": f"conformance-{uuid.uuid4().hex[:8]}-bus"}
        self.config = {"bus": bus, "status_missing_cycles": MISSING_CYCLES}
        self.sim = ServoSim(bus, ARM.lower_rad, ARM.upper_rad, ARM.vmax_rad_s,
                            watchdog_cycles=WATCHDOG_CYCLES).start()
        self.commands = _Commands()
        self.bus = p.open_bus(bus)
        self.notifier = can.Notifier(self.bus, [self.commands], timeout=0.1)

    def commanded(self, driver) -> np.ndarray:
        with self.commands.lock:
            return self.commands.speed.copy()

    def silence(self, driver) -> None:
        self.sim.mute()

    def poison(self, driver) -> bool:
        return False  # the wire carries integer counts: no NaN can come from the servo

    def fault(self, driver) -> bool:
        self.sim.raise_alarm(2)  # an amplifier alarm on axis S3: every axis brakes
        return True

    def close(self) -> None:
        self.notifier.stop(1.0)
        p.close_bus(self.bus)
        self.sim.close()


def arm_rig(_work) -> ArmRig:
    return ArmRig()
