"""What the control process and the control thread share: the arm driver's start-up and
shutdown, and the start-up's error (with the daemon's exit code)."""

from __future__ import annotations

import logging

import numpy as np

import hal
from hal import ArmDriver, HalError, Lifecycle

from ..errors import AmsipError
from .exits import Exit

log = logging.getLogger("amsipd")


class StartError(AmsipError):
    """The control side did not start: ``code`` the daemon's exit code (:class:`Exit`)."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = int(code)
        self.driver: ArmDriver | None = None  # a driver that was constructed, to shut down


def start_driver(cfg, arm, q_start: np.ndarray) -> ArmDriver:
    """The arm driver of ``cfg.driver``, told the control rate (:class:`hal.Clocked`), placed
    at ``q_start`` when it can be and the configuration does not place it
    (:class:`hal.Placeable`), configured and activated. Raises StartError (exit 3) naming the
    driver; the driver, if it was constructed, is the error's ``driver`` (to shut it down)."""
    name = cfg.driver.name
    try:
        driver = hal.start_arm(name, arm, cfg.driver.config, rate_hz=cfg.loop.control_rate_hz,
                               initial_q_rad=np.array(q_start, float))
    except (HalError, AmsipError) as e:
        err = StartError(Exit.DRIVER_START, f"driver {name} did not start: {e}")
        err.driver = getattr(e, "driver", None)  # hal.start_arm shut it down already
        raise err from None
    return driver


def shutdown_driver(driver: ArmDriver, name: str) -> None:
    """Deactivate (when active) and shut down; each failure is a line, never raised."""
    for step in ("deactivate", "shutdown"):
        try:
            if step != "deactivate" or driver.state is Lifecycle.ACTIVE:
                getattr(driver, step)()
        except HalError as e:
            log.error("driver %s: %s failed: %s", name, step, e)
