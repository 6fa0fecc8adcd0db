"""What the CAN benches and the CAN tests share (bench/ is on the tests' path, so both import
this by name): whether this machine has a SocketCAN vcan0, and a rogue second node on the bus
built from PROTOCOL.md's byte layout (the tests' fault cases and bench/faults_can.py's)."""

from __future__ import annotations

import time
from pathlib import Path

import can

from drivers.pa10_can import protocol as p
from drivers.pa10_can.protocol import close_bus, open_bus

HAS_VCAN = Path("/sys/class/net/vcan0").exists()
NO_VCAN = ("no vcan0 on this machine: its kernel has no SocketCAN (docs/spec.md section 6); the same test "
           "bodies run where `ip link add dev vcan0 type vcan && ip link set up vcan0` works")


# --------------------------------------------------------------------------- a second node

ROGUE_SPEED_COUNTS = 2750  # 0.55 rad/s on every axis: inside every limit, never what MOVE commands
ROGUE_KINDS = ("statuses", "commands", "commands_own_session", "sync", "control")


class Rogue(can.Listener):
    """A second node on the bus, on a connection of its own, built from the documented byte
    layout (PROTOCOL.md), not from the driver's codec. Passive until :meth:`start`, then by
    ``kind``:

    - ``statuses``: answers every sync with a forged status per axis (the servo's last status
      word, its angle + 0.1 rad, zero speed, the sync's counter);
    - ``commands``: copies every command of the controller one alive step ahead at
      ROGUE_SPEED_COUNTS, session byte and all; ``commands_own_session``: the same with a
      session byte of its own (a second controller);
    - ``sync``: one sync with the counter the controller sends next;
    - ``control``: one ENTER_CONTROL with a session of its own.

    ``sent``: (monotonic s, id, data) of every frame it sent; ``first_t`` the first one's time."""

    def __init__(self, bus_config: dict, kind: str):
        assert kind in ROGUE_KINDS, kind
        self.kind = kind
        self.active = False
        self.sent: list[tuple[float, int, bytes]] = []
        self.last_status: list[bytes | None] = [None] * p.N_AXES
        self.last_sync = -1
        self.their_session = 0
        self.errors = 0
        self.bus = open_bus(bus_config)
        self.notifier = can.Notifier(self.bus, [self], timeout=0.1)

    @property
    def first_t(self) -> float | None:
        return self.sent[0][0] if self.sent else None

    @property
    def own_session(self) -> int:
        return 0xA5 if self.their_session != 0xA5 else 0x5A

    def frames(self) -> frozenset:
        """Its frames as (id, data) pairs (for Rig.assert_nothing_moves)."""
        return frozenset((i, d) for _, i, d in self.sent)

    def start(self) -> None:
        self.active = True
        if self.kind == "sync":
            period = 200  # 20 ms in 100 us units
            self._send(0x080, bytes([(self.last_sync + 1) & 0xFF, period & 0xFF, period >> 8]))
        elif self.kind == "control":
            self._send(0x010, bytes([1, 0x7F, self.own_session]))  # ENTER_CONTROL, all axes

    def on_message_received(self, m: can.Message) -> None:
        if m.is_error_frame or m.is_extended_id:
            return
        i, d = m.arbitration_id, bytes(m.data)
        if 0x181 <= i <= 0x187 and len(d) == 8:
            self.last_status[i - 0x181] = d
        elif 0x101 <= i <= 0x107 and len(d) == 8:
            self.their_session = d[3]
        elif i == 0x080 and d:
            self.last_sync = d[0]
        if not self.active:
            return
        if self.kind == "statuses" and i == 0x080 and d:
            for j, base in enumerate(self.last_status):
                if base is not None:
                    angle = int.from_bytes(base[2:5], "little", signed=True) + 13038  # + 0.1 rad
                    self._send(0x181 + j, base[0:2] + angle.to_bytes(3, "little", signed=True)
                               + bytes([0, 0, d[0]]))
        elif self.kind.startswith("commands") and 0x101 <= i <= 0x107 and len(d) == 8:
            session = d[3] if self.kind == "commands" else self.own_session
            self._send(i, d[0:2] + bytes([(d[2] + 1) & 0xFF, session])
                       + ROGUE_SPEED_COUNTS.to_bytes(2, "little", signed=True) + d[6:8])

    def on_error(self, exc: Exception) -> None:
        self.errors += 1
        time.sleep(0.05)

    def _send(self, i: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=i, data=data, is_extended_id=False), timeout=0.01)
            self.sent.append((time.monotonic(), i, data))
        except Exception:  # noqa: BLE001 - a bus that went away: counted
            self.errors += 1

    def close(self) -> None:
        self.active = False
        self.notifier.stop(1.0)
        close_bus(self.bus)
