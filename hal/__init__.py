"""The hardware abstraction: arm and camera driver contracts, joint-state and frame snapshots,
driver faults and the driver registry (entry-point group ``amsipd.drivers``)."""

from .arm import (
    STATUS_COMM_TIMEOUT,
    STATUS_LIMIT_NEG,
    STATUS_LIMIT_POS,
    STATUS_SERVO_OFF,
    STATUS_VELOCITY_LIMIT,
    ArmDriver,
    CommunicationTimeout,
    DriverConfigError,
    DriverFault,
    JointState,
    Lifecycle,
    LimitFault,
    NotActiveError,
)
from .camera import CameraDriver, Frame
from .registry import BUILTIN, available, load_driver

__all__ = [
    "STATUS_COMM_TIMEOUT", "STATUS_LIMIT_NEG", "STATUS_LIMIT_POS", "STATUS_SERVO_OFF",
    "STATUS_VELOCITY_LIMIT", "ArmDriver", "CommunicationTimeout", "DriverConfigError",
    "DriverFault", "JointState", "Lifecycle", "LimitFault", "NotActiveError", "CameraDriver",
    "Frame", "BUILTIN", "available", "load_driver",
]
