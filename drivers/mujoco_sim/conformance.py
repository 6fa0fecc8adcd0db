"""The MuJoCo driver's rig for the conformance suite (:mod:`hal.testing`): the arm of a paper
scene in its own physics; what the device is commanded is the command the physics steps give
its servos (the driver's ``_cmd``)."""

from __future__ import annotations

import numpy as np

from amsipd.core.world import load_world

SCENE = "paper-planar4"


class ArmRig:
    """:class:`hal.testing.arm.ArmRig` for :class:`~drivers.mujoco_sim.MujocoArm`; contacts are
    counted, not faults (the suite moves the arm without looking at the workpiece)."""

    config = {"scene": SCENE, "on_contact": "count"}
    rate_hz = 100.0

    def __init__(self):
        self.arm = load_world(SCENE).arm

    def commanded(self, driver) -> np.ndarray:
        with driver._lock:
            return driver._cmd.copy()

    def silence(self, driver) -> None:
        """The physics thread ends: the newest sample stays the last step's."""
        driver._halt = True
        if driver._thread is not None:
            driver._thread.join(1.0)

    def poison(self, driver) -> bool:
        """A NaN velocity in MuJoCo's state (the driver must not hand on what MuJoCo makes of it)."""
        with driver._lock:
            driver.data.qvel[driver.built.dof_adr[0]] = np.nan
        return True

    def fault(self, driver) -> bool:
        """The next physics step fails (as a MuJoCo error would)."""
        servo = driver.servo

        def failing(_data):
            raise RuntimeError("a step MuJoCo refused (the suite's)")
        servo.apply = failing
        return True

    def close(self) -> None:
        pass


def arm_rig(_work) -> ArmRig:
    return ArmRig()
