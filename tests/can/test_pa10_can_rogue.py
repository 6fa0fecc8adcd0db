"""A second node on the PA10's CAN bus (issue 22, item 3): the driver faults within one cycle
naming what the node sent, and the servo never moves on that node's commands. The same bodies
on the in-process virtual bus and through a python-can-remote hub; the rogue is a client of its
own on the bus, built from the documented byte layout, not from the driver's codec."""

from __future__ import annotations

import re

import pytest
from helpers.can_rig import (MOVE, RATE_HZ, ROGUE_SPEED_COUNTS, Rogue, arm, cycle, fault_bus, module_hub,
                     rig_factory)

from drivers.pa10_can import ServoSim
from drivers.pa10_can import protocol as p
from hal import DriverFault, Lifecycle

__all__ = ["arm", "fault_bus", "module_hub", "rig_factory"]  # fixtures, used by name
START = 10  # the cycle at which the rogue starts
NAMED = re.compile(r"a second node is on the bus: it sent PA10_\w+ 0x[0-9A-F]{3} \[\d\]( [0-9A-F]{2})+: ")


def _recording(sim: ServoSim) -> list:
    """Every speed (counts) the servo put into effect, with the axis: (j, speed)."""
    applied = []
    take = sim._apply

    def apply(j, mode, speed):
        applied.append((j, speed))
        take(j, mode, speed)
    sim._apply = apply
    return applied


@pytest.mark.parametrize("kind", ["statuses", "commands", "commands_own_session", "sync", "control"])
def test_a_second_node_faults_the_driver_within_one_cycle_naming_its_frame(fault_bus, rig_factory, kind):
    rig = rig_factory(fault_bus)  # the real 3-cycle limits
    applied = _recording(rig.sim)
    rogue = Rogue(fault_bus.config(), kind)
    try:
        n, err = cycle(rig.driver, 60, MOVE, RATE_HZ, lambda k: rogue.start() if k == START else None)
    finally:
        rogue.close()
    assert isinstance(err, DriverFault) and NAMED.search(str(err)), err
    assert rig.driver.state is Lifecycle.ERROR
    text = str(err)
    assert any(" ".join(f"{b:02X}" for b in data) in text for _, _, data in rogue.sent), (text, rogue.sent[:3])
    # within one cycle: the first read() or write() after the frame reached the driver raised it
    L = rig.driver._listener
    assert L.intrusion_cycle is not None and rig.driver.counters["cycles"] - L.intrusion_cycle <= 1
    assert n >= START  # nothing else faulted it before
    # the servo never took the rogue's speed; it stopped with the driver's STOP
    assert not [a for a in applied if a[1] == ROGUE_SPEED_COUNTS], applied[-10:]
    rig.settle()
    rig.assert_nothing_moves(ignore=rogue.frames())


def test_the_servo_refuses_a_second_controllers_commands_and_reports_it(fault_bus, rig_factory):
    """A second controller with its own session: every command it sends is refused, counted and
    reported; the arm goes on at the driver's speed until the driver stops it."""
    rig = rig_factory(fault_bus)
    applied = _recording(rig.sim)
    rogue = Rogue(fault_bus.config(), "commands_own_session")
    try:
        cycle(rig.driver, 60, MOVE, RATE_HZ, lambda k: rogue.start() if k == START else None)
        rig.settle()
    finally:
        rogue.close()
    snap = rig.sim.snapshot()
    sc = snap["second_controller"]
    refused = snap["counters"]["foreign_session"]
    assert refused >= 1 and sc["refused"] == refused and rogue.own_session in sc["sessions"], sc
    assert sc["first"].startswith("PA10_Cmd_") and f"{rogue.own_session:02X}" in sc["first"], sc
    line = rig.sim.take_report()
    assert line and f"{refused} frame(s) refused" in line and f"0x{rogue.own_session:02X}" in line, line
    assert rig.sim.take_report() is None  # one line per interval, not per frame
    assert not [a for a in applied if a[1] == ROGUE_SPEED_COUNTS]


def _enter(sim: ServoSim, session: int) -> None:
    c = p.codec()
    for f in (c.control_frame(p.CTRL_CLEAR_ALARMS, session), c.control_frame(p.CTRL_ENTER_CONTROL, session),
              c.control_frame(p.CTRL_BRAKE_RELEASE, session), c.command(0, p.MODE_RUN, 1, 1000, session),
              c.sync_frame(1, 0.02)):
        sim.on_message_received(f)


def test_the_servo_binds_the_session_of_enter_control(arm):
    """ENTER_CONTROL binds; another session's ENTER_CONTROL, BRAKE_RELEASE, CLEAR_ALARMS and
    commands are refused while bound; session 0 is none; a STOP from anyone is obeyed and ends
    the binding, after which another controller may enter."""
    c = p.codec()
    sim = ServoSim({"interface": "virtual", "channel": "session-bind"}, arm.lower_rad, arm.upper_rad,
                   arm.vmax_rad_s, time_constant_s=0.0).start()
    try:
        _enter(sim, 0x21)
        assert sim.snapshot()["cmd"][0] == pytest.approx(0.2) and sim.snapshot()["session"][0] == 0x21
        before = sim.counters["foreign_session"]
        for f in (c.control_frame(p.CTRL_ENTER_CONTROL, 0x22), c.control_frame(p.CTRL_BRAKE_RELEASE, 0x22),
                  c.control_frame(p.CTRL_CLEAR_ALARMS, 0x22), c.command(0, p.MODE_RUN, 2, 4000, 0x22),
                  c.command(0, p.MODE_RUN, 2, 4000, 0), c.sync_frame(2, 0.02)):
            sim.on_message_received(f)
        assert sim.counters["foreign_session"] == before + 5
        assert sim.snapshot()["cmd"][0] == pytest.approx(0.2)  # the 0.8 rad/s was not taken
        sim.on_message_received(c.control_frame(p.CTRL_STOP, 0x22))  # a stop from anyone
        snap = sim.snapshot()
        assert snap["braked"] and not any(snap["session"]) and snap["second_controller"]["foreign_stops"] == 1
        _enter(sim, 0x22)  # released: the other controller may enter now
        assert sim.snapshot()["session"][0] == 0x22 and sim.snapshot()["cmd"][0] == pytest.approx(0.2)
        sim.on_message_received(c.control_frame(p.CTRL_ENTER_CONTROL, 0))
        assert sim.counters["foreign_session"] == before + 6  # no session is no controller
    finally:
        sim.close()


def test_two_commands_for_an_axis_in_one_cycle_alarm_the_servo(arm):
    """A second controller that copies the session: its command and the driver's meet in one
    cycle; neither is taken and every axis brakes with alarm code 0x05 (second controller)."""
    c = p.codec()
    sim = ServoSim({"interface": "virtual", "channel": "session-conflict"}, arm.lower_rad, arm.upper_rad,
                   arm.vmax_rad_s, time_constant_s=0.0).start()
    try:
        _enter(sim, 0x33)
        for f in (c.command(0, p.MODE_RUN, 3, 4000, 0x33), c.command(0, p.MODE_RUN, 2, 1000, 0x33),
                  c.sync_frame(2, 0.02)):
            sim.on_message_received(f)
        snap = sim.snapshot()
        assert sim.counters["conflict"] == 1 and snap["braked"] and not any(snap["cmd"])
        assert p.alarm_code(snap["words"][0]) == p.ALARM_SECOND_CONTROLLER
        assert "second controller" in p.describe_word(snap["words"][0]) and "second controller" in sim.trips[-1][2]
    finally:
        sim.close()


def test_the_driver_refuses_a_bus_that_gives_it_its_own_frames(arm):
    from hal import DriverConfigError

    with pytest.raises(DriverConfigError, match="receive_own_messages"):
        from drivers.pa10_can import Pa10CanDriver

        Pa10CanDriver(arm, {"bus": {"interface": "virtual", "channel": "own", "receive_own_messages": True}})
