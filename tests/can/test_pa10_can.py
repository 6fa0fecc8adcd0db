"""The PA10 CAN driver and its servo simulator on three buses with one set of test bodies:
``virtual`` in this process, ``remote`` through a python-can-remote hub in its own process
(127.0.0.1, a free port), ``socketcan`` on vcan0 where it exists. Every "nothing keeps moving"
check reads the servo's own state and the frames on the bus, decoded by an independent client
with its own copy of the DBC."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time

import can
import cantools
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from helpers.tier import examples
from helpers.can_rig import (DBC, MOVE, Q0, RATE_HZ, ROOT, RT_PRIORITY, STALL_TOLERANT, BusEnv, Monitor,
                     arm, bus, cycle, fault_bus, in_fifo_thread, module_hub, rig_factory,
                     sim_process)

from drivers.pa10_can import Pa10CanDriver, ServoSim
from drivers.pa10_can import protocol as p
from drivers.pa10_can.listener import StatusListener
from hal import CommunicationTimeout, DriverConfigError, DriverFault, Lifecycle, LimitFault

# --------------------------------------------------------------------------- protocol


def test_dbc_loads_and_carries_the_pa10_words_and_units():
    db = cantools.database.load_file(str(DBC))
    ids = {m.frame_id for m in db.messages}
    assert ids == {p.CONTROL_ID, p.SYNC_ID, *p.CMD_IDS, *p.STATUS_IDS}
    c = p.codec()
    # 0.5 rad/s is 2500 PA10 speed counts; an independent decode gives both views
    f = c.command(2, p.MODE_RUN, 7, p.speed_counts(0.5), 0x5A)
    raw = db.decode_message(f.arbitration_id, f.data, scaling=False, decode_choices=False)
    phys = db.decode_message(f.arbitration_id, f.data, decode_choices=False)
    assert raw["SpeedCmd"] == 2500 and phys["SpeedCmd"] == pytest.approx(0.5)
    assert raw["Session"] == 0x5A == f.data[3] and raw["AliveCounter"] == 7
    assert f.data[0] | f.data[1] << 8 == p.MODE_RUN  # bytes 0-1: the PA10 command word
    # the control frame carries the session that ENTER_CONTROL binds
    ctl = c.control_frame(p.CTRL_ENTER_CONTROL, 0xC3, 0x05)
    v = db.decode_message(ctl.arbitration_id, ctl.data)
    assert len(ctl.data) == 3 and v == {"ControlCommand": "ENTER_CONTROL", "AxisMask": 5, "Session": 0xC3}
    # a quarter turn is 204800 angle counts; the status word 0x0FF0 is "communication timeout"
    st = c.status_frame(4, p.Status(0x0FF0 | p.ST_BRAKE, p.angle_counts(math.pi / 2), -5000, 9))
    v = db.decode_message(st.arbitration_id, st.data)
    assert v["Angle"] == pytest.approx(math.pi / 2) and v["Speed"] == pytest.approx(-1.0)
    assert str(v["AlarmCode"]) == "COMM_TIMEOUT" and st.data[0] | st.data[1] << 8 == 0x1FF0
    assert c.decode_status(4, st.data).angle == 204800


def test_bus_load_worst_case_and_exact_stuffing():
    assert p.frame_bits_worst(8) == 135 and p.frame_bits_worst(0) == 55  # textbook values
    rnd = np.random.default_rng(1)
    for _ in range(300):
        dlc = int(rnd.integers(0, 9))
        data = bytes(rnd.integers(0, 256, dlc).tolist())
        assert 47 + 8 * dlc <= p.frame_bits(int(rnd.integers(0, 0x800)), data) <= p.frame_bits_worst(dlc)
    load = p.bus_load(100, 1_000_000, 0.7)
    assert load.bits_worst == 14 * 135 + p.frame_bits_worst(3)
    assert load.worst == pytest.approx(0.1975) and load.typical < load.worst
    assert 350 < load.max_rate_hz < 360


# --------------------------------------------------------------------------- configuration


@pytest.mark.parametrize("config, names", [
    ({}, "bus"),
    ({"bus": {"interface": "udp_multicast", "channel": "239.0.0.1"}}, "bus.interface"),
    ({"bus": {"interface": "remote", "channel": "ws://10.0.0.1:5/"}}, "bus.channel"),
    ({"bus": {"interface": "virtual", "channel": "x", "bitrate": 5_000_000}}, "bus.bitrate"),
    ({"bus": {"interface": "virtual", "channel": "x"}, "control_rate_hz": 500}, "control_rate_hz"),
    ({"bus": {"interface": "virtual", "channel": "x"}, "log": "bus.txt"}, "log"),
    ({"bus": {"interface": "virtual", "channel": "x"}, "status_missing_cycles": 0}, "status_missing_cycles"),
    ({"bus": {"interface": "virtual", "channel": "x"}, "bogus": 1}, "bogus"),
])
def test_a_bad_config_names_the_key_and_the_allowed_values(arm, config, names):
    with pytest.raises(DriverConfigError) as e:
        Pa10CanDriver(arm, config)
    assert names in str(e.value) and "allowed" in str(e.value)


def test_a_rate_over_the_bus_load_limit_is_refused_with_the_load_and_the_limit(arm):
    bus = {"interface": "virtual", "channel": "x"}
    with pytest.raises(DriverConfigError) as e:
        Pa10CanDriver(arm, {"bus": bus, "control_rate_hz": 400})
    assert "control_rate_hz" in str(e.value) and "79.0 %" in str(e.value) and "70 %" in str(e.value)
    ok = Pa10CanDriver(arm, {"bus": bus, "control_rate_hz": 400, "load_limit": 0.85})
    assert ok.load.worst == pytest.approx(0.79)
    # half the bitrate, half the rate
    with pytest.raises(DriverConfigError):
        Pa10CanDriver(arm, {"bus": {**bus, "bitrate": 500_000}, "control_rate_hz": 200})


def test_the_daemon_gives_the_driver_its_control_rate(arm):
    """hal.Clocked: the rate is set once, by the daemon; a different one in the driver's config
    is refused naming both fields, and so is a rate the bus cannot carry."""
    from hal import Clocked

    bus = {"interface": "virtual", "channel": "rate"}
    d = Pa10CanDriver(arm, {"bus": bus})
    assert isinstance(d, Clocked)
    d.set_control_rate(200.0)
    assert d.rate_hz == 200.0 and d.period_s == pytest.approx(0.005)
    with pytest.raises(DriverConfigError, match=r"control_rate_hz: 100 Hz in the driver config.*loop.control_rate_hz is 200"):
        Pa10CanDriver(arm, {"bus": bus, "control_rate_hz": 100}).set_control_rate(200.0)
    with pytest.raises(DriverConfigError, match=r"worst-case load"):
        Pa10CanDriver(arm, {"bus": bus}).set_control_rate(400.0)


def test_shipped_configs_are_valid_and_start_on_the_path(arm, pa10):
    from amsipd.core.index import evaluate
    from amsipd.core.kinematics import hand
    from amsipd.schema.check import check_file

    for name in ("pa10_can.yaml", "pa10_can_sim.yaml"):
        path = ROOT / "config" / name
        assert check_file(path) == []
        cfg = yaml.safe_load(path.read_text())
        assert "control_rate_hz" not in cfg["driver"]["config"]  # the daemon gives its own
        d = Pa10CanDriver(arm, cfg["driver"]["config"])  # the driver accepts its section
        d.set_control_rate(cfg["loop"]["control_rate_hz"])
        assert d.rate_hz == cfg["loop"]["control_rate_hz"]
    sim = yaml.safe_load((ROOT / "config" / "pa10_can_sim.yaml").read_text())["driver"]["config"]["sim"]
    q0 = np.array(sim["initial_q_rad"])
    assert np.allclose(hand(pa10.arm, q0), pa10.scene.path.position(0.0), atol=1e-6)
    assert float(evaluate(pa10.arm, pa10.scene, q0).S) > 0


# --------------------------------------------------------------------------- on every bus


def test_lifecycle_state_and_commands(bus, rig_factory, arm):
    rig = rig_factory(bus, activate=False, **STALL_TOLERANT)
    d = rig.driver
    s = d.read()  # INACTIVE: readable, the servo's angles, servo off
    assert s.state is Lifecycle.INACTIVE and s.status & p.ST_SERVO_OFF
    assert np.allclose(s.q_rad, Q0, atol=p.RAD_PER_ANGLE_COUNT)
    assert s.axis_t_s.shape == (7,) and s.t_s == s.axis_t_s.min()
    d.activate()
    fast = MOVE.copy()
    fast[4] = arm.vmax_rad_s[4] * 1.03  # within the tolerance: clamped to the limit
    marks = []
    n, err = cycle(d, 25, fast, RATE_HZ, each=lambda k: marks.append(time.monotonic()))
    assert err is None, err
    s = d.read()
    # the latest status: every axis answered a command of the second half of the cycles (in
    # order, not in milliseconds: a stall of the machine delays the cycles and the answers alike)
    assert s.axis_t_s.min() > marks[len(marks) // 2] and (s.status & 0x0FF7) == 0
    assert np.allclose(s.qdot_rad_s[[0, 4, 6]], [0.2, arm.vmax_rad_s[4], -0.4], atol=2e-3)
    assert s.q_rad[0] > Q0[0] + 0.05
    cmds = rig.monitor.named("PA10_Cmd_E2")
    assert max(abs(f[3]["SpeedCmd"]) for f in cmds) <= arm.vmax_rad_s[4] + 1e-9
    with pytest.raises(LimitFault) as e:  # far above the limit: a fault, not a clamp
        d.write(MOVE * 0 + [0, 0, 0, 0, 0, 0, 2.5])
    assert "W2" in str(e.value) and d.state is Lifecycle.ERROR
    rig.settle()
    rig.assert_nothing_moves()


def test_deactivate_brakes_and_stop_then_write_moves_again(bus, rig_factory):
    rig = rig_factory(bus, **STALL_TOLERANT)
    d = rig.driver
    assert cycle(d, 10, MOVE, RATE_HZ)[1] is None
    d.stop()  # zero speed, brakes engaged, still ACTIVE
    rig.settle()
    assert rig.sim.snapshot()["braked"] and d.state is Lifecycle.ACTIVE
    assert cycle(d, 10, MOVE, RATE_HZ)[1] is None  # brakes released again by the driver
    assert rig.sim.snapshot()["qdot"][0] == pytest.approx(0.2, abs=1e-3)
    d.deactivate()
    rig.settle()
    rig.assert_nothing_moves()
    assert rig.driver.read().status & p.ST_SERVO_OFF


def test_configure_names_the_axes_that_do_not_answer(bus, arm):
    sim = ServoSim(bus.config(), arm.lower_rad, arm.upper_rad, arm.vmax_rad_s).start()
    sim.drop_status(10_000, axes=[2, 5])
    d = Pa10CanDriver(arm, {"bus": bus.config(), "configure_timeout_s": 0.3})
    try:
        with pytest.raises(CommunicationTimeout) as e:
            d.configure()
        assert "S3, W1" in str(e.value) and d.state is Lifecycle.ERROR
    finally:
        d.shutdown()
        sim.close()


def _sigint_default() -> None:
    """A child's SIGINT at its default before exec (Python then turns it into KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _stop_on_sigint(pr: subprocess.Popen, bound_s: float = 10.0) -> str | None:
    """SIGINT, then at most ``bound_s`` for the process to end; one that has not is killed
    (nothing left running) and named in the returned line (None: it ended)."""
    pr.send_signal(signal.SIGINT)
    try:
        pr.wait(bound_s)
        return None
    except subprocess.TimeoutExpired:
        pr.kill()
        pr.wait(5)
        return f"{' '.join(map(str, pr.args[:3]))} did not end within {bound_s:g} s of SIGINT: killed"


def test_independent_client_sees_the_rate_the_alive_counter_and_the_limits(bus, arm, tmp_path):
    """A separate python-can client logs the bus to an ASC file with python-can's own Logger
    (for the remote bus: `python -m can.logger` in its own process, the simulator in another);
    cantools decodes the file."""
    rate, seconds = 100.0, 3.0  # 3 % of 3 s: 90 ms, clear of this shared machine's stalls
    log = tmp_path / "bus.asc"
    procs, sim = [], None
    if bus.kind == "remote":
        cfg_file = tmp_path / "daemon.yaml"
        cfg_file.write_text(yaml.safe_dump({"driver": {"name": "pa10_can", "config": {
            "bus": bus.config(), "sim": {"initial_q_rad": Q0.tolist()}}}}))
        procs.append(sim_process(cfg_file))
        # SIGINT at its default in the logger: a test run started in the background of a shell
        # (`cmd &`) has SIGINT ignored, every child inherits that, and the logger (python-can's
        # KeyboardInterrupt is its only way out) then never ends
        procs.append(subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "remote", "-c",
                                       bus.hub.url, "-f", str(log)], stdout=subprocess.PIPE,
                                      stderr=subprocess.DEVNULL, text=True, preexec_fn=_sigint_default,
                                      env={**os.environ, "PYTHONUNBUFFERED": "1"}))
        # on the bus once it says so (the hub then keeps every frame for it), as sim_process
        # waits for the simulator: 1.5 s of sleep were not always enough on a loaded machine
        if select.select([procs[-1].stdout], [], [], 30.0)[0]:
            procs[-1].stdout.readline()  # "Connected to RemoteBus: ..."
        logger = None
    else:
        sim = in_fifo_thread(ServoSim(bus.config(), arm.lower_rad, arm.upper_rad, arm.vmax_rad_s, Q0).start)
        lbus = can.Bus(**bus.config())
        logger = (can.Notifier(lbus, [can.Logger(str(log))], timeout=0.1), lbus)
    # 20 cycles (200 ms) without a status before a fault, not 3: this test is about the rate, the
    # counters and the limits on the bus, and this shared VM stalls for 50-100 ms by itself
    # (a 3-cycle CommunicationTimeout failed it once in a loaded .ci/run); the 3-cycle fault
    # has tests of its own below
    d = Pa10CanDriver(arm, {"bus": bus.config(), "control_rate_hz": rate, "configure_timeout_s": 3.0,
                            "rx_priority": RT_PRIORITY, "status_missing_cycles": 20})
    try:
        d.configure()
        d.activate()
        fast = arm.vmax_rad_s * 1.04  # every axis a little above its limit (clamped), to and fro
        n, err = cycle(d, int(rate * seconds), lambda k: fast * (1 if k // 20 % 2 else -1), rate)
        assert err is None, err
        d.deactivate()
    finally:
        d.shutdown()
        if sim is not None:
            sim.close()
        if logger is not None:
            logger[0].stop()
            logger[1].shutdown()
        stuck = [_stop_on_sigint(pr) for pr in procs]
    # the simulator (ours) ends on SIGINT with exit 0; the logger, should it not end, was killed
    # and its file is judged below all the same
    assert not procs or (stuck[0] is None and procs[0].returncode == 0), (stuck, procs[0].returncode)
    db = cantools.database.load_file(str(DBC))
    seen = {a: [] for a in p.AXES}
    for m in can.LogReader(str(log)):
        if m.arbitration_id in p.CMD_IDS:
            v = db.decode_message(m.arbitration_id, m.data, decode_choices=False)
            seen[p.AXES[m.arbitration_id - p.CMD_BASE_ID]].append((m.timestamp, v))
    for j, a in enumerate(p.AXES):
        run = [(t, v) for t, v in seen[a] if v["BrakeRelease"]]  # the moving cycles
        assert len(run) >= 0.97 * rate * seconds, (a, len(run))
        t = np.array([r[0] for r in run])
        assert (len(t) - 1) / (t[-1] - t[0]) == pytest.approx(rate, rel=0.03)
        alive = np.array([v["AliveCounter"] for _, v in seen[a]])
        assert ((np.diff(alive) % 256) == 1).all(), a  # advancing by one, every frame
        assert max(abs(v["SpeedCmd"]) for _, v in seen[a]) <= arm.vmax_rad_s[j] + 1e-9


# --------------------------------------------------------------------------- faults


def test_one_dropped_status_frame_is_no_fault(fault_bus, rig_factory):
    rig = rig_factory(fault_bus)  # the real 3-cycle limits: one dropped frame stays under them
    n, err = cycle(rig.driver, 30, MOVE, RATE_HZ,
                   lambda k: rig.sim.drop_status(1, axes=[3]) if k == 10 else None)
    assert err is None and n == 30, err
    assert rig.driver.state is Lifecycle.ACTIVE and rig.sim.counters["status_dropped"] == 1
    rig.settle()
    e1, s1 = (len(rig.monitor.named(f"PA10_Status_{a}")) for a in ("E1", "S1"))
    assert e1 == s1 - 1  # the monitor saw the one missing frame


def _trip_cycles(rig, err) -> int:
    """Syncs between the servo's trip and the last sync the driver sent before it raised."""
    k_trip = rig.sim.trips[0][1]
    return (rig.driver._sync - 1 - k_trip) & 0xFF


def test_three_missed_cycles_brake_the_servo_and_the_driver_reports_within_two(fault_bus, rig_factory):
    rig = rig_factory(fault_bus)
    n, err = cycle(rig.driver, 40, MOVE, RATE_HZ,
                   lambda k: rig.sim.drop_commands(3) if k == 10 else None)
    assert isinstance(err, CommunicationTimeout), err
    assert "watchdog" in str(err) and "communication timeout" in str(err)
    assert rig.sim.trips and "watchdog" in rig.sim.trips[0][2]
    assert _trip_cycles(rig, err) <= 2
    rig.settle()
    rig.assert_nothing_moves()


class FakeClock:
    """The driver's and the simulator's clock in the stepped tests: time moves when told."""

    def __init__(self, t: float = 1024.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


STEP_HZ = 64.0  # a period of 1/64 s: exact in binary, the fake times add up exactly
P = 1.0 / STEP_HZ


@pytest.fixture
def stepped(arm):
    """Driver and simulator on a virtual bus, both on one FakeClock; ``step(dt, answered)``
    moves the clock by dt, then read() and write() as the control loop does, and with
    ``answered`` waits until every axis answered that cycle's sync (no timing: the clock only
    moves when told, and what a check sees is which answers came)."""
    clock = FakeClock()
    bus = BusEnv("virtual")
    sim = ServoSim(bus.config(), arm.lower_rad, arm.upper_rad, arm.vmax_rad_s, Q0, clock=clock).start()
    d = Pa10CanDriver(arm, {"bus": bus.config(), "control_rate_hz": STEP_HZ}, clock=clock)

    def step(dt: float, answered: bool = True) -> None:
        clock.t += dt
        d.read()
        d.write(MOVE)
        k = (d._sync - 1) & 0xFF
        if answered:
            assert d._listener.wait(lambda latest: all(r and r[1].echo == k for r in latest), 5.0), k
    try:
        d.configure()
        d.activate()
        yield d, sim, clock, step
    finally:
        d.shutdown()
        sim.close()


def test_a_stall_of_the_driver_itself_is_not_blamed_on_the_servo(stepped):
    """The driver stalls 5 periods, then sends a late sync and one right after it, and the
    servo's answers to those and the next are lost: 3 syncs unanswered, but only the on-time
    ones a period old count (2), so no fault; with the next answer all is well again. (The rule
    of 'the last 3 syncs sent' faulted here.)"""
    d, sim, clock, step = stepped
    for _ in range(5):
        step(P)
    clock.t += 5 * P  # the driver's stall
    sim.drop_status(3)
    step(0.0, answered=False)  # late: 6 periods after the previous sync
    step(0.05 * P, answered=False)  # the catch-up, at once
    step(P, answered=False)
    step(P)  # k+1 late, k+2 and k+3 on time and a period old: 2 of 3
    for _ in range(5):
        step(P)
    assert d.state is Lifecycle.ACTIVE and sim.counters["status_dropped"] == 3 * 7


@pytest.mark.parametrize("last_dt, faults_at", [(P, 4), (0.5 * P, 5)])
def test_a_servo_that_stops_answering_faults_after_three_syncs_sent_on_time(stepped, last_dt, faults_at):
    """Syncs on time and unanswered: the 3rd one a period old faults. At the 4th cycle after the
    last answer when the cycles come a period apart (the 3 cycles of the limit); one cycle
    later when the 4th comes half a period after the 3rd (the 3rd is then not a period old)."""
    d, sim, clock, step = stepped
    for _ in range(5):
        step(P)
    sim.mute()
    err = None
    for n in range(1, 8):
        try:
            step(last_dt if n >= 4 else P, answered=False)
        except CommunicationTimeout as e:
            err = e
            break
    assert err is not None and n == faults_at, (n, err)
    assert "no status from axis S1 (3 syncs sent on time unanswered" in str(err) and d.state is Lifecycle.ERROR


def test_an_alarm_on_an_axis_faults_naming_it(fault_bus, rig_factory):
    rig = rig_factory(fault_bus)
    n, err = cycle(rig.driver, 40, MOVE, RATE_HZ,
                   lambda k: rig.sim.raise_alarm(4, 0x01) if k == 10 else None)
    assert isinstance(err, DriverFault) and not isinstance(err, (LimitFault, CommunicationTimeout))
    assert "axis E2" in str(err) and "servo amplifier" in str(err)
    assert n <= 12
    rig.settle()
    rig.assert_nothing_moves()


def test_an_angle_limit_is_a_limit_fault_naming_the_joint(fault_bus, rig_factory, arm):
    # 20 missing cycles, not 3: this test is about the limit alarm, and a machine stall over
    # 30 ms (this VM has them) made it a CommunicationTimeout once in a full run
    rig = rig_factory(fault_bus, **STALL_TOLERANT)
    toward = np.zeros(7)
    toward[1] = 1.0  # S2 from 0.4 rad to its limit 91 deg (1.588 rad): about 1.2 s
    n, err = cycle(rig.driver, 150, toward, RATE_HZ)
    assert isinstance(err, LimitFault) and err.joint == "S2" and err.status & p.ST_LIMIT_POS, err
    assert rig.sim.snapshot()["q"][1] == pytest.approx(arm.upper_rad[1])
    rig.settle()
    rig.assert_nothing_moves()


def test_a_servo_that_stops_answering_is_a_communication_timeout(fault_bus, rig_factory):
    rig = rig_factory(fault_bus)
    n, err = cycle(rig.driver, 40, MOVE, RATE_HZ, lambda k: rig.sim.mute() if k == 10 else None)
    assert isinstance(err, CommunicationTimeout) and "no status from axis S1" in str(err), err
    assert 10 + 3 <= n <= 10 + 3 + 2
    rig.settle()
    rig.assert_nothing_moves()  # the servo still hears: the driver's STOP braked it


def test_the_bus_going_away_faults_the_driver_and_the_servo_brakes(fault_bus, rig_factory):
    rig = rig_factory(fault_bus)
    n, err = cycle(rig.driver, 60, MOVE, RATE_HZ,
                   lambda k: fault_bus.take_away(rig.driver) if k == 10 else None)
    assert isinstance(err, DriverFault), err
    assert n <= 10 + 5 and ("bus error" in str(err) or "no status" in str(err))
    t = time.monotonic()
    rig.driver.stop()
    rig.driver.shutdown()  # bounded, whatever the bus
    assert time.monotonic() - t < 3.0
    rig.assert_nothing_moves(bus_up=False)  # the servo's own watchdog, or its lost bus
    assert rig.sim.trips


# --------------------------------------------------------------------------- malformed frames


def test_random_and_malformed_frames_on_a_live_bus_are_counted_not_obeyed(bus, rig_factory):
    """Garbage from a third client while the driver cycles, on ids that are not the protocol's:
    unknown ids of any length, extended frames (our ids' numbers too), remote frames, error
    frames. The driver stays active, the servo obeys none of it, both count it. (A frame on the
    protocol's own ids is a second node: tests/can/test_pa10_can_rogue.py.)"""
    rig = rig_factory(bus, **STALL_TOLERANT)
    rnd = np.random.default_rng(11)
    inject = can.Bus(**bus.config())
    ours = {p.CONTROL_ID, p.SYNC_ID, *p.CMD_IDS, *p.STATUS_IDS}
    others = [i for i in (0x7FF, 0x200, 0x181 + 9, 0x100, 0x108, 0x180, 0x188, 0x011, 0x081) if i not in ours]
    try:
        def junk(k):
            for _ in range(20):
                kind = int(rnd.integers(0, 4))
                data = bytes(rnd.integers(0, 256, int(rnd.integers(0, 9))).tolist())
                if kind == 0:
                    m = can.Message(arbitration_id=int(rnd.choice(others)), data=data, is_extended_id=False)
                elif kind == 1:
                    m = can.Message(arbitration_id=int(rnd.choice(sorted(ours))), data=bytes(8), is_extended_id=True)
                elif kind == 2:
                    m = can.Message(arbitration_id=int(rnd.choice(others)), is_remote_frame=True, dlc=8,
                                    is_extended_id=False)
                else:
                    m = can.Message(arbitration_id=0, is_error_frame=True, is_extended_id=False)
                inject.send(m)
        n, err = cycle(rig.driver, 40, MOVE, RATE_HZ, junk)
        assert err is None and n == 40, err
    finally:
        inject.shutdown()
    c, s = rig.driver.counters, rig.sim.counters
    assert c["unknown_id"] > 0 and c["bad_frame"] > 0 and rig.driver._listener.intrusion is None
    assert c["foreign_controller"] == c["foreign_status"] == 0
    assert s["unknown_id"] > 0 and s["bad_frame"] > 0
    assert max(abs(v) for v in rig.sim.snapshot()["qdot"]) <= 0.4 + 1e-9


# --------------------------------------------------------------------------- processes


def test_servo_sim_process_watchdog_trips_and_it_exits_cleanly(module_hub, arm, tmp_path):
    """The simulator in its own process loses 3 cycles of commands on request: it brakes with
    0x0FF0, the driver here reports it within 2 cycles; SIGTERM ends the simulator with exit 0
    and no traceback, its summary says braked."""
    bus = BusEnv("remote", module_hub)
    cfg_file = tmp_path / "daemon.yaml"
    cfg_file.write_text(yaml.safe_dump({"driver": {"name": "pa10_can", "config": {
        "bus": bus.config(), "sim": {"initial_q_rad": Q0.tolist()}}}}))
    proc = sim_process(cfg_file, "--drop-commands-after", "0.3")
    d = Pa10CanDriver(arm, {"bus": bus.config(), "control_rate_hz": RATE_HZ, "configure_timeout_s": 5.0,
                            "rx_priority": RT_PRIORITY})
    try:
        d.configure()
        d.activate()
        n, err = cycle(d, 200, MOVE, RATE_HZ)
        assert isinstance(err, CommunicationTimeout) and "watchdog" in str(err), err
    finally:
        d.shutdown()
        proc.send_signal(signal.SIGTERM)
        out, errtext = proc.communicate(timeout=10)
    assert proc.returncode == 0 and "Traceback" not in errtext, errtext
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["braked"] and "watchdog" in summary["trips"][0][2]
    assert summary["words"][0] & 0x0FF0 == 0x0FF0, summary
    assert summary["counters"]["lost_by_request"] > 0


def test_servo_sim_exits_cleanly_on_sigint(module_hub, tmp_path):
    cfg_file = tmp_path / "daemon.yaml"
    cfg_file.write_text(yaml.safe_dump({"driver": {"config": {"bus": BusEnv("remote", module_hub).config()}}}))
    proc = sim_process(cfg_file)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, errtext = proc.communicate(timeout=10)
    assert proc.returncode == 0 and "Traceback" not in errtext
    assert json.loads(out.strip().splitlines()[-1])["braked"]


def test_servo_sim_takes_its_limits_from_a_robot_file_only(arm, tmp_path, monkeypatch, capsys):
    """No built-in limits: without --robot the file is config/robots/pa10.yaml of the current
    directory (where the daemon's robot names resolve), and a missing one is exit 2 with one
    line naming the path, before any bus opens."""
    from drivers.pa10_can import servo_sim

    cfg = tmp_path / "daemon.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"config": {"bus": {"interface": "virtual",
                                                                 "channel": "no-robot"}}}}))
    monkeypatch.chdir(tmp_path)
    assert servo_sim.main(["--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path / "config" / "robots" / "pa10.yaml") in err
    assert "--robot FILE" in err
    assert servo_sim.main(["--config", str(cfg), "--robot", str(tmp_path / "nope.yaml")]) == 2
    assert str(tmp_path / "nope.yaml") in capsys.readouterr().err
    monkeypatch.chdir(ROOT)
    sim = servo_sim._from_config(servo_sim._parser().parse_args(["--config", str(cfg)]))
    assert np.allclose(sim.lower, arm.lower_rad) and np.allclose(sim.upper, arm.upper_rad)
    assert np.allclose(sim.vmax, arm.vmax_rad_s)


def test_bus_log_file_is_python_cans_own_and_decodes_with_the_dbc(arm, tmp_path, rig_factory):
    log = tmp_path / "bus.blf"
    rig = rig_factory(BusEnv("virtual"), log=str(log), **STALL_TOLERANT)
    assert cycle(rig.driver, 10, MOVE, RATE_HZ)[1] is None
    rig.driver.shutdown()
    db = cantools.database.load_file(str(DBC))
    names = [db.get_message_by_frame_id(m.arbitration_id).name for m in can.LogReader(str(log))]
    assert names.count("PA10_Cmd_S1") >= 11 and names.count("PA10_Status_W2") >= 10
    assert "PA10_Control" in names and "PA10_Sync" in names and rig.driver._bus_log.errors == 0


def test_a_frame_the_log_writer_refuses_is_counted_and_logging_goes_on(arm, tmp_path, rig_factory):
    log = tmp_path / "bus.blf"
    rig = rig_factory(BusEnv("virtual", channel="bus-123456789"), log=str(log), **STALL_TOLERANT)  # no uint16 channel
    assert cycle(rig.driver, 5, MOVE, RATE_HZ)[1] is None
    rig.driver.shutdown()
    assert rig.driver._bus_log.errors > 0  # the received frames, on channel 123456789
    assert sum(1 for m in can.LogReader(str(log)) if m.arbitration_id == p.CMD_IDS[0]) >= 6


# --------------------------------------------------------------------------- hypothesis

OUR_IDS = [p.CONTROL_ID, p.SYNC_ID, *p.CMD_IDS, *p.STATUS_IDS]
frames = st.builds(
    lambda i, data, ext, rtr, err, dlc_lie: can.Message(
        arbitration_id=i, data=data, is_extended_id=ext, is_remote_frame=rtr and not data,
        is_error_frame=err, dlc=len(data) if not dlc_lie else max(0, min(8, len(data) + dlc_lie)),
        check=False),
    st.one_of(st.sampled_from(OUR_IDS), st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF)),
    st.binary(max_size=8),
    st.booleans() | st.just(False), st.booleans() | st.just(False), st.just(False) | st.booleans(),
    st.just(0) | st.integers(-3, 3),
)


def _status_data(word, angle, speed, echo) -> bytes:
    return bytes(p.codec().status_frame(0, p.Status(word, angle, speed, echo)).data)


SENT = (200, 98, 99, 100)  # the syncs the listener is told of, in this order: 200 long ago (156 back)
status_frames = st.builds(
    lambda j, word, angle, speed, echo: can.Message(
        arbitration_id=p.STATUS_IDS[j], data=_status_data(word, angle, speed, echo), is_extended_id=False),
    st.integers(0, 6), st.integers(0, 0xFFFF), st.integers(-p.ANGLE_COUNTS_MAX, p.ANGLE_COUNTS_MAX),
    st.integers(-32767, 32767), st.sampled_from(SENT) | st.integers(0, 255))


@settings(max_examples=examples(2000), deadline=None, suppress_health_check=list(HealthCheck))
@given(batch=st.lists(st.one_of(frames, status_frames), min_size=1, max_size=4))
def test_the_driver_listener_counts_every_frame_and_keeps_only_valid_statuses(arm, batch):
    """Any frame, malformed or not: the listener never raises and counts it exactly once; a
    status it keeps is plausible, answers a recent sync it was told of (98, 99 or 100; not 200,
    long ago), is the first of its axis for that sync and newer than the one before; a frame only
    a second node sends (any
    on the controller's ids; on a status id, anything else but an unrecorded answer, plausible or
    not) is recorded as an intrusion, naming its id in bounded, printable text."""
    lo = [p.angle_counts(v - 0.1) for v in arm.lower_rad]
    hi = [p.angle_counts(v + 0.1) for v in arm.upper_rad]
    smax = [p.speed_counts(2 * v) for v in arm.vmax_rad_s]
    L = StatusListener(lo, hi, smax)
    for k in SENT:
        L.expect(k)
    answered = set()
    for m in batch:
        before = dict(L.counts)
        prev = list(L.latest)
        L.on_message_received(m)
        changed = {k for k in L.counts if L.counts[k] != before[k]}
        assert len(changed) == 1 and sum(L.counts.values()) == sum(before.values()) + 1
        (kind,) = changed
        std = not (m.is_extended_id or m.is_error_frame)
        j = m.arbitration_id - p.STATUS_BASE_ID
        status = std and 0 <= j < 7 and not (m.is_remote_frame or m.is_fd) and m.dlc == len(m.data) == 8
        echo = m.data[7] if status else None
        if std and m.arbitration_id in (p.CONTROL_ID, p.SYNC_ID, *p.CMD_IDS):
            assert kind == "foreign_controller"
        elif std and 0 <= j < 7 and (not status or echo not in SENT or (j, echo) in answered):
            assert kind == "foreign_status"
        else:
            assert kind in ("status", "out_of_range", "stale", "unknown_id", "bad_frame"), kind
        if kind.startswith("foreign"):
            assert L.intrusion is not None and L.intrusion.startswith("a second node is on the bus")
            assert L.intrusion.isprintable() and len(L.intrusion) < 400
        if status and kind not in ("foreign_status", "decode_error"):
            answered.add((j, echo))
        if kind == "status":
            st_ = L.latest[j][1]
            assert lo[j] <= st_.angle <= hi[j] and abs(st_.speed) <= smax[j]
            assert st_.echo in (98, 99, 100)
            if prev[j] is not None:
                assert (100 - st_.echo) & 0xFF < (100 - prev[j][1].echo) & 0xFF
        else:
            assert L.latest == prev
    assert (L.intrusion is None) == (L.counts["foreign_controller"] + L.counts["foreign_status"] == 0)


command_frames = st.builds(
    lambda j, mode, alive, speed, torque, session: can.Message(
        arbitration_id=p.CMD_IDS[j], is_extended_id=False,
        data=p.codec().cmd[j].encode({"ServoOn": mode & 1, "BrakeRelease": mode >> 1 & 1,
                                      "TorqueMode": mode >> 2 & 1, "DeadMan": mode >> 3 & 1,
                                      "ModeReserved": mode >> 4 & 0xFFF, "AliveCounter": alive,
                                      "Session": session, "SpeedCmd": speed, "TorqueCmd": torque},
                                     scaling=False, strict=False)),
    st.integers(0, 6), st.integers(0, 0xFFFF), st.integers(0, 255), st.integers(-32768, 32767),
    st.integers(-32768, 32767) | st.just(0), st.sampled_from([0, 1, 0x5A, 255]))
control_frames = st.builds(lambda c, m, s: can.Message(arbitration_id=p.CONTROL_ID, data=bytes([c, m, s]),
                                                       is_extended_id=False),
                           st.integers(0, 255), st.integers(0, 255), st.sampled_from([0, 1, 0x5A, 255]))
sync_frames = st.builds(lambda k, per: p.codec().sync_frame(k, per), st.integers(0, 255),
                        st.floats(0, 7, allow_nan=False))


@pytest.fixture(scope="module")
def lone_sim(arm):
    """A simulator on a virtual bus of its own (its status replies go nowhere)."""
    sim = ServoSim({"interface": "virtual", "channel": "hypothesis-sim"}, arm.lower_rad,
                   arm.upper_rad, arm.vmax_rad_s, Q0, time_constant_s=0.0).start()
    yield sim
    sim.close()


@settings(max_examples=examples(2000), deadline=None, suppress_health_check=list(HealthCheck))
@given(batch=st.lists(st.one_of(frames, command_frames, control_frames, sync_frames), min_size=1,
                      max_size=6))
def test_the_simulator_counts_every_frame_and_never_exceeds_its_limits(lone_sim, arm, batch):
    """Any frame sequence, including stale alive counters and out-of-range speeds: the servo
    never raises, counts each frame once, and never moves faster than its limits or past its
    angle limits."""
    sim = lone_sim
    for m in batch:
        before = sum(sim.counters.values()) - sim.counters["status_sent"] - sim.counters["status_dropped"]
        sim.on_message_received(m)
        after = sum(sim.counters.values()) - sim.counters["status_sent"] - sim.counters["status_dropped"]
        assert after == before + 1
    snap = sim.snapshot()
    assert (np.abs(snap["cmd"]) <= 1.05 * arm.vmax_rad_s + 1e-9).all()
    assert (np.abs(snap["qdot"]) <= 1.05 * arm.vmax_rad_s + 1e-9).all()
    q = np.array(snap["q"])
    assert (q >= arm.lower_rad - 1e-12).all() and (q <= arm.upper_rad + 1e-12).all()


def test_a_stale_alive_counter_is_ignored_and_counted(lone_sim):
    sim = lone_sim
    c = p.codec()
    for f in (c.control_frame(p.CTRL_STOP, 1), c.control_frame(p.CTRL_CLEAR_ALARMS, 1),
              c.control_frame(p.CTRL_ENTER_CONTROL, 1), c.control_frame(p.CTRL_BRAKE_RELEASE, 1),
              c.command(0, p.MODE_RUN, 10, 1000, 1), c.sync_frame(1, 0.02)):
        sim.on_message_received(f)
    stale = sim.counters["stale_alive"]
    for alive in (10, 9, 200):  # repeated, older, far older
        sim.on_message_received(c.command(0, p.MODE_RUN, alive, 4000, 1))
    sim.on_message_received(c.sync_frame(2, 0.02))
    assert sim.counters["stale_alive"] == stale + 3
    assert sim.snapshot()["cmd"][0] == pytest.approx(0.2)  # the stale 0.8 rad/s was not taken


def test_an_over_speed_command_alarms_the_servo_and_brakes_every_axis(arm):
    sim = ServoSim({"interface": "virtual", "channel": "over-speed"}, arm.lower_rad, arm.upper_rad,
                   arm.vmax_rad_s, Q0).start()
    c = p.codec()
    try:
        for f in (c.control_frame(p.CTRL_ENTER_CONTROL, 7), c.control_frame(p.CTRL_BRAKE_RELEASE, 7),
                  c.command(1, p.MODE_RUN, 1, 100, 7), c.sync_frame(1, 0.02),
                  c.command(0, p.MODE_RUN, 1, p.speed_counts(1.2 * arm.vmax_rad_s[0]), 7), c.sync_frame(2, 0.02)):
            sim.on_message_received(f)
        snap = sim.snapshot()
        assert snap["words"][0] & p.ST_OVER_SPEED and snap["braked"] and not any(snap["cmd"])
        assert "over-speed" in sim.trips[-1][2]
    finally:
        sim.close()


# --------------------------------------------------------------------------- the daemon


def test_the_daemon_on_the_can_bus_stops_with_its_exit_code_when_the_servo_watchdog_trips(module_hub, tmp_path):
    """config/pa10_can_sim.yaml on a hub of the test's own, the simulator in its own process
    losing 3 cycles of commands 1.5 s into the run: the servo brakes (0x0FF0), the daemon exits
    with DRIVER_FAULT, and on the bus the last commands are STOP and zero-speed holds."""
    from amsipd.runtime.service import Service
    from amsipd.runtime.exits import Exit
    from amsipd.runtime.telemetry import NullTelemetry
    from amsipd.schema.daemon import load_daemon_config

    bus = BusEnv("remote", module_hub)
    cfg = yaml.safe_load((ROOT / "config" / "pa10_can_sim.yaml").read_text())
    cfg["scene"] = str(ROOT / "config" / "scenes" / "paper-pa10.yaml")
    cfg["driver"]["config"]["bus"] = bus.config()
    cfg["driver"]["config"]["rx_priority"] = RT_PRIORITY
    cfg["realtime"]["sched_fifo_priority"] = RT_PRIORITY
    cfg["optimizer"]["isolation"] = "thread"
    cfg["telemetry"]["enabled"] = False
    path = tmp_path / "pa10_can_sim.yaml"
    path.write_text(yaml.safe_dump(cfg))
    sim = sim_process(path, "--drop-commands-after", "1.5")
    monitor = Monitor(bus.config())
    try:
        service = Service(load_daemon_config(path), path, [], duration_s=10.0,
                          telemetry_factory=lambda c, e: NullTelemetry(), install_signals=False)
        t0 = time.monotonic()
        assert service.run() == Exit.DRIVER_FAULT
        assert time.monotonic() - t0 < 9.0 and "watchdog" in service.fault
        time.sleep(0.2)
    finally:
        monitor.close()
        sim.send_signal(signal.SIGTERM)
        out, err = sim.communicate(timeout=10)
    assert sim.returncode == 0 and "Traceback" not in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["braked"] and "watchdog" in summary["trips"][0][2]
    frames = monitor.frames
    first_alarm = next(i for i, f in enumerate(frames) if f[2] and f[2].startswith("PA10_Status")
                       and f[3]["AlarmCode"] == p.ALARM_COMM_TIMEOUT)
    after = frames[first_alarm:]
    assert any(f[2] == "PA10_Control" and f[3]["ControlCommand"] == p.CTRL_STOP for f in after)
    moving = [f for f in after if f[2] and f[2].startswith("PA10_Cmd") and f[3]["BrakeRelease"]]
    assert len(moving) <= 2 * 7  # at most the two cycles the driver may take to see the alarm
    last = {f[2]: f[3] for f in frames if f[2] and f[2].startswith("PA10_Cmd")}
    assert all(v["SpeedCmd"] == 0 and not v["BrakeRelease"] for v in last.values())
