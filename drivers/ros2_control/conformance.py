"""The ros2_control driver's rig for the conformance suite (:mod:`hal.testing`): a Zenoh router on
a free loopback port (rmw_zenohd's stand-in, multicast scouting off) and the stand-in robot, in
this process; what the driver commands is the robot's last command as it received it."""

from __future__ import annotations

import socket

import numpy as np

from hal import ArmInfo

from .robot import StandInRobot
from .router import router_config

NAMES = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
ARM = ArmInfo("pa10", NAMES, np.full(7, -3.0), np.full(7, 3.0), np.array([1, 1, 1, 1, 2, 2, 2.0]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ArmRig:
    """:class:`hal.testing.arm.ArmRig` for :class:`~drivers.ros2_control.Ros2ControlDriver`."""

    arm = ARM
    rate_hz = 100.0

    def __init__(self):
        import zenoh

        endpoint = f"tcp/127.0.0.1:{_free_port()}"
        self.router = zenoh.open(router_config(endpoint))
        self.config = {"router": endpoint, "configure_timeout_s": 2.0}
        self.robot = StandInRobot(NAMES, ARM.lower_rad, ARM.upper_rad, np.zeros(7), router=endpoint,
                                  time_constant_s=0.005)
        self.robot.start()

    def commanded(self, driver) -> np.ndarray:
        commands = self.robot.commands
        return commands[-1][1].copy() if commands else np.zeros(ARM.n)

    def silence(self, driver) -> None:
        self.robot.mute()

    def poison(self, driver) -> bool:
        with self.robot._lock:
            self.robot.q[0] = np.nan  # an encoder that gives up: the robot publishes it
        return True

    def fault(self, driver) -> bool:
        return False  # a JointGroupVelocityController reports no faults of its own

    def close(self) -> None:
        self.robot.close()
        self.router.close()


def arm_rig(_work) -> ArmRig:
    return ArmRig()
