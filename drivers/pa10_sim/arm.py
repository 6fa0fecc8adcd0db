"""A simulated arm for any arm description: velocity servos with a first-order lag, integrated in
real time, that fault like the PA10's (angle limits, over-speed commands, a servo fault on
demand), and a record of every command received with its time."""

from __future__ import annotations

import logging
import math
import time
import types
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from amsipd.core import angles
from hal import (
    VELOCITY_TOLERANCE,
    STATUS_VELOCITY_LIMIT,
    ArmDescription,
    ArmDriver,
    DriverConfigError,
    DriverFault,
    LimitFault,
    checked_configuration,
    position_fault,
    velocity_fault,
    check_keys,
)


ALLOWED = {
    "initial_q_rad": "a list of n numbers (rad) inside the joint limits; default zeros (clipped "
                     "into the limits)",
    "time_constant_s": "a number >= 0 (s), 0 = no lag; default 0.02",
    "noise_rad": "a number >= 0 (rad), Gaussian noise on the measured q; default 0",
    "noise_seed": "an integer or null; default null",
    "fail_configure": "true | false; default false",
    "fault_after_s": "a number >= 0 (s) after activation, or null; default null",
    "command_log": "a file path (CSV: monotonic time s, kind, max |qdot| rad/s per command), or "
                   "null; default null",
    "stall_after_s": "a number >= 0 (s) after activation, or null: from then on the driver stops "
                     "answering (read() repeats its last sample, the arm runs on); default null",
}
log = logging.getLogger("amsipd.drivers.pa10_sim")
COMMANDS_KEPT = 1 << 15  # the in-memory record of commands: 5.5 min at 100 Hz (SimArm.commands)
KINDS = ("write", "stop", "halt", "brake")


class CommandRecord:
    """The newest ``capacity`` commands as ``(clock time s, kind, qdot copy)``, oldest first: a
    ring of preallocated arrays, written in place (resident from the start, so a run of days
    holds the same memory as a run of minutes). A sequence: ``len``, iteration, indexing;
    read it after the run or under the driver's lock."""

    def __init__(self, n: int, capacity: int = COMMANDS_KEPT):
        self.t_s = np.full(capacity, np.nan)  # np.full writes every page: no growth later
        self.kind = np.full(capacity, -1, np.int8)
        self.qdot_rad_s = np.full((capacity, n), np.nan)
        self.count = 0  # every command ever recorded

    def append(self, t_s: float, kind: str, qdot: np.ndarray) -> None:
        i = self.count % self.t_s.shape[0]
        self.t_s[i] = t_s
        self.kind[i] = KINDS.index(kind)
        self.qdot_rad_s[i] = qdot
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, self.t_s.shape[0])

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"command {k} of {n}")
        i = (self.count - n + (k % n)) % self.t_s.shape[0]
        return float(self.t_s[i]), KINDS[self.kind[i]], self.qdot_rad_s[i].copy()

    def __iter__(self):
        return (self[k] for k in range(len(self)))


class SimArm(ArmDriver):
    """Simulated servos: the joint velocity follows the command with a first-order lag of time
    constant tau, ``qdot' = (qdot_cmd - qdot) / tau``, and q integrates it (exactly, for the
    command held between writes); continuous joints wrap (``amsipd.core.angles``).

    The state advances lazily on read(), write() and stop() by the time elapsed on ``clock``
    (default ``time.monotonic``; tests pass a fake clock). The base class's lock serializes the
    control thread's writes with other threads' reads.

    Faults, like a servo: a bounded joint that would pass a position limit stops at it
    (LimitFault, STATUS_LIMIT_POS/NEG); a command above 1.05 x a velocity limit (LimitFault,
    STATUS_VELOCITY_LIMIT; one below it is clamped to the limit); ``fault_after_s`` after
    activation (DriverFault). A fault brakes the arm
    (command and velocity zero at once), as does stop(). Alarm bits stay latched.

    ``commands`` keeps the last COMMANDS_KEPT commands as ``(clock time s, kind, qdot copy)``
    (:class:`CommandRecord`, a fixed ring), kind "write" (a command), "stop" (stop() called),
    "halt" (the base class stopped the arm on its own: deactivate, shutdown, a rejected command)
    or "brake" (the servo braked on a fault), so a test can see when and by whom the arm was told
    to stop; ``command_log`` writes every one to a file (the complete record, and for tests in
    another process). A command_log that cannot be written (a full disk) stops with one error
    line; the commands still reach the arm.

    Parameters: ``arm``, ``config`` (keys in :data:`ALLOWED`), ``name``, ``clock``.
    Raises: DriverConfigError naming the key and the allowed values for a bad config.
    """

    conformance = "drivers.pa10_sim.conformance:arm_rig"  # its rig for hal.testing

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any] = types.MappingProxyType({}),
                 name: str | None = None, clock: Callable[[], float] = time.monotonic):
        super().__init__(arm, config, name)
        check_keys(self.name, self.config, ALLOWED)
        self.time_constant_s = self._number("time_constant_s", 0.02)
        self.noise_rad = self._number("noise_rad", 0.0)
        self.fault_after_s = self._number("fault_after_s", None)
        self.stall_after_s = self._number("stall_after_s", None)
        self._t_stall: float | None = None  # clock time the driver stops answering
        self._frozen: tuple | None = None  # the sample it then repeats
        seed = self.config.get("noise_seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise self._bad("noise_seed", seed)
        fail = self.config.get("fail_configure", False)
        if not isinstance(fail, bool):
            raise self._bad("fail_configure", fail)
        self._fail_configure = fail
        self._rng = np.random.default_rng(seed)
        self._clock = clock
        self._cont = angles.continuous(arm.lower_rad, arm.upper_rad)
        self.commands = CommandRecord(arm.n)
        log = self.config.get("command_log")
        if log is not None and not isinstance(log, str):
            raise self._bad("command_log", log)
        self._log_path = log
        self._log = open(log, "a", buffering=1, encoding="utf-8") if log else None
        n = arm.n
        # by default zeros, clipped into the limits (the Panda's joint 4 has no zero)
        default_q = np.clip(np.zeros(n), arm.lower_rad, arm.upper_rad)
        self._q = self._checked_q(self.config.get("initial_q_rad", default_q), "initial_q_rad")
        self._qdot = np.zeros(n)
        self._cmd = np.zeros(n)
        self.last_command = np.zeros(n)  # a copy of the last command sent to the servos (rad/s)
        self._alarm = 0  # latched STATUS_* bits
        self._t_last: float | None = None  # clock time the state was advanced to
        self._t_fault: float | None = None  # clock time of the simulated servo fault

    def set_initial(self, q_rad) -> None:
        """Place the arm at ``q_rad`` (n,) at rest; allowed while UNCONFIGURED or INACTIVE.

        Raises: DriverConfigError for a bad q; DriverFault in another state.
        """
        with self._lock:
            self._require_placeable()
            self._q = self._checked_q(q_rad, "initial_q_rad")
            self._brake()

    # ------------------------------------------------------------------ hooks

    def _on_configure(self) -> None:
        if self._fail_configure:
            raise DriverConfigError(self.name, "simulated configuration failure (fail_configure: true)",
                                    "set fail_configure: false")
        self._t_last = self._clock()
        self._brake()

    def _on_activate(self) -> None:
        self._advance()
        self._brake()
        if self.fault_after_s is not None:
            self._t_fault = self._t_last + self.fault_after_s
        if self.stall_after_s is not None:
            self._t_stall = self._t_last + self.stall_after_s

    def _on_deactivate(self) -> None:
        self._t_fault = None

    def _read(self):
        self._advance()
        if self._frozen is not None:
            return self._frozen
        q = self._q
        if self.noise_rad > 0:
            q = self._integrate(q, self._rng.normal(0.0, self.noise_rad, q.shape))
        t_s = self._clock() if self._t_last is None else self._t_last  # None: configure failed
        if self._t_stall is not None and t_s >= self._t_stall:
            self._frozen = (t_s, q.copy(), self._qdot.copy(), self._alarm)
            log.info("fault injection: %s stops answering at monotonic %.6f s (stall_after_s)",
                     self.name, t_s)
            return self._frozen
        return t_s, q, self._qdot, self._alarm

    def _write(self, qdot_rad_s: np.ndarray) -> None:
        fault = self._advance()
        if fault is not None:
            raise fault
        fault = velocity_fault(self.name, self.arm, qdot_rad_s, VELOCITY_TOLERANCE)
        if fault is not None:
            self._alarm |= STATUS_VELOCITY_LIMIT
            raise fault
        self._cmd = np.clip(qdot_rad_s, -self.arm.vmax_rad_s, self.arm.vmax_rad_s)  # as a servo
        self.last_command = self._cmd.copy()
        self._record("write", self._cmd)

    def _stop(self) -> None:
        self._advance()
        self._brake()
        self._record("stop" if self.explicit_stop else "halt", self._cmd)

    def _on_shutdown(self) -> None:
        if self._log is not None:
            try:
                self._log.close()
            except OSError as e:  # its last line did not fit: the log stops here
                self._log_failed(e, self._clock())
            self._log = None

    # ------------------------------------------------------------------ the simulation

    def _advance(self) -> DriverFault | None:
        """Integrate from the last advance to now; on a fault brake, record it and return it."""
        if self._t_last is None:  # not configured: nothing runs yet
            return None
        now = self._clock()
        due = self._t_fault is not None and now >= self._t_fault
        end = max(self._t_fault, self._t_last) if due else now
        fault = self._move(end - self._t_last)
        self._t_last = now
        if fault is None and due:
            fault = DriverFault(self.name, f"simulated servo fault {self.fault_after_s} s after "
                                "activation (fault_after_s); the arm was stopped",
                                "remove fault_after_s from the config")
        if due:
            self._t_fault = None
        if fault is not None:
            self._brake()  # before _fault, whose _stop advances again
            self._record("brake", self._cmd)
            self._fault(str(fault))
        return fault

    def _move(self, dt_s: float) -> LimitFault | None:
        """Advance q and qdot by dt under the held command (exact for the first-order lag);
        a bounded joint passing a limit stops there and the LimitFault is returned."""
        if dt_s <= 0:
            return None
        tau = self.time_constant_s
        if tau > 0:
            decay = math.exp(-dt_s / tau)
            lag = self._qdot - self._cmd
            step = self._cmd * dt_s + lag * (tau * (1.0 - decay))
            self._qdot = self._cmd + lag * decay
        else:
            step = self._cmd * dt_s
            self._qdot = self._cmd.copy()
        raw = self._q + step
        self._q = self._integrate(self._q, step)
        bounded = ~self._cont
        over = bounded & (raw > self.arm.upper_rad)
        under = bounded & (raw < self.arm.lower_rad)
        fault = position_fault(self.name, self.arm, over, under)
        if fault is not None:
            self._alarm |= fault.status
        return fault

    def _integrate(self, q, step) -> np.ndarray:
        return angles.integrate(q, step, 1.0, self.arm.lower_rad, self.arm.upper_rad, self._cont)

    def _record(self, kind: str, qdot: np.ndarray) -> None:
        t = self._clock()
        self.commands.append(t, kind, qdot)
        if self._log is not None:
            try:
                self._log.write(f"{t:.6f},{kind},{float(np.max(np.abs(qdot))) if qdot.size else 0.0:.6g}\n")
            except OSError as e:  # a full disk: the command reaches the arm, the log stops
                self._log_failed(e, t)

    def _log_failed(self, e: OSError, t: float) -> None:
        """The command_log could not be written: one line, the file closed, no write tried
        again (the arm goes on; ``commands`` keeps the newest)."""
        fh, self._log = self._log, None
        log.error("output stopped: %s: %s at monotonic %.6f s: the command_log ends there, the arm "
                  "goes on (the driver's in-memory record keeps the newest %d commands)",
                  self._log_path, e.strerror or e, t, COMMANDS_KEPT)
        if fh is not None:  # the raw file closed first: its unwritten line is not tried again
            for f in (fh.buffer.raw, fh):
                try:
                    f.close()
                except (OSError, ValueError):
                    pass

    def _brake(self) -> None:
        """Command and velocity zero at once (the brakes)."""
        self._cmd = np.zeros(self.arm.n)
        self._qdot = np.zeros(self.arm.n)
        self.last_command = np.zeros(self.arm.n)

    # ------------------------------------------------------------------ config

    def _bad(self, key: str, value) -> DriverConfigError:
        return DriverConfigError(self.name, f"{key}: {value!r} is not valid (allowed: {ALLOWED[key]})")

    def _number(self, key: str, default: float | None) -> float | None:
        value = self.config.get(key, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise self._bad(key, value)
        if not math.isfinite(value) or value < 0:
            raise self._bad(key, value)
        return float(value)

    def _checked_q(self, q, key: str) -> np.ndarray:
        q = checked_configuration(self.name, self.arm, q, key, ALLOWED[key], ~self._cont)
        return self._integrate(q, 0.0)  # wraps the continuous joints


class LegacyNameSimArm(SimArm):
    """The simulated arm under its first name, ``pa10_sim`` (it drives every arm, not only the
    PA10: its name is ``sim_arm``). The same driver; says so once per process."""

    _told = False

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any]):
        if not LegacyNameSimArm._told:
            LegacyNameSimArm._told = True
            log.warning("driver name pa10_sim is the old name of sim_arm (the simulated arm drives "
                        "every arm): write driver: {name: sim_arm}")
        super().__init__(arm, config)
