"""The PA10 servo controller simulated behind a python-can bus (the other end of ``pa10.dbc``,
PROTOCOL.md): :class:`ServoSim`, seven axes with a first-order velocity response and the PA10's
limits, a status reply to every sync, the watchdog, one bound controller, and faults on request.
In the same process as a test, or as the ``pa10-servo-sim`` process (:mod:`.servo_sim`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TextIO

import can
import numpy as np

from . import protocol as p

OVER_SPEED = 1.05  # a command above 1.05 x an axis's limit raises its over-speed alarm
SHUTDOWN_S = 2.0  # the longest close() waits for the bus to close

COUNTERS = ("command", "sync", "control", "status_sent", "bad_frame", "unknown_id", "bad_length",
            "out_of_range", "stale_alive", "not_in_control", "unsupported", "refused", "foreign",
            "foreign_session", "conflict", "decode_error", "lost_by_request", "status_dropped",
            "send_errors")


class ServoSim(can.Listener):
    """Seven PA10 servos behind one bus.

    Each axis follows its speed command with a first-order lag (time constant
    ``time_constant_s``); q integrates it, exactly for the command held between updates. The
    servo answers every sync with the status of every axis, echoing the sync counter; the
    commands received since the previous sync take effect at the sync.

    Modes (PROTOCOL.md): ENTER_CONTROL (servo on, brake engaged), BRAKE_RELEASE, STOP (brake,
    servo off, out of control mode), CLEAR_ALARMS. A fresh command (alive counter advanced) with
    servo on, brake release and dead-man bits moves the axis; one without brake release or
    dead-man brakes it. The watchdog is armed from the first fresh command after a brake release:
    an armed axis that gets no fresh command for ``watchdog_cycles`` syncs, or hears nothing for
    ``watchdog_cycles + 0.5`` cycle periods, trips (alarm code 0xFF, status word 0x0FF0). Any
    alarm (watchdog, an angle limit reached, an over-speed command, an alarm on request, the bus
    lost) brakes every axis at once and leaves control mode until CLEAR_ALARMS.

    The silence watchdog runs on the simulator's own tick count (at most 2 ticks per wake-up):
    a pause of the simulator's process is not taken for the controller's silence.

    One controller at a time: ENTER_CONTROL binds the axes it addresses to the session byte it
    carries; commands, BRAKE_RELEASE and CLEAR_ALARMS are taken only with that session, and an
    ENTER_CONTROL with another one is refused while the axes are in control mode. A refused
    frame (``foreign_session``) is counted and reported (:attr:`second_controller`,
    :meth:`take_report`). STOP is taken from anyone (a stop is always obeyed) and ends the
    binding. Two commands for one axis between two syncs (``conflict``: a second controller that
    copies the session) are both refused and alarm every axis (code 0x05, second controller).

    Faults on request (any thread): :meth:`drop_status`, :meth:`delay_status`,
    :meth:`drop_commands`, :meth:`raise_alarm`, :meth:`mute`. :attr:`counters` counts every
    frame by what became of it; :meth:`snapshot` is the servos' state.

    Parameters: ``bus`` a mapping for ``can.Bus(**bus)`` or an open bus; position limits
    ``lower_rad``/``upper_rad`` and ``vmax_rad_s`` (7,), from a robot file
    (:func:`.servo_sim.limits_from_robot`; no built-in ones); ``initial_q_rad``; ``time_constant_s``; ``watchdog_cycles``; ``clock``; ``record`` a text file that gets one
    CSV line per sync: ``monotonic s,sync counter,zero mask,applied`` (zero mask: bit j when axis
    j received a zero-speed command since the previous sync; applied: ``j:DATA HEX`` of each
    command that took effect at this sync, ``;``-separated).
    """

    def __init__(self, bus, lower_rad: Sequence[float], upper_rad: Sequence[float],
                 vmax_rad_s: Sequence[float], initial_q_rad: Sequence[float] | None = None, time_constant_s: float = 0.01,
                 watchdog_cycles: int = 3, clock: Callable[[], float] = time.monotonic,
                 record: TextIO | None = None):
        n = p.N_AXES
        self.lower = np.array(lower_rad, dtype=float)
        self.upper = np.array(upper_rad, dtype=float)
        self.vmax = np.array(vmax_rad_s, dtype=float)
        self.tau = float(time_constant_s)
        self.watchdog_cycles = int(watchdog_cycles)
        self._bus_spec = bus
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._clock = clock
        self._codec = p.codec()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._tick_thread: threading.Thread | None = None
        self.counters = dict.fromkeys(COUNTERS, 0)  # every frame once, by what became of it
        self.received = {"command": 0, "sync": 0, "control": 0}  # frames by id, whatever became of them
        self.trips: list[tuple[float, int, str]] = []  # (clock s, sync counter, why)
        self.bus_error: BaseException | None = None
        self.q = np.array(np.zeros(n) if initial_q_rad is None else initial_q_rad, dtype=float)
        self.qdot = np.zeros(n)
        self.cmd = np.zeros(n)  # the speed command in effect (rad/s)
        self.control = np.zeros(n, bool)
        self.servo_on = np.zeros(n, bool)
        self.brake = np.ones(n, bool)
        self.armed = np.zeros(n, bool)
        self.alarm_bits = np.zeros(n, int)  # ST_LIMIT_POS | ST_LIMIT_NEG | ST_OVER_SPEED
        self.alarm_code = np.zeros(n, int)
        self.missed = np.zeros(n, int)
        self._pending: list[tuple[int, int] | None] = [None] * n  # (mode, speed counts) since the last sync
        self._pending_raw: list[bytes] = [b""] * n  # that command's data (for the record)
        self.session = np.zeros(n, int)  # the session bound by ENTER_CONTROL (0: none)
        self.second_controller = {"refused": 0, "conflicts": 0, "foreign_stops": 0,
                                  "sessions": [], "first": None}  # frames of another controller
        self._report = {"refused": 0, "conflicts": 0, "foreign_stops": 0, "sessions": set(),
                        "first": None}  # the same since the last take_report()
        self._record = record
        self._zero_rx = 0  # bit j: axis j received a zero-speed command since the last sync
        self._last_alive: list[int | None] = [None] * n
        self._last_fresh_wd = np.zeros(n)  # watchdog clock of the last fresh command
        self.period_s = 0.01  # the controller's cycle period, from its syncs
        self.last_sync = -1
        self._t_last = clock()
        self._wd_clock = 0.0
        self._faults = {"drop_status": 0, "drop_axes": None, "delay_s": 0.0, "drop_commands": 0,
                        "mute": False}
        self._delayed: list[tuple[float, list[can.Message]]] = []
        self._sync_arrivals: list[float] = []  # clock times of the syncs that came while moving
        self._stop_from: int | None = None  # a STOP's session, while it is noted

    # ------------------------------------------------------------------ running

    def start(self) -> "ServoSim":
        """Open the bus (when given a mapping), start receiving and the watchdog tick."""
        self._bus = p.open_bus(self._bus_spec) if isinstance(self._bus_spec, Mapping) else self._bus_spec
        self._t_last = self._clock()
        self._notifier = can.Notifier(self._bus, [self], timeout=0.1)
        self._tick_thread = threading.Thread(target=self._tick_loop, daemon=True, name="servo-sim tick")
        self._tick_thread.start()
        return self

    def close(self) -> None:
        """Stop receiving and ticking; close the bus if it was opened here (bounded in time)."""
        self._stop.set()
        if self._tick_thread is not None:
            self._tick_thread.join(1.0)
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
        if self._bus is not None and isinstance(self._bus_spec, Mapping):
            t = threading.Thread(target=p.close_bus, args=(self._bus, "pa10-servo-sim"), daemon=True)
            t.start()
            t.join(SHUTDOWN_S)
        self._bus = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ faults on request

    def drop_status(self, syncs: int = 1, axes: Sequence[int] | None = None) -> None:
        """Do not send the status of ``axes`` (indices, default all) for the next ``syncs`` syncs."""
        with self._lock:
            self._faults.update(drop_status=int(syncs), drop_axes=None if axes is None else set(axes))

    def delay_status(self, seconds: float) -> None:
        """Send every status ``seconds`` late (0: on time)."""
        with self._lock:
            self._faults["delay_s"] = float(seconds)

    def drop_commands(self, syncs: int) -> None:
        """Lose every command frame until ``syncs`` syncs have passed, as a broken bus would."""
        with self._lock:
            self._faults["drop_commands"] = int(syncs)

    def raise_alarm(self, axis: int, code: int = 0x01) -> None:
        """A servo alarm (code, PROTOCOL.md) on ``axis``: every axis brakes."""
        with self._lock:
            self._advance()
            self.alarm_code[axis] = code & 0xFF
            self._brake_all(f"alarm 0x{code:02X} on request, axis {p.AXES[axis]}")

    def mute(self, on: bool = True) -> None:
        """Stop (or resume) answering; commands are still received."""
        with self._lock:
            self._faults["mute"] = bool(on)

    def snapshot(self) -> dict:
        """The servos now: q, qdot, cmd (rad, rad/s), status words, braked (every axis at rest
        with its brake engaged)."""
        with self._lock:
            self._advance()
            words = [self._word(j) for j in range(p.N_AXES)]
            return {"q": self.q.tolist(), "qdot": self.qdot.tolist(), "cmd": self.cmd.tolist(),
                    "words": words, "braked": bool(self.brake.all() and not self.qdot.any()),
                    "trips": list(self.trips), "counters": dict(self.counters),
                    "received": dict(self.received),
                    "second_controller": {**self.second_controller,
                                          "sessions": list(self.second_controller["sessions"])},
                    "session": self.session.tolist()}

    def sync_jitter(self) -> dict:
        """How regular the controller's syncs came while the axes moved: the deviation of each
        interval from the controller's period (ms), p50/p99/max, and the number of intervals."""
        with self._lock:
            t = np.array(self._sync_arrivals)
        dt = np.diff(t)
        dev = np.abs(dt[dt < 10 * self.period_s] - self.period_s) * 1e3  # one motion at a time
        if not dev.size:
            return {"intervals": 0}
        return {"intervals": int(dev.size), "p50_ms": float(np.percentile(dev, 50)),
                "p99_ms": float(np.percentile(dev, 99)), "max_ms": float(dev.max())}

    # ------------------------------------------------------------------ frames in

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            try:
                kind, out = self._take(msg)
            except Exception:  # noqa: BLE001 - a frame must never stop the receive thread
                kind, out = "decode_error", []
            self.counters[kind] += 1
        self._send(out)

    def on_error(self, exc: Exception) -> None:
        """The bus failed (the hub went away): brake, remember why; do not spin on a dead bus."""
        with self._lock:
            if self.bus_error is None:
                self.bus_error = exc
                self._advance()
                self._brake_all(f"bus lost: {type(exc).__name__}")
        time.sleep(0.05)

    def _take(self, msg: can.Message) -> tuple[str, list[can.Message]]:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            return "bad_frame", []
        i, data = msg.arbitration_id, bytes(msg.data)
        kind = "command" if i in p.CMD_IDS else "sync" if i == p.SYNC_ID else "control" if i == p.CONTROL_ID else None
        if kind:
            self.received[kind] += 1
        if i == p.SYNC_ID:
            if len(data) != 3:
                return "bad_length", []
            k, period = self._codec.decode_sync(data)
            return "sync", self._on_sync(k, period)
        if i == p.CONTROL_ID:
            if len(data) != 3:
                return "bad_length", []
            command, mask, session = self._codec.decode_control(data)
            kind = self._on_control(command, mask, session)
        elif i in p.CMD_IDS:
            if len(data) != 8:
                return "bad_length", []
            j = i - p.CMD_BASE_ID
            mode, alive, speed, torque, session = self._codec.decode_command(j, data)
            if speed == 0:
                self._zero_rx |= 1 << j
            kind = self._on_command(j, mode, alive, speed, torque, session)
            if kind == "command" and self._record is not None:
                self._pending_raw[j] = data
        else:
            return ("foreign" if i in p.STATUS_IDS else "unknown_id"), []
        if kind in ("foreign_session", "conflict") or kind == "control" and self._stop_from is not None:
            self._note_second(kind, msg, session)
        return kind, []

    def _note_second(self, kind: str, msg: can.Message, session: int) -> None:
        """Count a frame of another controller for the summary and the next report."""
        key = {"foreign_session": "refused", "conflict": "conflicts"}.get(kind, "foreign_stops")
        self._stop_from = None
        for rec in (self.second_controller, self._report):
            rec[key] += 1
            if rec["first"] is None:
                rec["first"] = p.frame_text(msg)
        if session not in self.second_controller["sessions"]:
            self.second_controller["sessions"].append(session)
        self._report["sessions"].add(session)

    def take_report(self) -> str | None:
        """One line about the frames of another controller since the last call, or None."""
        with self._lock:
            r = self._report
            if not (r["refused"] or r["conflicts"] or r["foreign_stops"]):
                return None
            bound = sorted({int(v) for v in self.session if v}) or ["none"]
            line = (f"a second controller on the bus: {r['refused']} frame(s) refused (another "
                    f"session), {r['conflicts']} conflict(s) (two commands for an axis in one "
                    f"cycle), {r['foreign_stops']} STOP(s) obeyed from another session; sessions "
                    f"{', '.join(f'0x{v:02X}' for v in sorted(r['sessions']))}, bound "
                    f"{', '.join(v if isinstance(v, str) else f'0x{v:02X}' for v in bound)}; "
                    f"first: {r['first']}")
            self._report = {"refused": 0, "conflicts": 0, "foreign_stops": 0, "sessions": set(),
                            "first": None}
            return line

    def _on_control(self, command: int, mask: int, session: int) -> str:
        axes = np.array([(mask >> j) & 1 for j in range(p.N_AXES)], bool)
        if command not in p.CONTROL_NAMES or not axes.any() or mask > p.ALL_AXES_MASK:
            return "out_of_range"
        self._advance()
        held = axes & self.control  # the addressed axes a controller holds
        other = bool((held & (self.session != session)).any())
        if command == p.CTRL_STOP:  # from anyone: a stop is always obeyed
            self._stop_from = session if other else None
            self._brake(axes)
            self.control[axes] = self.servo_on[axes] = False
            self.session[axes] = 0
            return "control"
        if other or session == 0:
            return "foreign_session"  # another controller holds these axes, or no session at all
        if command == p.CTRL_ENTER_CONTROL:
            if (self.alarm_code | self.alarm_bits).any():
                return "refused"  # alarms first: CLEAR_ALARMS
            self.control[axes] = self.servo_on[axes] = True
            self.session[axes] = session
            self._brake(axes)
            for j in np.flatnonzero(axes):
                self._last_alive[j] = None  # the controller's counter may start anywhere
        elif command == p.CTRL_BRAKE_RELEASE:
            self.brake[axes & self.control] = False
        else:  # CLEAR_ALARMS
            self.alarm_code[axes] = self.alarm_bits[axes] = self.missed[axes] = 0
        return "control"

    def _on_command(self, j: int, mode: int, alive: int, speed: int, torque: int,
                    session: int) -> str:
        if self._faults["drop_commands"] > 0:
            return "lost_by_request"
        if mode & p.MODE_RESERVED or torque and not mode & p.MODE_TORQUE:
            return "out_of_range"
        if not self.control[j]:
            return "not_in_control"
        if session != self.session[j]:
            return "foreign_session"  # not the controller that entered control mode
        if self._pending[j] is not None:  # a second command for this axis in one cycle
            self._pending[j] = None
            self.alarm_code[j] = p.ALARM_SECOND_CONTROLLER
            self._brake_all(f"second controller: two commands for {p.AXES[j]} in one cycle "
                            f"(session 0x{session:02X})")
            return "conflict"
        last = self._last_alive[j]
        if last is not None and not 0 < (alive - last) & 0xFF < 128:
            return "stale_alive"  # repeated, or older than the last one taken
        self._last_alive[j] = alive
        if mode & p.MODE_TORQUE:
            return "unsupported"  # speed mode only
        if abs(speed) > OVER_SPEED * self.vmax[j] * p.SPEED_COUNTS_PER_RAD_S:
            self._advance()
            self.alarm_bits[j] |= p.ST_OVER_SPEED
            self._brake_all(f"over-speed command on {p.AXES[j]}: {speed} counts")
            return "out_of_range"
        self._pending[j] = (mode, speed)
        return "command"

    def _on_sync(self, k: int, period_s: float) -> list[can.Message]:
        if period_s > 0:
            self.period_s = period_s
        t_arrival = self._clock()
        self.last_sync = k
        self._advance()
        lost = self._faults["drop_commands"] > 0
        if lost:
            self._faults["drop_commands"] -= 1
        applied = []
        for j in range(p.N_AXES):
            pend, self._pending[j] = self._pending[j], None
            if pend is not None and self.control[j]:
                self._apply(j, *pend)
                if self._record is not None:
                    applied.append(f"{j}:{self._pending_raw[j].hex(' ').upper()}")
            elif self.armed[j]:
                self.missed[j] += 1
                if self.missed[j] >= self.watchdog_cycles:
                    self.alarm_code[j] = p.ALARM_COMM_TIMEOUT
                    self._brake_all(f"watchdog: {self.missed[j]} cycles without a command on "
                                    f"{p.AXES[j]}", k)
        if self.armed.any():  # moving on: the controller's cycle as the servo sees it
            self._sync_arrivals.append(t_arrival)
        if self._record is not None:
            self._record.write(f"{t_arrival:.6f},{k},{self._zero_rx},{';'.join(applied)}\n")
        self._zero_rx = 0
        return self._status_frames(k)

    def _apply(self, j: int, mode: int, speed: int) -> None:
        if not mode & p.MODE_SERVO_ON:
            self._brake(np.arange(p.N_AXES) == j)
            self.control[j] = self.servo_on[j] = False
            self.session[j] = 0
            return
        self.missed[j] = 0
        if not (mode & p.MODE_BRAKE_RELEASE and mode & p.MODE_DEAD_MAN) or self.brake[j]:
            self._brake(np.arange(p.N_AXES) == j)  # brake held, or engaged now (re-release needed)
            return
        self.cmd[j] = speed / p.SPEED_COUNTS_PER_RAD_S
        self.armed[j] = True
        self._last_fresh_wd[j] = self._wd_clock

    # ------------------------------------------------------------------ frames out

    def _status_frames(self, k: int) -> list[can.Message]:
        f = self._faults
        if f["mute"]:
            return []
        drop = f["drop_axes"] if f["drop_status"] > 0 else set()
        if f["drop_status"] > 0:
            f["drop_status"] -= 1
            drop = set(range(p.N_AXES)) if drop is None else drop
        out = []
        angles = np.clip(np.rint(self.q / p.RAD_PER_ANGLE_COUNT), -p.ANGLE_COUNTS_MAX, p.ANGLE_COUNTS_MAX)
        speeds = np.clip(np.rint(self.qdot * p.SPEED_COUNTS_PER_RAD_S), -p.SPEED_COUNTS_MAX, p.SPEED_COUNTS_MAX)
        for j, a, v in zip(range(p.N_AXES), angles.astype(int).tolist(), speeds.astype(int).tolist()):
            if j in drop:
                self.counters["status_dropped"] += 1
                continue
            out.append(self._codec.status_frame(j, p.Status(self._word(j), a, v, k)))
        if f["delay_s"] > 0 and out:
            self._delayed.append((self._clock() + f["delay_s"], out))
            return []
        return out

    def _send(self, msgs: list[can.Message]) -> None:
        bus = self._bus
        for m in msgs:
            try:
                bus.send(m, timeout=0.005)
                self.counters["status_sent"] += 1
            except Exception:  # noqa: BLE001 - a bus that is gone: counted; on_error brakes
                self.counters["send_errors"] += 1

    def _word(self, j: int) -> int:
        w = int(self.alarm_bits[j]) | (int(self.alarm_code[j]) << 4)
        w |= p.ST_CMD_MISSED if self.missed[j] else 0
        w |= p.ST_BRAKE if self.brake[j] else 0
        w |= p.ST_CONTROL if self.control[j] else 0
        w |= 0 if self.servo_on[j] else p.ST_SERVO_OFF
        return w

    # ------------------------------------------------------------------ the servos

    def _tick_loop(self) -> None:
        tick_last = self._clock()
        while True:
            with self._lock:
                tick = min(max(self.period_s / 2, 0.001), 0.005)
                due = min((t for t, _ in self._delayed), default=math.inf)
            if self._stop.wait(max(0.0, min(tick, due - self._clock()))):
                return
            now = self._clock()
            out = []
            with self._lock:
                self._wd_clock += min(now - tick_last, 2 * tick)
                tick_last = now
                self._advance()
                late = self._wd_clock - self._last_fresh_wd > (self.watchdog_cycles + 0.5) * self.period_s
                if (self.armed & late).any():
                    j = int(np.argmax(self.armed & late))
                    self.alarm_code[self.armed & late] = p.ALARM_COMM_TIMEOUT
                    self._brake_all(f"watchdog: no command on {p.AXES[j]} for "
                                    f"{self.watchdog_cycles} cycle periods", self.last_sync)
                ready = [m for t, ms in self._delayed if t <= now for m in ms]
                self._delayed = [(t, ms) for t, ms in self._delayed if t > now]
                out = ready
            self._send(out)

    def _advance(self) -> None:
        """Integrate from the last update to now under the command in effect (exact for the
        first-order lag); an axis passing a position limit stops there with its limit alarm."""
        now = self._clock()
        dt, self._t_last = now - self._t_last, now
        if dt <= 0:
            return
        if self.tau > 0:
            decay = math.exp(-dt / self.tau)
            lag = self.qdot - self.cmd
            step = self.cmd * dt + lag * (self.tau * (1.0 - decay))
            self.qdot = self.cmd + lag * decay
        else:
            step = self.cmd * dt
            self.qdot = self.cmd.copy()
        self.q = self.q + step
        over, under = self.q > self.upper, self.q < self.lower
        if over.any() or under.any():
            self.q = np.clip(self.q, self.lower, self.upper)
            self.alarm_bits[over] |= p.ST_LIMIT_POS
            self.alarm_bits[under] |= p.ST_LIMIT_NEG
            self._brake_all("angle limit on " + ", ".join(p.AXES[j] for j in np.flatnonzero(over | under)))

    def _brake(self, axes: np.ndarray) -> None:
        self.cmd[axes] = self.qdot[axes] = 0.0
        self.brake[axes] = True
        self.armed[axes] = False
        self.missed[axes] = 0

    def _brake_all(self, why: str, sync: int | None = None) -> None:
        """Any alarm: every axis brakes at once and leaves control mode."""
        self._brake(np.ones(p.N_AXES, bool))
        self.control[:] = self.servo_on[:] = False
        self.session[:] = 0
        self._pending[:] = [None] * p.N_AXES
        self.trips.append((self._clock(), self.last_sync if sync is None else sync, why))
