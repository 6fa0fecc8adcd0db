"""The HAL's own fault hierarchy: every problem a driver reports is a :class:`DriverFault` whose
message is ``DEVICE: what is wrong (what to do)``.

It derives from nothing of amsipd's (the HAL stands alone); the daemon catches :class:`HalError`.
"""

from __future__ import annotations


class HalError(Exception):
    """Base of every error the HAL and its drivers raise."""


class DriverFault(HalError):
    """A device problem. ``device`` names the driver; the message is
    ``DEVICE: what is wrong (what to do)``."""

    default_advice = "check the device, then shut the driver down and start it again"

    def __init__(self, device: str, problem: str, advice: str | None = None):
        self.device = device
        self.problem = problem
        self.advice = advice or self.default_advice
        super().__init__(f"{device}: {problem} ({self.advice})")


class DriverConfigError(DriverFault):
    """A driver's configuration is wrong (an unknown key, a bad value, an unknown driver)."""

    default_advice = "fix the driver configuration"


class NotActiveError(DriverFault):
    """A call the driver's current lifecycle state does not allow (e.g. write() when not ACTIVE)."""

    default_advice = "bring the driver to the needed state first"


class LimitFault(DriverFault):
    """A joint reached a position limit or was commanded beyond its velocity limit.

    ``joint`` names the joint (None if unknown); ``status`` holds its STATUS_* bits.
    """

    default_advice = "keep commands inside the joint limits; restart the driver to clear the alarm"

    def __init__(self, device: str, problem: str, advice: str | None = None, *,
                 joint: str | None = None, status: int = 0):
        self.joint = joint
        self.status = status
        super().__init__(device, problem, advice)


class CommunicationTimeout(DriverFault):
    """The servo missed commands (its watchdog braked the arm) or stopped answering."""

    default_advice = "check the bus and the cycle rate, then restart the driver"
