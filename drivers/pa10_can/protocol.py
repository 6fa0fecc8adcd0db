"""The PA10-over-CAN protocol of ``pa10.dbc`` (PROTOCOL.md): frame ids, the PA10's command and
status words, its units on the wire, frame encoding and decoding through cantools (the DBC is the
one statement of the layout), and the bus load of a control cycle.

Shared by the driver and the servo simulator; python-can's ``can.Message`` is the frame type.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import random
import secrets
import socket
from dataclasses import dataclass
from pathlib import Path

import can
import cantools

log = logging.getLogger("amsipd.drivers.pa10_can")

DBC_PATH = Path(__file__).with_name("pa10.dbc")
AXES = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
N_AXES = len(AXES)
ALL_AXES_MASK = (1 << N_AXES) - 1

CONTROL_ID = 0x010  # controller -> servo, not periodic: highest priority
SYNC_ID = 0x080  # controller -> servo, once per cycle, after the commands
CMD_BASE_ID = 0x101  # controller -> axis j: 0x101 + j
STATUS_BASE_ID = 0x181  # axis j -> controller: 0x181 + j
CMD_IDS = tuple(CMD_BASE_ID + j for j in range(N_AXES))
STATUS_IDS = tuple(STATUS_BASE_ID + j for j in range(N_AXES))
ID_NAMES = {CONTROL_ID: "PA10_Control", SYNC_ID: "PA10_Sync",
            **{i: f"PA10_Cmd_{a}" for i, a in zip(CMD_IDS, AXES)},
            **{i: f"PA10_Status_{a}" for i, a in zip(STATUS_IDS, AXES)}}

# PA10 units on the wire (docs/spec.md section 5)
ANGLE_COUNTS_PER_REV = 819200
SPEED_COUNTS_PER_RAD_S = 5000
TORQUE_COUNTS_RATED = 4096
RAD_PER_ANGLE_COUNT = 2.0 * math.pi / ANGLE_COUNTS_PER_REV
SPEED_COUNTS_MAX = 32767  # int16
ANGLE_COUNTS_MAX = 2**23 - 1  # int24: +-10.24 revolutions
SYNC_PERIOD_UNIT_S = 1e-4  # CyclePeriod: 100 us units

# the command (mode) word, bytes 0-1 of a command frame
MODE_SERVO_ON = 0x0001
MODE_BRAKE_RELEASE = 0x0002
MODE_TORQUE = 0x0004  # 0: speed mode
MODE_DEAD_MAN = 0x0008  # the enable switch is held
MODE_RESERVED = 0xFFF0
MODE_RUN = MODE_SERVO_ON | MODE_BRAKE_RELEASE | MODE_DEAD_MAN  # speed mode, moving
MODE_HOLD = MODE_SERVO_ON  # servo on, brake engaged, zero speed

# the status/alarm word, bytes 0-1 of a status frame (the PA10's own values where it has them)
ST_LIMIT_POS = 0x0001  # positive angle limit (alarm)
ST_LIMIT_NEG = 0x0002  # negative angle limit (alarm)
ST_OVER_SPEED = 0x0004  # a command above the axis's speed limit (alarm; ours)
ST_CMD_MISSED = 0x0008  # the last sync came without a fresh command (warning; ours)
ST_ALARM_CODE = 0x0FF0  # bits 4-11: the alarm code; 0x0FF0 (code 0xFF) = communication timeout
ST_BRAKE = 0x1000  # brake engaged (state)
ST_CONTROL = 0x2000  # in control mode (state)
ST_TORQUE = 0x4000  # torque mode active (state)
ST_SERVO_OFF = 0x8000  # servo power off
ST_ALARMS = ST_LIMIT_POS | ST_LIMIT_NEG | ST_OVER_SPEED | ST_ALARM_CODE

ALARM_COMM_TIMEOUT = 0xFF
ALARM_SECOND_CONTROLLER = 0x05  # ours: two commands for one axis in one cycle
ALARM_NAMES = {0x01: "servo amplifier", 0x02: "over-current", 0x03: "encoder",
               0x04: "over-temperature", ALARM_SECOND_CONTROLLER: "second controller",
               ALARM_COMM_TIMEOUT: "communication timeout"}

# control requests (PA10_Control.ControlCommand)
CTRL_ENTER_CONTROL = 1
CTRL_STOP = 2
CTRL_BRAKE_RELEASE = 3
CTRL_CLEAR_ALARMS = 4
CONTROL_NAMES = {CTRL_ENTER_CONTROL: "ENTER_CONTROL", CTRL_STOP: "STOP",
                 CTRL_BRAKE_RELEASE: "BRAKE_RELEASE", CTRL_CLEAR_ALARMS: "CLEAR_ALARMS"}
CONTROLLER_IDS = (CONTROL_ID, SYNC_ID, *CMD_IDS)  # the frames only the controller sends
HEX_BYTES_SHOWN = 8  # a foreign frame's data in a message: at most this many bytes, in hex


def alarm_code(word: int) -> int:
    """The alarm code field (bits 4-11) of a status word."""
    return (word & ST_ALARM_CODE) >> 4


def describe_word(word: int) -> str:
    """A status word in words, e.g. ``0x0FF0 (communication timeout)``."""
    parts = [name for bit, name in ((ST_LIMIT_POS, "positive angle limit"),
                                    (ST_LIMIT_NEG, "negative angle limit"),
                                    (ST_OVER_SPEED, "over speed"),
                                    (ST_SERVO_OFF, "servo power off")) if word & bit]
    code = alarm_code(word)
    if code:
        parts.append(ALARM_NAMES.get(code, f"alarm code 0x{code:02X}"))
    return f"0x{word:04X}" + (f" ({', '.join(parts)})" if parts else "")


def frame_text(msg: can.Message) -> str:
    """A frame for a message, bounded and printable whatever it holds: ``0x101 [8] 0B 00 ...``
    (its name in the DBC when it has one, at most HEX_BYTES_SHOWN data bytes in hex)."""
    data = bytes(msg.data or b"")
    shown = " ".join(f"{b:02X}" for b in data[:HEX_BYTES_SHOWN])
    more = f" ... ({len(data)} bytes)" if len(data) > HEX_BYTES_SHOWN else ""
    kind = "".join(k for k, on in ((" remote", msg.is_remote_frame), (" FD", msg.is_fd)) if on)
    name = "" if msg.is_extended_id else ID_NAMES.get(msg.arbitration_id, "")
    ident = f"0x{msg.arbitration_id:08X} extended" if msg.is_extended_id else f"0x{msg.arbitration_id:03X}"
    return (f"{name + ' ' if name else ''}{ident}{kind} [{msg.dlc}]"
            f"{' ' + shown if shown else ''}{more}")


@dataclass(frozen=True)
class Status:
    """One decoded status frame: ``word`` the PA10 status word, ``angle`` and ``speed`` in PA10
    counts, ``echo`` the sync counter it answers."""

    word: int
    angle: int
    speed: int
    echo: int


class Codec:
    """Encode and decode the DBC's frames (cantools), raw values = PA10 counts and words.

    Decoding raises ``ValueError`` (cantools' DecodeError is one) for a frame that does not fit
    its message; the callers count such frames. Encoding takes values the caller has put in range
    (``speed_counts``, ``angle_counts``, masked words and counters): cantools' range check
    (``strict``) is left off on this hot path; tests/can/test_pa10_can.py decodes what it sends.
    """

    def __init__(self, path: Path = DBC_PATH):
        self.db = cantools.database.load_file(str(path))
        self.control = self.db.get_message_by_frame_id(CONTROL_ID)
        self.sync = self.db.get_message_by_frame_id(SYNC_ID)
        self.cmd = tuple(self.db.get_message_by_frame_id(i) for i in CMD_IDS)
        self.status = tuple(self.db.get_message_by_frame_id(i) for i in STATUS_IDS)
        self._cmd_word = _word_signals(self.cmd[0])
        self._status_word = _word_signals(self.status[0])

    # ------------------------------------------------------------------ controller -> servo

    def command(self, axis: int, mode: int, alive: int, speed_counts: int, session: int,
                torque_counts: int = 0) -> can.Message:
        values = {name: (mode >> start) & mask for name, start, mask in self._cmd_word}
        values.update(AliveCounter=alive & 0xFF, Session=session & 0xFF, SpeedCmd=speed_counts,
                      TorqueCmd=torque_counts)
        return _frame(CMD_IDS[axis], self.cmd[axis].encode(values, scaling=False, strict=False))

    def sync_frame(self, counter: int, period_s: float) -> can.Message:
        units = min(max(round(period_s / SYNC_PERIOD_UNIT_S), 1), 0xFFFF)
        return _frame(SYNC_ID, self.sync.encode({"SyncCounter": counter & 0xFF, "CyclePeriod": units},
                                                scaling=False))

    def control_frame(self, command: int, session: int, mask: int = ALL_AXES_MASK) -> can.Message:
        return _frame(CONTROL_ID, self.control.encode({"ControlCommand": command, "AxisMask": mask,
                                                       "Session": session & 0xFF}, scaling=False))

    def decode_command(self, axis: int, data: bytes) -> tuple[int, int, int, int, int]:
        """(mode word, alive counter, speed counts, torque counts, session); mode includes
        reserved bits."""
        v = self.cmd[axis].decode(bytes(data), decode_choices=False, scaling=False)
        mode = sum(int(v[name]) << start for name, start, _ in self._cmd_word)
        return (mode, int(v["AliveCounter"]), int(v["SpeedCmd"]), int(v["TorqueCmd"]),
                int(v["Session"]))

    def decode_sync(self, data: bytes) -> tuple[int, float]:
        """(counter, cycle period s)."""
        v = self.sync.decode(bytes(data), decode_choices=False, scaling=False)
        return int(v["SyncCounter"]), int(v["CyclePeriod"]) * SYNC_PERIOD_UNIT_S

    def decode_control(self, data: bytes) -> tuple[int, int, int]:
        """(command, axis mask, session)."""
        v = self.control.decode(bytes(data), decode_choices=False, scaling=False)
        return int(v["ControlCommand"]), int(v["AxisMask"]), int(v["Session"])

    # ------------------------------------------------------------------ servo -> controller

    def status_frame(self, axis: int, st: Status) -> can.Message:
        values = {name: (st.word >> start) & mask for name, start, mask in self._status_word}
        values.update(Angle=st.angle, Speed=st.speed, SyncEcho=st.echo & 0xFF)
        return _frame(STATUS_IDS[axis], self.status[axis].encode(values, scaling=False, strict=False))

    def decode_status(self, axis: int, data: bytes) -> Status:
        v = self.status[axis].decode(bytes(data), decode_choices=False, scaling=False)
        word = sum(int(v[name]) << start for name, start, _ in self._status_word)
        return Status(word, int(v["Angle"]), int(v["Speed"]), int(v["SyncEcho"]))


@functools.lru_cache(maxsize=1)
def codec() -> Codec:
    """The one codec of the process (the DBC is parsed once)."""
    return Codec()


def _word_signals(message) -> tuple[tuple[str, int, int], ...]:
    """The signals that make up the 16-bit word in bytes 0-1: (name, start bit, mask)."""
    return tuple((s.name, s.start, (1 << s.length) - 1) for s in message.signals if s.start < 16)


def _frame(arbitration_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def open_bus(config: dict) -> can.BusABC:
    """``can.Bus(**config)``; a bus carried over TCP (python-can-remote's websocket) gets
    TCP_NODELAY, so that each frame leaves at once instead of waiting for the previous one's
    acknowledgement (Nagle's algorithm; the hub sets it on its side)."""
    bus = can.Bus(**config)
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_STREAM and \
            os.environ.get("PA10_CAN_NAGLE") != "1":
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return bus


def close_bus(bus: can.BusABC, name: str = "bus") -> None:
    """Shut a bus down; one that is already gone is marked shut down (python-can's base class)
    so that nothing tries again later from a garbage collection."""
    try:
        bus.shutdown()
    except Exception as e:  # noqa: BLE001 - a bus that is already gone cannot be closed better
        log.debug("%s: closing the bus: %s: %s", name, type(e).__name__, e)
        can.BusABC.shutdown(bus)


# --------------------------------------------------------------------------- units


def speed_counts(qdot_rad_s: float) -> int:
    """rad/s -> PA10 speed counts (rounded, saturated to int16)."""
    c = round(qdot_rad_s * SPEED_COUNTS_PER_RAD_S)
    return max(-SPEED_COUNTS_MAX, min(SPEED_COUNTS_MAX, c))


def angle_counts(q_rad: float) -> int:
    """rad -> PA10 angle counts (rounded, saturated to int24)."""
    c = round(q_rad / RAD_PER_ANGLE_COUNT)
    return max(-ANGLE_COUNTS_MAX, min(ANGLE_COUNTS_MAX, c))


def new_session() -> int:
    """A controller's session byte: random, 1 .. 255 (0 is no session)."""
    return secrets.randbelow(255) + 1


# --------------------------------------------------------------------------- bus load

# Classic CAN data frame, 11-bit id, n data bytes: SOF 1, id 11, RTR 1, IDE 1, r0 1, DLC 4,
# data 8n, CRC 15 (the stuffed part: 34 + 8n bits), then CRC delimiter 1, ACK 2, EOF 7 and the
# interframe space 3 (13 bits, never stuffed): 47 + 8n bits before stuffing.
CYCLE_FRAMES = ((8,) * N_AXES) + (3,) + ((8,) * N_AXES)  # commands, sync, statuses (DLC)
DEFAULT_BITRATE = 1_000_000


def frame_bits_worst(dlc: int) -> int:
    """Bits on the wire of a classic 11-bit data frame with the most stuff bits possible:
    ``47 + 8n + floor((34 + 8n - 1) / 4)`` (135 bits for 8 bytes)."""
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of this exact 11-bit data frame: its CRC-15 computed and its stuff bits
    counted (a stuff bit after every 5 equal bits from SOF to the end of the CRC)."""
    bits = [0] + [(arbitration_id >> (10 - i)) & 1 for i in range(11)] + [0, 0, 0]
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = 0
    for b in bits:
        top = ((crc >> 14) & 1) ^ b
        crc = (crc << 1) & 0x7FFF
        if top:
            crc ^= 0x4599
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, -1
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1
    return len(bits) + 13 + stuffed


@functools.lru_cache(maxsize=1)
def cycle_bits_typical() -> float:
    """Mean bits of one cycle's frames over 64 cycles of random payloads (fixed seed): the load
    to expect from data that look random, against the worst case of :func:`cycle_bits_worst`."""
    rnd = random.Random(20261215)
    ids = CMD_IDS + (SYNC_ID,) + STATUS_IDS
    total = 0
    for _ in range(64):
        for i, dlc in zip(ids, CYCLE_FRAMES):
            total += frame_bits(i, bytes(rnd.getrandbits(8) for _ in range(dlc)))
    return total / 64


def cycle_bits_worst() -> int:
    return sum(frame_bits_worst(d) for d in CYCLE_FRAMES)


@dataclass(frozen=True)
class BusLoad:
    """The bus load of a control cycle: ``rate_hz`` cycles per second at ``bitrate`` bit/s, each
    of ``frames`` frames (7 commands, 1 sync, 7 statuses) and ``bits_worst``/``bits_typical`` bits;
    ``worst``/``typical`` the fractions of the bus; ``max_rate_hz`` the highest rate for
    ``limit`` at the worst case."""

    rate_hz: float
    bitrate: float
    frames: int
    bits_worst: int
    bits_typical: float
    worst: float
    typical: float
    limit: float
    max_rate_hz: float

    def line(self) -> str:
        return (f"bus load at {self.rate_hz:g} Hz and {self.bitrate / 1e6:g} Mbit/s: "
                f"{100 * self.worst:.1f} % worst case, {100 * self.typical:.1f} % typical "
                f"({self.frames} frames, {self.bits_worst} bits worst / {self.bits_typical:.0f} "
                f"typical per cycle; limit {100 * self.limit:.0f} % allows up to "
                f"{self.max_rate_hz:.0f} Hz)")


def bus_load(rate_hz: float, bitrate: float = DEFAULT_BITRATE, limit: float = 0.7) -> BusLoad:
    """The load of ``rate_hz`` control cycles per second on a ``bitrate`` bus."""
    worst, typical = cycle_bits_worst(), cycle_bits_typical()
    return BusLoad(rate_hz, bitrate, len(CYCLE_FRAMES), worst, typical, rate_hz * worst / bitrate,
                   rate_hz * typical / bitrate, limit, limit * bitrate / worst)
