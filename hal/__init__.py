"""The hardware abstraction: the arm description a driver is given, the arm and camera driver
contracts, joint-state and frame snapshots, the HAL's own faults and the driver registry
(entry-point group ``amsipd.drivers``).

Standard library and numpy only: a driver package depends on this and on nothing of amsipd's.
"""

from .arm import (
    STATUS_COMM_TIMEOUT,
    STATUS_LIMIT_NEG,
    STATUS_LIMIT_POS,
    STATUS_SERVO_OFF,
    STATUS_VELOCITY_LIMIT,
    ArmDescription,
    ArmDriver,
    ArmInfo,
    JointState,
    Lifecycle,
    Placeable,
)
from .camera import CameraDriver, Frame, ViewHint
from .faults import (
    CommunicationTimeout,
    DriverConfigError,
    DriverFault,
    HalError,
    LimitFault,
    NotActiveError,
)
from .registry import GROUP, available, load_driver

__all__ = [
    "STATUS_COMM_TIMEOUT", "STATUS_LIMIT_NEG", "STATUS_LIMIT_POS", "STATUS_SERVO_OFF",
    "STATUS_VELOCITY_LIMIT", "ArmDescription", "ArmDriver", "ArmInfo", "JointState", "Lifecycle",
    "Placeable", "CameraDriver", "Frame", "ViewHint", "CommunicationTimeout", "DriverConfigError",
    "DriverFault", "HalError", "LimitFault", "NotActiveError", "GROUP", "available",
    "load_driver",
]
