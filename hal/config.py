"""A driver's configuration, checked the same way by every driver: the unknown-key check (one
function, one message) and the start-up that turns a driver's name and its mapping into a
driver, with every error naming where the mapping came from (the file and the section).

The start-up is what the daemon, ``amsipd check-config`` and :mod:`hal.testing` all do: look the
driver up by entry point, construct it (its constructor checks its config), tell a
:class:`~hal.arm.Clocked` driver the control rate and put a :class:`~hal.arm.Placeable` one at
its start shape (unless the config gives ``initial_q_rad``), then, for :func:`start_arm`,
configure and activate it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from .arm import ArmDescription, ArmDriver, Clocked, Placeable
from .camera import CameraDriver
from .faults import DriverConfigError, DriverFault, HalError
from .registry import load_driver
from .text import foreign


def check_keys(device: str, config: Mapping[str, Any], allowed: Iterable[str],
               ignored: Iterable[str] = ()) -> None:
    """Refuse a key of ``config`` that is neither in ``allowed`` nor in ``ignored`` (keys the
    daemon adds, such as a camera's ``scene``).

    Raises: DriverConfigError ``DEVICE: unknown config key(s) K1, K2 (allowed: A, B, ...)``,
    the unknown keys sorted and made fit for one line (they come from a file), the allowed ones
    in their own order.
    """
    allowed = list(allowed)
    known = set(allowed) | set(ignored)
    unknown = sorted(foreign(k, 80) for k in config if k not in known)
    if unknown:
        raise DriverConfigError(device, f"unknown config key(s) {', '.join(unknown)} "
                                f"(allowed: {', '.join(allowed)})")


def located(error: HalError, source: str | None) -> HalError:
    """``error`` (a copy of the same class) with ``source`` (``FILE: section``) in front of its
    message and its device; ``error`` itself when ``source`` is None."""
    if not source:
        return error
    out = type(error).__new__(type(error))  # not copy.copy: it calls __init__ with args alone
    out.__dict__.update(error.__dict__)
    out.args = (f"{source}: {error}",)
    if isinstance(error, DriverFault):
        out.device = f"{source}: {error.device}"
    return out


def _construct(what: str, kind: type, driver: str | type, source: str | None, make):
    """``make(cls)`` for ``driver`` (a registered name or a class); every error a HalError
    located at ``source``."""
    label = driver if isinstance(driver, str) else getattr(driver, "__name__", repr(driver))
    try:
        cls = load_driver(driver, kind) if isinstance(driver, str) else driver
        return make(cls)
    except HalError as e:
        raise located(e, source) from e
    except Exception as e:  # a driver's own bug or a layer above's error: one line, still located
        raise located(DriverFault(f"{what} {label}", f"construction failed: {type(e).__name__}: "
                                  f"{foreign(e, 400)}", "fix the driver's config, or report "
                                  "the driver's bug"), source) from e


def arm_driver(driver: str | type, arm: ArmDescription, config: Mapping[str, Any], *,
               rate_hz: float | None = None, initial_q_rad=None,
               source: str | None = None) -> ArmDriver:
    """An UNCONFIGURED arm driver: ``driver`` (an entry-point name or an ArmDriver class)
    constructed on ``arm`` and ``config``; a :class:`Clocked` one told ``rate_hz`` (when given),
    a :class:`Placeable` one put at ``initial_q_rad`` (when given and the config has no
    ``initial_q_rad`` of its own). Nothing is opened.

    Raises: HalError (DriverConfigError for a bad name or config) whose message starts with
    ``source`` (e.g. ``daemon.yaml: driver.config``).
    """
    def make(cls):
        d = cls(arm, dict(config))
        try:
            if rate_hz is not None and isinstance(d, Clocked):
                d.set_control_rate(rate_hz)
            if initial_q_rad is not None and isinstance(d, Placeable) and "initial_q_rad" not in config:
                d.set_initial(initial_q_rad)
        except BaseException:
            d.shutdown()
            raise
        return d
    return _construct("arm driver", ArmDriver, driver, source, make)


def start_arm(driver: str | type, arm: ArmDescription, config: Mapping[str, Any], *,
              rate_hz: float | None = None, initial_q_rad=None,
              source: str | None = None) -> ArmDriver:
    """:func:`arm_driver`, then ``configure()`` and ``activate()``: an ACTIVE driver. One that
    fails to come up is shut down (its bus or session closed) before the error is raised.

    Raises: as :func:`arm_driver`; the driver's DriverFault, located at ``source``, with the
    driver that did not come up as its ``driver`` attribute (shut down: its state says how it
    ended).
    """
    d = arm_driver(driver, arm, config, rate_hz=rate_hz, initial_q_rad=initial_q_rad, source=source)
    try:
        d.configure()
        d.activate()
    except HalError as e:
        _quietly(d.shutdown)
        err = located(e, source)
        err.driver = d
        raise err from e
    except BaseException:
        _quietly(d.shutdown)
        raise
    return d


def camera_driver(driver: str | type, config: Mapping[str, Any], *,
                  source: str | None = None) -> CameraDriver:
    """A camera driver (not started): ``driver`` (an entry-point name or a CameraDriver class)
    constructed on ``config``. Raises: as :func:`arm_driver`."""
    return _construct("camera driver", CameraDriver, driver, source, lambda cls: cls(dict(config)))


def _quietly(fn) -> None:
    try:
        fn()
    except Exception:  # noqa: BLE001 - the start-up's own error is the one raised
        pass
