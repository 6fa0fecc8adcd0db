"""The ``pa10_can`` arm driver: the PA10's seven servos over any python-can bus, speaking the
protocol of ``pa10.dbc`` (PROTOCOL.md). One control cycle per write(): seven command frames,
then the sync; the servo answers each sync with seven status frames, which a python-can
Notifier hands to a listener that keeps the newest per axis (:mod:`.listener`). The HAL contract
and nothing else.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
import urllib.parse
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import can
import numpy as np

from hal import (
    VELOCITY_TOLERANCE,
    STATUS_VELOCITY_LIMIT,
    ArmDescription,
    ArmDriver,
    CommunicationTimeout,
    DriverConfigError,
    DriverFault,
    Lifecycle,
    LimitFault,
    check_keys,
)

from . import protocol as p
from .buslog import BusLog
from .listener import StatusListener

log = logging.getLogger("amsipd.drivers.pa10_can")

ANGLE_MARGIN_RAD = math.radians(5.0)  # a status angle further past a limit is implausible
SPEED_PLAUSIBLE = 2.0  # a status speed above 2 x the limit is implausible
LOOPBACK = ("127.0.0.1", "localhost", "::1")
HUB_SHUTDOWN_S = 2.0  # the longest shutdown() waits for the bus to close
ON_TIME_PERIODS = 1.5  # a cycle's sync sent within 1.5 periods of the previous one was on time
SECOND_NODE_ADVICE = ("find and remove the second node: this driver must be the only controller "
                      "on the bus and the servo the only node sending statuses")

ALLOWED = {
    "bus": "a mapping for can.Bus(**bus): interface (virtual, remote, socketcan, ...; not "
           "udp_multicast), channel (remote: ws://127.0.0.1:PORT/), optional bitrate in bit/s "
           "(default 1000000, used for the bus load) and the interface's own keyword arguments "
           "(not receive_own_messages: the driver takes every controller frame it receives for "
           "a second node's)",
    "control_rate_hz": "a number > 0 (Hz): the rate write() is called at; the daemon gives its "
                       "loop.control_rate_hz (hal.Clocked), so leave it out there or give the "
                       "same; default 100",
    "load_limit": "a number in (0, 1]: the highest bus load accepted (worst-case stuffing); "
                  "default 0.7",
    "configure_timeout_s": "a number > 0 (s): how long configure() and activate() wait for every "
                           "axis; default 1.0",
    "status_missing_cycles": "an integer >= 1: syncs sent on time and a period old without an "
                             "axis's status before the driver faults (PROTOCOL.md); default 3",
    "status_wait_s": "a number >= 0 (s): how long read() waits for fresh statuses when write() "
                     "is not cycling; default 0.02",
    "send_timeout_s": "a number > 0 (s): the longest a frame may wait to be sent; default 0.005",
    "rx_priority": "an integer 0 .. 99: SCHED_FIFO priority of the receive thread (0: the "
                   "scheduler of the thread that configures); default 0",
    "log": "a file path ending .asc or .blf (python-can's writers: every frame sent and "
           "received), or null; default null",
    "sim": "a mapping for pa10-servo-sim (ignored by the driver)",
}


class Pa10CanDriver(ArmDriver):
    """The PA10 over CAN.

    configure(): opens ``can.Bus(**bus)`` and a Notifier, sends syncs until every axis answered
    (at most ``configure_timeout_s``). activate(): clear alarms, enter control mode, release the
    brakes, and wait until every axis reports it. write(qdot): one cycle (7 commands with the
    alive counter advanced, then the sync); a speed above 1.05 x its limit faults, one below is
    clamped to the limit. Every command carries the session drawn at configure, which
    ENTER_CONTROL binds at the servo. read(): the newest status of each axis with its receive time
    (``axis_t_s``; ``t_s`` the oldest); while write() is not cycling (INACTIVE, before the first
    write, after stop()) it first sends a sync and waits up to ``status_wait_s`` for the answers.
    Once write() cycles, read() never waits: a late cycle is not made later.
    deactivate(): brakes and servo off (STOP).

    Faults (the arm is then stopped: STOP, then zero-speed commands with the brakes engaged):
    an alarm in an axis's status (LimitFault for the angle and speed limits,
    CommunicationTimeout for the servo watchdog, DriverFault otherwise), an axis that left
    control mode or lost servo power, an axis without a status for ``status_missing_cycles``
    syncs sent on time (CommunicationTimeout; :meth:`_missing`), a second node on the bus (a
    frame on the controller's ids, or a status this driver did not ask for or already has:
    DriverFault naming the frame, at the first read() or write() after it came), and a bus error
    (sending failed, or the bus failed under the Notifier). Each names the axis and the cause.

    Parameters: ``arm`` (7 joints), ``config`` (keys in :data:`ALLOWED`), ``name``; ``clock``
    the monotonic clock (s) the syncs' send times are taken on (tests give a fake one).
    Raises: DriverConfigError naming the key and the allowed values, and for a control rate whose
    bus load exceeds ``load_limit``.
    """

    conformance = "drivers.pa10_can.conformance:arm_rig"  # its rig for hal.testing

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any], name: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(arm, config, name or f"pa10_can[{getattr(arm, 'name', '?')}]")
        check_keys(self.name, self.config, ALLOWED)
        if arm.n != p.N_AXES:
            raise DriverConfigError(self.name, f"arm {arm.name} has {arm.n} joints (allowed: the "
                                    f"PA10's {p.N_AXES} axes {', '.join(p.AXES)})")
        self.bus_config = self._bus_config()
        self.load_limit = self._number("load_limit", 0.7, low=0.0, high=1.0)
        self.configure_timeout_s = self._number("configure_timeout_s", 1.0, low=0.0)
        self.status_wait_s = self._number("status_wait_s", 0.02, low=0.0, inclusive=True)
        self.send_timeout_s = self._number("send_timeout_s", 0.005, low=0.0)
        missing = self.config.get("status_missing_cycles", 3)
        if isinstance(missing, bool) or not isinstance(missing, int) or missing < 1:
            raise self._bad("status_missing_cycles", missing)
        self.status_missing_cycles = missing
        prio = self.config.get("rx_priority", 0)
        if isinstance(prio, bool) or not isinstance(prio, int) or not 0 <= prio <= 99:
            raise self._bad("rx_priority", prio)
        self.rx_priority = prio
        self.log_path = self._log_path()
        self._set_rate(self._number("control_rate_hz", 100.0, low=0.0))
        self.vmax_rad_s = np.array(arm.vmax_rad_s, dtype=float)
        lo = [p.angle_counts(v - ANGLE_MARGIN_RAD) for v in arm.lower_rad]
        hi = [p.angle_counts(v + ANGLE_MARGIN_RAD) for v in arm.upper_rad]
        smax = [p.speed_counts(SPEED_PLAUSIBLE * v) for v in self.vmax_rad_s]
        self._codec = p.codec()
        self._bus_log = BusLog(self.log_path) if self.log_path else None
        self._listener = StatusListener(lo, hi, smax, self._bus_log.queue if self._bus_log else None)
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._clock = clock
        self._sync = 0  # the next sync counter
        self._alive = 0
        self.session = 0  # drawn at configure (p.new_session), 1 .. 255
        self._cycles = 0  # write() cycles since activation
        self._last_sync_t = -math.inf
        self._sync_t = [-math.inf] * 256  # per sync counter: when it was last sent (clock s)
        self._sync_on_time = bytearray(256)  # per sync counter: 1 when it counts towards a miss
        self._braked = False  # stop() engaged the brakes while ACTIVE: release before moving
        self.sent = {"frames": 0, "commands": 0, "send_errors": 0, "idle_syncs": 0}

    def set_control_rate(self, rate_hz: float) -> None:
        """:class:`hal.Clocked`: the daemon's control rate (Hz), before configure(). A
        ``control_rate_hz`` in the config must agree with it.
        Raises: DriverConfigError for a disagreement or a rate the bus cannot carry."""
        self._require("set_control_rate", (Lifecycle.UNCONFIGURED,))
        given = self.config.get("control_rate_hz")
        if given is not None and abs(float(given) - float(rate_hz)) > 1e-9:
            raise DriverConfigError(self.name, f"control_rate_hz: {given:g} Hz in the driver config, "
                                    f"but the daemon's loop.control_rate_hz is {rate_hz:g} Hz "
                                    "(allowed: the same, or leave it out: the daemon gives its own)")
        self._set_rate(float(rate_hz))

    def _set_rate(self, rate_hz: float) -> None:
        """The cycle rate (Hz) and the bus load it makes, checked against ``load_limit``."""
        load = p.bus_load(rate_hz, self.bus_config.get("bitrate", p.DEFAULT_BITRATE), self.load_limit)
        if load.worst > self.load_limit:
            raise DriverConfigError(self.name, f"control_rate_hz: {rate_hz:g} Hz puts "
                                    f"{100 * load.worst:.1f} % worst-case load on the bus, "
                                    f"above load_limit {100 * self.load_limit:.0f} % (allowed: "
                                    f"control_rate_hz <= {load.max_rate_hz:.0f} Hz at "
                                    f"bus.bitrate {load.bitrate:g}, or a higher bitrate)")
        self.rate_hz, self.period_s, self.load = rate_hz, 1.0 / rate_hz, load

    @property
    def counters(self) -> dict[str, int]:
        """Frames received by what became of them (``status`` kept, or a reason it was not), and
        frames sent (``commands`` of them), send errors, syncs sent by read() while write() was
        not cycling, write() cycles since activation."""
        return {**self._listener.counts, **self.sent, "cycles": self._cycles}

    # ------------------------------------------------------------------ lifecycle hooks

    def _on_configure(self) -> None:
        try:
            self._bus = p.open_bus(self.bus_config)
        except Exception as e:
            raise DriverFault(self.name, f"bus {self._bus_text()} did not open: "
                              f"{type(e).__name__}: {e}", "check bus.interface and bus.channel, and "
                              "that the interface (or the can_remote hub) is up") from e
        if self._bus_log is not None:
            self._bus_log.start()
        self.session = self._listener.session = p.new_session()
        self._notifier = self._start_notifier()
        log.info("%s: %s on %s; session 0x%02X", self.name, self.load.line(), self._bus_text(),
                 self.session)
        deadline = time.monotonic() + self.configure_timeout_s
        while True:
            self._send_sync()
            if self._listener.wait(lambda latest: all(latest), min(0.05, self.configure_timeout_s)):
                return
            self._check_intrusion()
            if time.monotonic() > deadline:
                raise CommunicationTimeout(
                    self.name, f"no status from axis {self._axes_without_status()} within "
                    f"configure_timeout_s = {self.configure_timeout_s:g} s on {self._bus_text()}",
                    "check that the servo controller (or pa10-servo-sim) is on this bus and on")

    def _start_notifier(self) -> can.Notifier:
        """The Notifier, created from a helper thread that first takes ``rx_priority`` (SCHED_FIFO):
        its receive thread inherits the policy, so statuses are taken in time on a loaded machine."""
        box: list = []

        def make():
            if self.rx_priority:
                try:
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rx_priority))
                except OSError as e:
                    log.warning("%s: rx_priority %d (SCHED_FIFO) not permitted (%s): the receive "
                                "thread runs on the normal scheduler", self.name, self.rx_priority, e)
            box.append(can.Notifier(self._bus, [self._listener], timeout=0.1))
        t = threading.Thread(target=make, name=f"{self.name} notifier start")
        t.start()
        t.join()
        return box[0]

    def _on_activate(self) -> None:
        self._check_intrusion()
        for command in (p.CTRL_CLEAR_ALARMS, p.CTRL_ENTER_CONTROL, p.CTRL_BRAKE_RELEASE):
            self._send(self._codec.control_frame(command, self.session))
        deadline = time.monotonic() + self.configure_timeout_s
        while True:
            k = self._send_sync()
            if self._listener.wait(lambda latest: all(r and r[1].echo == k and _ready(r[1].word)
                                                      for r in latest), 0.05):
                break
            self._check_intrusion()
            if time.monotonic() > deadline:
                latest = self._listener.latest
                bad = [f"{p.AXES[j]} {p.describe_word(r[1].word) if r else 'no status'}"
                       for j, r in enumerate(latest) if not (r and _ready(r[1].word))]
                held = any(r and r[1].word & p.ST_CONTROL and r[1].word & p.ST_BRAKE for r in latest)
                raise DriverFault(self.name, f"activation: axis {', '.join(bad) or '?'} not in "
                                  f"control mode with the brake released after "
                                  f"{self.configure_timeout_s:g} s" + (
                                      " (in control mode with the brake engaged: the servo did "
                                      f"not take session 0x{self.session:02X}; another controller "
                                      "holds it)" if held else ""),
                                  "stop the other controller (its STOP releases the servo) or "
                                  "clear the cause of the alarm (a limit, the amplifier), then "
                                  "activate again")
        self._cycles, self._braked = 0, False
        self._listener.cycle = 0

    def _on_deactivate(self) -> None:
        self._send(self._codec.control_frame(p.CTRL_STOP, self.session))

    def _on_shutdown(self) -> None:
        """Stop the Notifier, then close the bus in a helper thread so that a hub that hangs
        cannot hold shutdown() longer than HUB_SHUTDOWN_S."""
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
            self._notifier = None
        bus, self._bus = self._bus, None
        if bus is not None:
            t = threading.Thread(target=p.close_bus, args=(bus, self.name), daemon=True,
                                 name=f"{self.name} bus shutdown")
            t.start()
            t.join(HUB_SHUTDOWN_S)
        if self._bus_log is not None:
            self._bus_log.stop()

    # ------------------------------------------------------------------ I/O hooks

    def _read(self):
        if self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            self._check_intrusion()
        cycling = self._state is Lifecycle.ACTIVE and self._cycles and not self._braked
        if self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE) and not cycling and \
                self._clock() - self._last_sync_t > ON_TIME_PERIODS * self.period_s:
            k = self._send_sync()  # write() is not cycling: ask for a fresh status
            self.sent["idle_syncs"] += 1
            self._listener.wait(lambda latest: all(r and r[1].echo == k for r in latest),
                                self.status_wait_s)
        if self._state is Lifecycle.ACTIVE:
            self._check()
        latest = self._listener.latest
        nan = (math.nan, p.Status(0, 0, 0, 0))
        recs = [r or nan for r in latest]
        t = np.array([r[0] for r in recs])
        q = np.array([r[1].angle for r in recs], dtype=float) * p.RAD_PER_ANGLE_COUNT
        qdot = np.array([r[1].speed for r in recs], dtype=float) / p.SPEED_COUNTS_PER_RAD_S
        status = 0
        for r in recs:
            status |= r[1].word & (p.ST_ALARMS | p.ST_SERVO_OFF)
        return float(t.min()), q, qdot, status, t

    def _write(self, qdot_rad_s: np.ndarray) -> None:
        self._check()
        over = np.abs(qdot_rad_s) > VELOCITY_TOLERANCE * self.vmax_rad_s
        if over.any():
            j = int(np.argmax(over))
            names = ", ".join(f"{self.arm.joint_names[i]} {qdot_rad_s[i]:+.3f} rad/s (limit "
                              f"{self.vmax_rad_s[i]:.3f})" for i in np.flatnonzero(over))
            raise LimitFault(self.name, f"velocity command over {VELOCITY_TOLERANCE} x the limit: "
                             f"{names}; the arm was stopped", joint=self.arm.joint_names[j],
                             status=STATUS_VELOCITY_LIMIT)
        if self._braked:  # stop() engaged the brakes: release them before moving again
            self._send(self._codec.control_frame(p.CTRL_BRAKE_RELEASE, self.session))
            self._braked = False
        self._send_cycle(p.MODE_RUN, [p.speed_counts(min(max(v, -m), m)) for v, m in
                                      zip(qdot_rad_s.tolist(), self.vmax_rad_s.tolist())],
                         cycle=True)
        self._cycles += 1
        self._listener.cycle = self._cycles

    def _stop(self) -> None:
        """STOP first when the driver faulted (the servo leaves control mode), then one cycle of
        zero speed with the brakes engaged. A bus that is gone is recorded, not raised, once the
        driver is in ERROR (the servo's watchdog brakes a servo that hears nothing)."""
        if self._bus is None:
            return
        try:
            if self._state is not Lifecycle.ACTIVE:
                self._send(self._codec.control_frame(p.CTRL_STOP, self.session))
            self._send_cycle(p.MODE_HOLD, [0] * p.N_AXES)
            self._braked = True
        except DriverFault:
            if self._state is not Lifecycle.ERROR:
                raise

    # ------------------------------------------------------------------ the cycle

    def _send_cycle(self, mode: int, speeds: list[int], cycle: bool = False) -> None:
        self._alive = (self._alive + 1) & 0xFF
        for j, c in enumerate(speeds):
            self._send(self._codec.command(j, mode, self._alive, c, self.session))
            self.sent["commands"] += 1
        self._send_sync(cycle)

    def _send_sync(self, cycle: bool = False) -> int:
        """Send the next sync; ``cycle``: write()'s, which counts towards a missing status only
        when it was sent on time (within ON_TIME_PERIODS periods of the previous sync). The
        others (configure, activate, read() while not cycling) are paced by the driver itself
        and always count."""
        k = self._sync
        self._listener.expect(k)
        self._send(self._codec.sync_frame(k, self.period_s))
        self._sync = (k + 1) & 0xFF
        t = self._clock()
        self._sync_on_time[k] = not cycle or t - self._last_sync_t <= ON_TIME_PERIODS * self.period_s
        self._sync_t[k] = self._last_sync_t = t
        return k

    def _send(self, msg: can.Message) -> None:
        try:
            self._bus.send(msg, timeout=self.send_timeout_s)
        except Exception as e:  # can.CanError, or an OSError of a hub that went away
            self.sent["send_errors"] += 1
            raise DriverFault(self.name, f"bus error: sending frame 0x{msg.arbitration_id:03X} on "
                              f"{self._bus_text()} failed: {type(e).__name__}: {e}; the arm was "
                              "stopped", "check the bus (cable, interface, can_remote hub)") from e
        self.sent["frames"] += 1
        if self._bus_log is not None:
            msg.timestamp = time.time()
            self._bus_log.queue.put(msg)

    def _check_intrusion(self) -> None:
        """Raise the first frame of a second node, if one came."""
        text = self._listener.intrusion
        if text is not None:
            raise DriverFault(self.name, f"{text}; the arm was stopped", SECOND_NODE_ADVICE)

    def _check(self) -> None:
        """Raise the fault the newest statuses or the bus show, if any."""
        L = self._listener
        self._check_intrusion()
        if L.error is not None:
            raise DriverFault(self.name, f"bus error: {type(L.error).__name__}: {L.error} on "
                              f"{self._bus_text()}; the arm was stopped",
                              "check the bus (cable, interface, can_remote hub)")
        words = [r[1].word for r in L.latest]
        alarms = [j for j, w in enumerate(words) if w & p.ST_ALARMS]
        if alarms:
            timeout = [j for j in alarms if p.alarm_code(words[j]) == p.ALARM_COMM_TIMEOUT]
            j = (timeout or alarms)[0]
            text = "; ".join(f"axis {p.AXES[i]}: status {p.describe_word(words[i])}" for i in alarms)
            text += "; every axis braked, the arm was stopped"
            if timeout:
                raise CommunicationTimeout(self.name, f"the servo watchdog braked: {text}")
            bits = words[j] & (p.ST_LIMIT_POS | p.ST_LIMIT_NEG | p.ST_OVER_SPEED)
            if bits:
                raise LimitFault(self.name, text, joint=self.arm.joint_names[j],
                                 status=(bits & 0x3) | (STATUS_VELOCITY_LIMIT if bits & p.ST_OVER_SPEED else 0))
            raise DriverFault(self.name, text)
        off = [f"axis {p.AXES[j]}: {why}, status {p.describe_word(w)}" for j, w in enumerate(words)
               if (why := _fault_of(w)) is not None]
        if off:
            raise DriverFault(self.name, "; ".join(off) + "; the arm was stopped")
        if self._cycles:
            now, limit = self._clock(), self.status_missing_cycles
            for r in L.latest:
                if self._missing(r[1].echo, now) >= limit:
                    late = [f"{p.AXES[j]} ({self._missing(q[1].echo, now)} syncs sent on time "
                            f"unanswered, {(self._sync - 1 - q[1].echo) & 0xFF} since its last "
                            "status)" for j, q in enumerate(L.latest)
                            if self._missing(q[1].echo, now) >= limit]
                    raise CommunicationTimeout(self.name, f"no status from axis {', '.join(late)} "
                                               f"(limit status_missing_cycles = {limit}); the arm "
                                               "was stopped")

    def _missing(self, echo: int, now: float) -> int:
        """How many syncs sent after sync ``echo`` (an axis's newest status answers it) count as
        missed: those sent on time (see :meth:`_send_sync`) at least one period before ``now``,
        so that the answer had time to come. A stall of the driver itself (its syncs late, or
        sent in a burst after it) is not blamed on the servo. Stops counting at the limit."""
        n = (self._sync - 1 - echo) & 0xFF
        if n < self.status_missing_cycles:
            return n  # fewer syncs than the limit: cannot reach it (no loop on the hot path)
        count, due = 0, now - self.period_s
        for d in range(n):
            k = (self._sync - 1 - d) & 0xFF
            if self._sync_on_time[k] and self._sync_t[k] <= due:
                count += 1
                if count >= self.status_missing_cycles:
                    break
        return count

    # ------------------------------------------------------------------ config

    def _axes_without_status(self) -> str:
        return ", ".join(a for a, r in zip(p.AXES, self._listener.latest) if r is None)

    def _bus_text(self) -> str:
        return f"{self.bus_config.get('interface')} {self.bus_config.get('channel')}"

    def _bad(self, key: str, value) -> DriverConfigError:
        return DriverConfigError(self.name, f"{key}: {value!r} is not valid (allowed: {ALLOWED[key]})")

    def _number(self, key: str, default: float, low: float, high: float = math.inf,
                inclusive: bool = False) -> float:
        v = self.config.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v > high or v < low or (v == low and not inclusive):
            raise self._bad(key, v)
        return float(v)

    def _bus_config(self) -> dict:
        bus = self.config.get("bus")
        if not isinstance(bus, Mapping) or not isinstance(bus.get("interface"), str) or \
                "channel" not in bus:
            raise self._bad("bus", bus)
        bus = dict(bus)
        if bus.get("receive_own_messages"):
            raise DriverConfigError(self.name, "bus.receive_own_messages: true is not allowed (the "
                                    "driver takes any controller frame it receives for a second "
                                    "node's; allowed: false, or leave it out)")
        if bus["interface"] == "udp_multicast":
            raise DriverConfigError(self.name, "bus.interface: udp_multicast is not allowed (no "
                                    "multicast here; allowed: virtual, remote, socketcan, ...)")
        if bus["interface"] == "remote":
            url = urllib.parse.urlparse(str(bus["channel"]))
            if url.scheme != "ws" or url.hostname not in LOOPBACK or url.port is None:
                raise DriverConfigError(self.name, f"bus.channel: {bus['channel']!r} is not valid "
                                        "for interface remote (allowed: ws://127.0.0.1:PORT/, a hub "
                                        "on the loopback)")
        rate = bus.get("bitrate", p.DEFAULT_BITRATE)
        if isinstance(rate, bool) or not isinstance(rate, int) or not 10_000 <= rate <= 1_000_000:
            raise DriverConfigError(self.name, f"bus.bitrate: {rate!r} is not valid (allowed: an "
                                    "integer 10000 .. 1000000 bit/s, classic CAN)")
        return bus

    def _log_path(self) -> Path | None:
        v = self.config.get("log")
        if v is None:
            return None
        if not isinstance(v, str) or Path(v).suffix.lower() not in (".asc", ".blf"):
            raise self._bad("log", v)
        return Path(v)


def _ready(word: int) -> bool:
    """In control mode, servo on, brake released, no alarm."""
    return word & (p.ST_CONTROL | p.ST_BRAKE | p.ST_SERVO_OFF | p.ST_ALARMS) == p.ST_CONTROL


def _fault_of(word: int) -> str | None:
    """Why a status word without an alarm is a fault for an ACTIVE arm, or None."""
    if word & p.ST_SERVO_OFF:
        return "servo power off"
    if not word & p.ST_CONTROL:
        return "left control mode (a STOP from elsewhere?)"
    return None
