"""The simulation drivers' rigs for the conformance suite (:mod:`hal.testing`): the simulated arm
is its own device (what it commands is its servos' command in effect), and the cameras need
only a scene."""

from __future__ import annotations

import numpy as np

from hal import ArmInfo

SCENE = "paper-planar4"
# four joints, one of them continuous (it wraps), with unequal velocity limits
ARM = ArmInfo("conformance4", ("j1", "j2", "j3", "j4"), np.array([-np.pi, -2.5, -2.5, -2.5]),
              np.array([np.pi, 2.5, 2.5, 2.5]), np.array([1.0, 1.5, 2.0, 2.5]))


class ArmRig:
    """:class:`hal.testing.arm.ArmRig` for :class:`~drivers.pa10_sim.SimArm` (and its
    subclasses): nothing outside the driver; the suite's fault injections act on its servos."""

    arm = ARM
    config = {"time_constant_s": 0.005}
    rate_hz = 100.0

    def commanded(self, driver) -> np.ndarray:
        return driver.last_command.copy()

    def silence(self, driver) -> None:
        with driver._lock:
            driver._t_stall = driver._clock()  # stall_after_s, from now: read() repeats its last sample

    def poison(self, driver) -> bool:
        with driver._lock:
            driver._q = driver._q.copy()
            driver._q[0] = np.nan  # an encoder that gives up
        return True

    def fault(self, driver) -> bool:
        with driver._lock:
            driver._t_fault = driver._clock()  # fault_after_s, due now: a servo fault
        return True

    def close(self) -> None:
        pass


class CameraRig:
    """:class:`hal.testing.camera.CameraRig` for the scene and the simulated camera: the scene
    the daemon would give."""

    config = {"scene": SCENE}

    def close(self) -> None:
        pass


def arm_rig(_work) -> ArmRig:
    return ArmRig()


def camera_rig(_work) -> CameraRig:
    return CameraRig()
