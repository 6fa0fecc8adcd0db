"""The arm checks: what :class:`hal.ArmDriver`'s contract (``hal/arm.py``) promises the daemon,
checked on a driver over its rig. Each check takes the driver class and a fresh rig and raises
:class:`~hal.testing.Failed` saying what the driver did; "zeros" are read at the device (the
rig's :meth:`ArmRig.commanded`: the simulator's command in effect, the frames on the bus, the
stand-in robot's last command), never from the driver's own account of itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from ..arm import STATUS_SERVO_OFF, STATUS_VELOCITY_LIMIT, VELOCITY_TOLERANCE, ArmDescription, Lifecycle
from ..config import arm_driver
from ..faults import DriverConfigError, DriverFault, LimitFault, NotActiveError
from . import Failed

SOURCE = "conformance.yaml: driver.config"  # where the suite says the driver's mapping came from
NO_SUCH_KEY = "conformance_no_such_key"
SETTLE_S = 1.0  # the longest the device may take to show a command the driver sent (a loaded machine)
STALE_AFTER_S = 1.0  # silence this long must show: a fault, or a sample time that stopped
STALE_SLACK_S = 0.3  # a sample may be this much newer than the silence (in flight, or a stall)
FAULT_WITHIN_S = 2.0  # a non-finite state must fault within this


class ArmRig(Protocol):
    """What an arm driver supplies so the suite runs it without hardware.

    ``arm`` the description driven; ``config`` a mapping that runs on the rig; ``rate_hz`` the
    control rate the suite cycles at (a :class:`hal.Clocked` driver is told it, as the daemon
    tells its ``loop.control_rate_hz``).
    """

    arm: ArmDescription
    config: Mapping[str, Any]
    rate_hz: float

    def commanded(self, driver) -> np.ndarray:
        """The joint velocities (rad/s, (n,)) the device was last told, read at the device or
        on the wire (never from the driver's own state)."""

    def silence(self, driver) -> None:
        """The device stops answering from now on (its state is no longer updated)."""

    def poison(self, driver) -> bool:
        """The device's state carries a non-finite number from now on; False when it cannot
        (the wire carries integers): the suite then puts it into the driver's ``_read``."""

    def fault(self, driver) -> bool:
        """The device faults on its own now (a servo alarm, a failed physics step); False when
        it has no fault of its own to raise (the check is then not applicable)."""

    def close(self) -> None:
        """Stop what the rig started (the driver is shut down already)."""


# --------------------------------------------------------------------------- helpers


def _open(cls, rig: ArmRig, **extra):
    return arm_driver(cls, rig.arm, {**rig.config, **extra}, rate_hz=rig.rate_hz, source=SOURCE)


def _expect(kind, what: str, fn) -> BaseException:
    try:
        fn()
    except kind as e:
        return e
    except Exception as e:  # noqa: BLE001 - the wrong exception is a failure
        raise Failed(f"{what}: raised {type(e).__name__}: {e} (need {kind.__name__})") from e
    raise Failed(f"{what}: no {kind.__name__}")


def _state(d, want: Lifecycle, after: str) -> None:
    if d.state is not want:
        raise Failed(f"after {after} the driver is {d.state.value} (need {want.value})")


def _commanded(rig: ArmRig, d) -> np.ndarray:
    return np.asarray(rig.commanded(d), dtype=float).reshape(-1)


def _zeros(rig: ArmRig, d, after: str) -> None:
    """The device holds zero velocity within SETTLE_S of ``after``."""
    t_end = time.monotonic() + SETTLE_S
    while True:
        held = _commanded(rig, d)
        if held.shape == (rig.arm.n,) and not held.any():
            return
        if time.monotonic() > t_end:
            raise Failed(f"after {after} the device still holds {np.round(held, 4).tolist()} rad/s "
                         f"{SETTLE_S:g} s later (need zeros: the base class calls _stop(), which "
                         "must command zero velocity at once)")
        time.sleep(0.005)


def _cycle(d, rig: ArmRig, qdot, seconds: float, until=None) -> bool:
    """read() then write(qdot) at the rig's rate for ``seconds`` or until ``until()``."""
    period, t = 1.0 / rig.rate_hz, time.monotonic()
    t_end = t + seconds
    while time.monotonic() < t_end:
        d.read()
        d.write(qdot)
        if until is not None and until():
            return True
        t += period
        time.sleep(max(0.0, t - time.monotonic()))
    return until is None


def _motion(rig: ArmRig) -> np.ndarray:
    """A slow command: a fifth of every joint's limit, alternating in sign."""
    v = 0.2 * np.asarray(rig.arm.vmax_rad_s, dtype=float)
    v[1::2] *= -1.0
    return v


def _moving(cls, rig: ArmRig, qdot=None):
    """An ACTIVE driver that the device shows commanding ``qdot`` (default :func:`_motion`)."""
    qdot = _motion(rig) if qdot is None else qdot
    d = _open(cls, rig)
    d.configure()
    d.activate()
    tol = 1e-3 + 1e-3 * np.abs(qdot)
    if not _cycle(d, rig, qdot, 2.0, lambda: np.all(np.abs(_commanded(rig, d) - qdot) <= tol)):
        raise Failed(f"the device never showed the command {np.round(qdot, 4).tolist()} rad/s "
                     f"within 2 s of cycling write() (it holds {np.round(_commanded(rig, d), 4).tolist()}): "
                     "the rig's commanded() or the driver's write() is wrong")
    return d


def _faulted(rig: ArmRig, d, after: str, readable: bool = True) -> None:
    """What every fault ends in: ERROR, the fault recorded, zeros held, write() refused and
    (``readable``: the device still sends good states) read() still allowed."""
    _state(d, Lifecycle.ERROR, after)
    if not d.faults:
        raise Failed(f"after {after} the driver's faults are empty (need the fault's text)")
    _zeros(rig, d, after)
    _expect(NotActiveError, f"write() after {after}", lambda: d.write(np.zeros(rig.arm.n)))
    if not readable:
        return
    s = d.read()
    if s.state is not Lifecycle.ERROR or not s.status & STATUS_SERVO_OFF or not s.faults:
        raise Failed(f"after {after} read() gave state {s.state.value}, status 0x{s.status:04X}, "
                     f"faults {s.faults!r} (need error, STATUS_SERVO_OFF and the fault's text)")


# --------------------------------------------------------------------------- the checks


def unknown_key(cls, rig: ArmRig) -> str:
    """An unknown key in the config fails at construction, in one line naming the file and
    section, the key and the allowed keys (every key of a working config among them)."""
    e = _expect(DriverConfigError, f"construction with {NO_SUCH_KEY}: 1 in the config",
                lambda: _open(cls, rig, **{NO_SUCH_KEY: 1}))
    text = str(e)
    allowed = text.partition("(allowed:")[2]
    missing = [k for k in rig.config if k not in allowed]
    if "\n" in text or not text.startswith(f"{SOURCE}: ") or NO_SUCH_KEY not in text or \
            not allowed or missing:
        raise Failed(f"the message {text!r} must be one line starting {SOURCE!r}, naming "
                     f"{NO_SUCH_KEY} and '(allowed: ...)' with every allowed key"
                     + (f" (it leaves out {', '.join(missing)})" if missing else ""))
    return ""


def lifecycle(cls, rig: ArmRig) -> str:
    """unconfigured -> inactive -> active -> inactive -> finalized; read() in inactive, active
    and error, write() only in active; a transition out of order refused; stop() in every state."""
    n = rig.arm.n
    d = _open(cls, rig)
    try:
        _state(d, Lifecycle.UNCONFIGURED, "construction")
        d.stop()
        _expect(NotActiveError, "read() when unconfigured", d.read)
        _expect(NotActiveError, "write() when unconfigured", lambda: d.write(np.zeros(n)))
        _expect(DriverFault, "activate() when unconfigured", d.activate)
        _state(d, Lifecycle.UNCONFIGURED, "activate() refused")
        d.configure()
        _state(d, Lifecycle.INACTIVE, "configure()")
        s = d.read()
        if s.state is not Lifecycle.INACTIVE or not s.status & STATUS_SERVO_OFF or \
                s.q_rad.shape != (n,) or not math.isfinite(s.t_s):
            raise Failed(f"read() when inactive gave state {s.state.value}, status 0x{s.status:04X}, "
                         f"q {s.q_rad.shape} (need inactive, STATUS_SERVO_OFF, {n} angles)")
        _expect(NotActiveError, "write() when inactive", lambda: d.write(np.zeros(n)))
        _state(d, Lifecycle.INACTIVE, "write() refused when inactive")
        d.stop()
        d.activate()
        _state(d, Lifecycle.ACTIVE, "activate()")
        _expect(DriverFault, "configure() when active", d.configure)
        _state(d, Lifecycle.ACTIVE, "configure() refused when active")
        s = d.read()
        if s.state is not Lifecycle.ACTIVE or s.status & STATUS_SERVO_OFF:
            raise Failed(f"read() when active gave state {s.state.value}, status 0x{s.status:04X} "
                         "(need active, STATUS_SERVO_OFF clear)")
        d.write(np.zeros(n))
        d.stop()
        _zeros(rig, d, "stop() when active")
        d.deactivate()
        _state(d, Lifecycle.INACTIVE, "deactivate()")
        _expect(NotActiveError, "write() after deactivate()", lambda: d.write(np.zeros(n)))
        d.shutdown()
        _state(d, Lifecycle.FINALIZED, "shutdown()")
        _expect(NotActiveError, "read() when finalized", d.read)
        d.stop()
        d.shutdown()  # a no-op
        _expect(DriverFault, "configure() when finalized", d.configure)
    finally:
        d.shutdown()
    return ""


def _stopped_by(cls, rig: ArmRig, verb: str, then: Lifecycle) -> str:
    d = _moving(cls, rig)
    try:
        getattr(d, verb)()
        _state(d, then, f"{verb}()")
        _zeros(rig, d, f"{verb}() of a moving arm")
    finally:
        d.shutdown()
    return ""


def zeros_at_deactivate(cls, rig: ArmRig) -> str:
    """deactivate() of a moving arm leaves the device commanding zero."""
    return _stopped_by(cls, rig, "deactivate", Lifecycle.INACTIVE)


def zeros_at_shutdown(cls, rig: ArmRig) -> str:
    """shutdown() of a moving arm leaves the device commanding zero."""
    return _stopped_by(cls, rig, "shutdown", Lifecycle.FINALIZED)


def velocity_limit(cls, rig: ArmRig) -> str:
    """A command up to VELOCITY_TOLERANCE x a joint's limit is clamped to the limit; one above
    it is a LimitFault with STATUS_VELOCITY_LIMIT, the driver ERROR and the device at zero."""
    vmax = np.asarray(rig.arm.vmax_rad_s, dtype=float)
    near = np.zeros(rig.arm.n)
    near[0] = 1.02 * vmax[0]
    d = _open(cls, rig)
    try:
        d.configure()
        d.activate()
        clamped = np.zeros(rig.arm.n)
        clamped[0] = vmax[0]
        tol = 1e-3 + 1e-3 * vmax[0]
        if not _cycle(d, rig, near, 2.0, lambda: abs(_commanded(rig, d)[0] - vmax[0]) <= tol):
            raise Failed(f"write() of {near[0]:.4f} rad/s on joint {rig.arm.joint_names[0]} (1.02 x "
                         f"its limit {vmax[0]:g}) left the device at {_commanded(rig, d)[0]:.4f} rad/s "
                         f"(need it clamped to the limit; above {VELOCITY_TOLERANCE} x it faults)")
        over = _motion(rig)
        over[0] = 2.0 * vmax[0]
        e = _expect(LimitFault, f"write() of 2 x joint {rig.arm.joint_names[0]}'s limit",
                    lambda: d.write(over))
        if not e.status & STATUS_VELOCITY_LIMIT or rig.arm.joint_names[0] not in str(e):
            raise Failed(f"the LimitFault {str(e)!r} has status 0x{e.status:04X} (need "
                         f"STATUS_VELOCITY_LIMIT and the joint named)")
        _faulted(rig, d, "a command over the velocity limit")
    finally:
        d.shutdown()
    return ""


def stale_state(cls, rig: ArmRig) -> str:
    """A device gone silent shows: a DriverFault (then ERROR, zeros), or samples whose time
    ``t_s`` stopped at the silence, so that the daemon's state_stale_s check stops the arm."""
    d = _moving(cls, rig, np.zeros(rig.arm.n))
    try:
        t_quiet = time.monotonic()
        rig.silence(d)
        period, t = 1.0 / rig.rate_hz, t_quiet
        newest = -math.inf
        while True:
            try:
                s = d.read()
                d.write(np.zeros(rig.arm.n))  # NotActiveError once the driver faulted on its own
            except DriverFault:
                _faulted(rig, d, "the device went silent", readable=False)
                return "faulted"
            newest = s.t_s
            if time.monotonic() - t_quiet >= STALE_AFTER_S:
                break
            t += period
            time.sleep(max(0.0, t - time.monotonic()))
        if newest > t_quiet + STALE_SLACK_S:
            raise Failed(f"the device went silent, yet {STALE_AFTER_S:g} s later read() gave a sample "
                         f"of t_s {newest - t_quiet:+.3f} s after the silence (need a fault, or t_s "
                         "the time of the device's newest state, which stops)")
        return f"t_s stayed at {newest - t_quiet:+.3f} s of the silence"
    finally:
        d.shutdown()


def non_finite_state(cls, rig: ArmRig) -> str:
    """A device state with a NaN is a fault (ERROR, zeros), never a sample."""
    d = _moving(cls, rig)
    try:
        where = "the device"
        if not rig.poison(d):
            where = "_read (the device cannot carry one)"
            hook = d._read

            def poisoned():
                sample = list(hook())
                sample[1] = np.full(rig.arm.n, np.nan)
                return tuple(sample)
            d._read = poisoned
        t_end = time.monotonic() + FAULT_WITHIN_S
        qdot = _motion(rig)
        while d.state is not Lifecycle.ERROR:
            try:
                s = d.read()
            except DriverFault:
                break
            if not (np.isfinite(s.q_rad).all() and np.isfinite(s.qdot_rad_s).all()):
                raise Failed(f"read() handed on a non-finite sample q={s.q_rad.tolist()}")
            if d.state is Lifecycle.ERROR:
                break
            if time.monotonic() > t_end:
                raise Failed(f"a NaN put into {where} was not a fault within {FAULT_WITHIN_S:g} s")
            d.write(qdot)
            time.sleep(1.0 / rig.rate_hz)
        _faulted(rig, d, "a non-finite state", readable=False)
    finally:
        d.shutdown()
    return f"NaN put into {where}"


def device_fault(cls, rig: ArmRig) -> str:
    """A fault of the device's own while moving: the driver faults (ERROR), the device at zero."""
    d = _moving(cls, rig)
    try:
        if not rig.fault(d):
            return "not applicable: the rig's device has no fault of its own"
        t_end, qdot = time.monotonic() + FAULT_WITHIN_S, _motion(rig)
        while d.state is not Lifecycle.ERROR:
            if time.monotonic() > t_end:
                raise Failed(f"the device faulted, but the driver was still {d.state.value} "
                             f"{FAULT_WITHIN_S:g} s later (need a DriverFault, state error)")
            try:
                d.read()
                d.write(qdot)
            except DriverFault:
                break
            time.sleep(1.0 / rig.rate_hz)
        _faulted(rig, d, "the device's own fault", readable=False)
    finally:
        d.shutdown()
    return ""


CHECKS = {f.__name__: f for f in (unknown_key, lifecycle, zeros_at_deactivate, zeros_at_shutdown,
                                  velocity_limit, stale_state, non_finite_state, device_fault)}
