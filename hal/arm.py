"""The arm contract: the arm description a driver is given, the lifecycle, the joint-state
snapshot and the abstract :class:`ArmDriver` whose base class does the common work once (the
ros2_control lifecycle, the python-can bus model).

A driver writes three hooks (``_read``, ``_write``, ``_stop``) and, where it needs them, the four
lifecycle hooks (``_on_configure``, ``_on_activate``, ``_on_deactivate``, ``_on_shutdown``); the
base class checks every transition, every command and every state, so no driver can be commanded
before it is active and every fault ends in the defined state ERROR with the arm stopped.

A driver sees a small :class:`ArmDescription` (joint names, limits, count), as a ros2_control
hardware component sees its ``HardwareInfo``: never a controller or a numeric model. amsipd's
arm model satisfies the protocol; :class:`ArmInfo` is a plain one for drivers used on their own.
"""

from __future__ import annotations

import abc
import enum
import math
import threading
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .faults import DriverConfigError, DriverFault, LimitFault, NotActiveError

# Status bits of JointState.status: the PA10's own per-axis status words (docs/spec.md section 5), OR-ed
# over the axes, plus one of ours.
STATUS_LIMIT_POS = 0x0001  # a joint reached its positive angle limit
STATUS_LIMIT_NEG = 0x0002  # a joint reached its negative angle limit
STATUS_VELOCITY_LIMIT = 0x0004  # a command exceeded a joint's velocity limit (ours, not the PA10's)
STATUS_COMM_TIMEOUT = 0x0FF0  # the servo missed commands and braked
STATUS_SERVO_OFF = 0x8000  # servo power off: the driver is not ACTIVE


@runtime_checkable
class ArmDescription(Protocol):
    """What a driver knows of the arm it drives: ``name``, ``n`` joints named ``joint_names``,
    position limits ``lower_rad``/``upper_rad`` (n,) and velocity limits ``vmax_rad_s`` (n,)."""

    name: str
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    vmax_rad_s: np.ndarray

    @property
    def n(self) -> int: ...


@dataclass(frozen=True, eq=False)
class ArmInfo:
    """A plain :class:`ArmDescription` (read-only arrays), checked when built.

    Raises: DriverConfigError when the lists differ in length, a limit is not finite, a lower
    limit is above its upper limit or a velocity limit is not > 0.
    """

    name: str
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    vmax_rad_s: np.ndarray

    def __post_init__(self):
        n = len(self.joint_names)
        arrays = {}
        for key in ("lower_rad", "upper_rad", "vmax_rad_s"):
            a = np.array(getattr(self, key), dtype=float).reshape(-1)
            if a.shape != (n,) or not np.isfinite(a).all():
                raise DriverConfigError(f"arm {self.name}", f"{key}: need {n} finite numbers, one "
                                        f"per joint of {', '.join(self.joint_names)}")
            a.setflags(write=False)
            arrays[key] = a
        if (arrays["lower_rad"] > arrays["upper_rad"]).any() or (arrays["vmax_rad_s"] <= 0).any():
            raise DriverConfigError(f"arm {self.name}", "limits: need lower_rad <= upper_rad and "
                                    "vmax_rad_s > 0 for every joint")
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        for key, a in arrays.items():
            object.__setattr__(self, key, a)

    @property
    def n(self) -> int:
        return len(self.joint_names)

    @classmethod
    def of(cls, arm: ArmDescription) -> "ArmInfo":
        """A checked, read-only copy of any description."""
        return cls(arm.name, tuple(arm.joint_names), arm.lower_rad, arm.upper_rad, arm.vmax_rad_s)


@runtime_checkable
class Placeable(Protocol):
    """A capability: a driver that can put its arm at a configuration before activation (a
    simulator). The daemon places the arm at the start shape only when the driver has it."""

    def set_initial(self, q_rad: Sequence[float] | np.ndarray) -> None: ...


@runtime_checkable
class Clocked(Protocol):
    """A capability: a driver whose bus traffic is paced by the daemon's write() calls (a
    fieldbus with a per-cycle sync). The daemon tells it its control rate before configure(),
    so that the rate is given once (``loop.control_rate_hz``), not repeated in the driver's
    config. Raises DriverConfigError for a rate the driver cannot carry."""

    def set_control_rate(self, rate_hz: float) -> None: ...


@runtime_checkable
class Summarized(Protocol):
    """A capability: a driver with figures of its own for the run's report (a simulator's
    physics: contacts, steps, real-time factor). ``summary()`` returns a JSON-serialisable
    mapping of sections (e.g. ``{"mujoco": {...}}``); the daemon asks once, after the driver's
    shutdown, and merges the sections into summary.json beside its own keys (which win)."""

    def summary(self) -> dict: ...


class Lifecycle(enum.Enum):
    """Driver states (ros2_control): UNCONFIGURED -> INACTIVE (communication up, state readable)
    -> ACTIVE (servo on, brakes off) -> FINALIZED; ERROR after any fault."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FINALIZED = "finalized"
    ERROR = "error"


@dataclass(frozen=True)
class JointState:
    """One immutable sample of the arm, safe to hand to other threads (arrays are read-only).

    ``t_s`` is the monotonic clock time of the sample (s), for a bus driver the time of its oldest
    axis status; ``q_rad`` and ``qdot_rad_s`` are (n,); ``status`` holds the STATUS_* bits;
    ``faults`` is human text, empty when fine; ``state`` is the driver's lifecycle state when
    sampled; ``axis_t_s`` (n,) the time of each axis's newest status where the driver has one per
    axis (None otherwise).
    """

    t_s: float
    q_rad: np.ndarray
    qdot_rad_s: np.ndarray
    status: int
    faults: tuple[str, ...]
    state: Lifecycle
    axis_t_s: np.ndarray | None = None


# --------------------------------------------------------------------------- the driver


_ADVICE = {
    Lifecycle.UNCONFIGURED: "call configure() first",
    Lifecycle.INACTIVE: "call activate() first",
    Lifecycle.FINALIZED: "the driver is shut down; create a new one",
    Lifecycle.ERROR: "the driver faulted (see read().faults); shut it down and create a new one",
}


class ArmDriver(abc.ABC):
    """Base of every arm driver.

    Parameters: ``arm`` the :class:`ArmDescription` of the arm driven; ``config`` one
    mapping of driver options (like ``can.Bus(**config)``), kept read-only as ``self.config``;
    ``name`` the device name used in every message (default ``ClassName[arm name]``).

    Threads: every public method holds one re-entrant lock, so the hooks run one at a time and
    need no locking of their own; hooks must therefore not block for long.
    """

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any], name: str | None = None):
        self.name = name or f"{type(self).__name__}[{getattr(arm, 'name', '?')}]"
        if not isinstance(arm, ArmDescription):
            raise DriverConfigError(self.name, f"arm is a {type(arm).__name__} (allowed: an "
                                    "ArmDescription: name, joint_names, lower_rad, upper_rad, "
                                    "vmax_rad_s, n)")
        if not isinstance(config, Mapping):
            raise DriverConfigError(self.name, f"config is a {type(config).__name__} (allowed: a mapping)")
        self.arm = arm
        self.config = types.MappingProxyType(dict(config))
        self._state = Lifecycle.UNCONFIGURED
        self._faults: tuple[str, ...] = ()
        self._lock = threading.RLock()
        # True while stop() itself runs the _stop hook (an explicit zero command); False when the
        # base class stops the arm on its own (deactivate, shutdown, a fault, a rejected command)
        self.explicit_stop = False

    @property
    def state(self) -> Lifecycle:
        """The lifecycle state."""
        return self._state

    @property
    def faults(self) -> tuple[str, ...]:
        """The fault texts recorded so far (empty when fine)."""
        return self._faults

    # ------------------------------------------------------------------ lifecycle

    def configure(self) -> None:
        """UNCONFIGURED -> INACTIVE: open communication (``_on_configure``).

        Raises: DriverFault from another state; the hook's DriverFault (the driver is then ERROR).
        """
        self._transition("configure", (Lifecycle.UNCONFIGURED,), Lifecycle.INACTIVE, self._on_configure)

    def activate(self) -> None:
        """INACTIVE -> ACTIVE: servo on, brakes off (``_on_activate``). Raises as configure()."""
        self._transition("activate", (Lifecycle.INACTIVE,), Lifecycle.ACTIVE, self._on_activate)

    def deactivate(self) -> None:
        """ACTIVE -> INACTIVE: stop (``_stop``), then servo off (``_on_deactivate``).
        Raises as configure()."""
        self._transition("deactivate", (Lifecycle.ACTIVE,), Lifecycle.INACTIVE, self._stop_and_deactivate)

    def shutdown(self) -> None:
        """Any state -> FINALIZED, stopping and deactivating first when ACTIVE
        (``_on_shutdown``); a no-op when already FINALIZED.

        Raises: the hooks' DriverFault (the driver is then ERROR; shutdown() may be retried).
        """
        with self._lock:
            if self._state is Lifecycle.FINALIZED:
                return
            if self._state is Lifecycle.ACTIVE:
                self._guarded("shutdown", self._stop_and_deactivate)
            self._guarded("shutdown", self._on_shutdown)
            self._state = Lifecycle.FINALIZED

    # ------------------------------------------------------------------ I/O

    def read(self) -> JointState:
        """The arm's state now, in INACTIVE, ACTIVE and ERROR.

        Returns: a JointState; STATUS_SERVO_OFF is set whenever the driver is not ACTIVE.
        Raises: NotActiveError when UNCONFIGURED or FINALIZED; the hook's DriverFault; a
        DriverFault for a sample that is not n finite angles and velocities (the driver is then
        ERROR and stopped: a NaN from the device is never handed to a controller).
        """
        with self._lock:
            self._require("read", (Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.ERROR))
            sample = self._guarded("read", self._read)
            t_s, q, qdot, status = sample[:4]
            axis_t = _frozen(sample[4]) if len(sample) > 4 and sample[4] is not None else None
            n = self.arm.n
            try:
                q, qdot = _frozen(q), _frozen(qdot)
                ok = (q.shape == (n,) and qdot.shape == (n,) and math.isfinite(float(t_s))
                      and bool(np.isfinite(q).all() and np.isfinite(qdot).all()))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                fault = DriverFault(self.name, f"the device reported t={t_s!r} s, "
                                    f"q={_show(q)} rad, qdot={_show(qdot)} rad/s: need a finite time and {n} finite "
                                    "numbers each; the arm was stopped", "check the encoders and the link")
                self._fault(str(fault))
                raise fault
            if self._state is not Lifecycle.ACTIVE:
                status |= STATUS_SERVO_OFF
            return JointState(float(t_s), q, qdot, int(status), self._faults, self._state, axis_t)

    def write(self, qdot_rad_s) -> None:
        """Command joint velocities (rad/s), only when ACTIVE.

        Raises: NotActiveError when not ACTIVE; DriverFault for a command that is not n finite
        numbers (the driver then stops and is ERROR); the hook's DriverFault.
        """
        with self._lock:
            self._require("write", (Lifecycle.ACTIVE,))
            try:
                qdot = np.asarray(qdot_rad_s, dtype=float)
                ok = qdot.shape == (self.arm.n,) and bool(np.isfinite(qdot).all())
            except (TypeError, ValueError):
                ok = False
            if not ok:
                fault = DriverFault(self.name, f"rejected the command {qdot_rad_s!r}: need {self.arm.n} "
                                    "finite joint velocities (rad/s); the arm was stopped",
                                    "fix the controller that sent it, then restart the driver")
                self._fault(str(fault))
                raise fault
            self._guarded("write", self._write, qdot)

    def stop(self) -> None:
        """Command zero velocity and engage the brakes where the hardware has them (``_stop``).

        Allowed in every state; a no-op where nothing can move (UNCONFIGURED, FINALIZED).
        Raises: only the hook's DriverFault (the driver is then ERROR).
        """
        with self._lock:
            if self._state not in (Lifecycle.UNCONFIGURED, Lifecycle.FINALIZED):
                self.explicit_stop = True
                try:
                    self._guarded("stop", self._stop)
                finally:
                    self.explicit_stop = False

    # ------------------------------------------------------------------ for subclasses

    def _fault(self, text: str) -> None:
        """Record a fault: state ERROR, ``text`` appended to the faults, the arm stopped.
        Never raises (a failing ``_stop`` is recorded as another fault)."""
        with self._lock:
            if self._state is Lifecycle.ERROR and text in self._faults:
                return
            self._state = Lifecycle.ERROR
            self._faults = (*self._faults, text)
            try:
                self._stop()
            except Exception as e:  # noqa: BLE001 - nothing else can be done; keep the record
                self._faults = (*self._faults, f"{self.name}: stop after the fault failed: {e!r}")

    def _require_placeable(self) -> None:
        """For a :class:`Placeable` driver's ``set_initial()``: DriverFault unless the driver is
        UNCONFIGURED or INACTIVE (an arm is never placed while it may move)."""
        if self._state not in (Lifecycle.UNCONFIGURED, Lifecycle.INACTIVE):
            raise DriverFault(self.name, f"set_initial() in state {self._state.value} (allowed "
                              "from: unconfigured, inactive)", "deactivate() first")

    def _on_configure(self) -> None:
        """Hook: open communication, check the device. Raise DriverFault on failure."""

    def _on_activate(self) -> None:
        """Hook: servo power on, brakes off, command zero velocity."""

    def _on_deactivate(self) -> None:
        """Hook: servo power off (``_stop`` has already run)."""

    def _on_shutdown(self) -> None:
        """Hook: release the device."""

    @abc.abstractmethod
    def _read(self) -> tuple:
        """Hook: the sample ``(t_s, q_rad (n,), qdot_rad_s (n,), status bits)``, optionally with
        a fifth item, the time of each axis's newest status (n,) s."""

    @abc.abstractmethod
    def _write(self, qdot_rad_s: np.ndarray) -> None:
        """Hook: send a checked (n,) finite velocity command (rad/s); copy it to keep it."""

    @abc.abstractmethod
    def _stop(self) -> None:
        """Hook: zero velocity now, brakes on where the hardware has them. May run in any
        configured state, including ERROR and inside ``_fault``."""

    # ------------------------------------------------------------------ internals

    def _stop_and_deactivate(self) -> None:
        self._stop()
        self._on_deactivate()

    def _transition(self, verb: str, sources: tuple[Lifecycle, ...], target: Lifecycle,
                    hook: Callable[[], None]) -> None:
        with self._lock:
            if self._state not in sources:
                allowed = ", ".join(s.value for s in sources)
                raise DriverFault(self.name, f"cannot {verb}() in state {self._state.value} "
                                  f"(allowed from: {allowed})", _ADVICE.get(self._state))
            self._guarded(verb, hook)
            self._state = target

    def _require(self, verb: str, states: tuple[Lifecycle, ...]) -> None:
        if self._state not in states:
            allowed = ", ".join(s.value for s in states)
            raise NotActiveError(self.name, f"{verb}() needs state {allowed}, the driver is "
                                 f"{self._state.value}", _ADVICE.get(self._state))

    def _guarded(self, verb: str, hook: Callable, *args):
        """Run a hook; on any exception record the fault (ERROR, stopped) and raise DriverFault."""
        try:
            return hook(*args)
        except DriverFault as e:
            self._fault(str(e))
            raise
        except Exception as e:
            fault = DriverFault(self.name, f"{verb}() failed: {type(e).__name__}: {e}")
            self._fault(str(fault))
            raise fault from e


# --------------------------------------------------------------------------- servo-like checks

VELOCITY_TOLERANCE = 1.05  # every driver: a command above 1.05 x a joint's limit faults; below it is clamped


def velocity_fault(device: str, arm: ArmDescription, qdot_rad_s: np.ndarray,
                   tolerance: float = VELOCITY_TOLERANCE) -> LimitFault | None:
    """A servo's over-speed alarm: the LimitFault (STATUS_VELOCITY_LIMIT) naming every joint
    commanded above ``tolerance`` x its velocity limit, with the command and the limit; None
    when no joint is."""
    over = np.abs(qdot_rad_s) > tolerance * arm.vmax_rad_s
    if not over.any():
        return None
    names = ", ".join(f"{arm.joint_names[j]} {qdot_rad_s[j]:+.3f} rad/s (limit "
                      f"{arm.vmax_rad_s[j]:.3f})" for j in np.flatnonzero(over))
    return LimitFault(device, f"velocity command over {tolerance} x the limit: {names} (status "
                      f"0x{STATUS_VELOCITY_LIMIT:04X} STATUS_VELOCITY_LIMIT); the arm was stopped",
                      joint=arm.joint_names[int(np.argmax(over))], status=STATUS_VELOCITY_LIMIT)


def position_fault(device: str, arm: ArmDescription, over: np.ndarray,
                   under: np.ndarray) -> LimitFault | None:
    """A servo's angle-limit alarm: the LimitFault (STATUS_LIMIT_POS and/or STATUS_LIMIT_NEG in
    its ``status``) naming every joint at its positive (``over``, (n,) bool) or negative
    (``under``) limit in degrees; None when no joint is."""
    if not (over.any() or under.any()):
        return None
    status = (STATUS_LIMIT_POS if over.any() else 0) | (STATUS_LIMIT_NEG if under.any() else 0)
    hit = np.flatnonzero(over | under)
    names = ", ".join(
        f"joint {arm.joint_names[j]} at its "
        + (f"positive limit {math.degrees(arm.upper_rad[j]):.1f} deg (status 0x"
           f"{STATUS_LIMIT_POS:04X} STATUS_LIMIT_POS)" if over[j] else
           f"negative limit {math.degrees(arm.lower_rad[j]):.1f} deg (status 0x"
           f"{STATUS_LIMIT_NEG:04X} STATUS_LIMIT_NEG)")
        for j in hit)
    return LimitFault(device, f"{names}; the arm was stopped", joint=arm.joint_names[int(hit[0])],
                      status=status)


def checked_configuration(device: str, arm: ArmDescription, q, key: str, allowed: str,
                          bounded: np.ndarray) -> np.ndarray:
    """``q`` as n finite angles (rad, a float copy), each ``bounded`` joint inside its limits.

    Raises: DriverConfigError naming ``key`` with ``allowed`` for a q that is not n finite
    numbers, or naming the joint and its limits for one outside them.
    """
    try:
        q = np.array(q, dtype=float)
    except (TypeError, ValueError):
        raise DriverConfigError(device, f"{key}: {q!r} is not valid (allowed: {allowed})") from None
    if q.shape != (arm.n,) or not np.isfinite(q).all():
        raise DriverConfigError(device, f"{key}: {q.tolist() if q.ndim else q!r} is not valid "
                                f"(allowed: {allowed})")
    outside = bounded & ((q < arm.lower_rad) | (q > arm.upper_rad))
    if outside.any():
        j = int(np.argmax(outside))
        raise DriverConfigError(
            device, f"{key}: joint {arm.joint_names[j]} at {q[j]:.4f} rad is outside its limits "
            f"(allowed: {arm.lower_rad[j]:.4f} .. {arm.upper_rad[j]:.4f} rad)")
    return q


def _show(a) -> str:
    """A sample for a message, whatever it is."""
    try:
        return str(np.asarray(a, dtype=float).tolist())
    except (TypeError, ValueError):
        return repr(a)


def _frozen(a) -> np.ndarray:
    """A read-only float copy (JointState snapshots are shared between threads)."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
