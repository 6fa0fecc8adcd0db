"""The hardware abstraction: the arm description a driver is given, the arm and camera driver
contracts, joint-state and frame snapshots, the HAL's own faults, the driver registry
(entry-point group ``amsipd.drivers``) and a driver's start-up and config check
(:mod:`hal.config`); the conformance suite every driver passes (:mod:`hal.testing`, loaded
only when run); what every layer needs against hostile input: foreign
text made fit for one log line (:mod:`hal.text`) and an image's size read from its header
before it is decoded (:mod:`hal.image_size`).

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
    Clocked,
    JointState,
    Lifecycle,
    Placeable,
    Summarized,
    checked_configuration,
    position_fault,
    VELOCITY_TOLERANCE,
    velocity_fault,
)
from .camera import CameraDriver, Frame, ViewHint
from .config import arm_driver, camera_driver, check_keys, located, start_arm
from .faults import (
    CommunicationTimeout,
    DriverConfigError,
    DriverFault,
    HalError,
    LimitFault,
    NotActiveError,
)
from .image_size import MAX_FILE_BYTES, MAX_PIXELS, ImageHeader, ImageRefused, check_image_file, read_header
from .registry import GROUP, available, load_driver
from .text import OneLineFormatter, foreign, log_to_stderr, one_line

__all__ = [
    "STATUS_COMM_TIMEOUT", "STATUS_LIMIT_NEG", "STATUS_LIMIT_POS", "STATUS_SERVO_OFF",
    "STATUS_VELOCITY_LIMIT", "ArmDescription", "ArmDriver", "ArmInfo", "Clocked", "JointState", "Lifecycle",
    "Placeable", "Summarized", "checked_configuration", "position_fault", "velocity_fault", "VELOCITY_TOLERANCE", "CameraDriver", "Frame", "ViewHint", "CommunicationTimeout", "DriverConfigError",
    "DriverFault", "HalError", "LimitFault", "NotActiveError", "GROUP", "available",
    "load_driver", "MAX_FILE_BYTES", "MAX_PIXELS", "ImageHeader", "ImageRefused", "check_image_file",
    "read_header", "OneLineFormatter", "foreign", "log_to_stderr", "one_line", "arm_driver",
    "camera_driver", "check_keys", "located", "start_arm",
]
