"""The PA10 CAN driver and its servo simulator on three buses with one set of test bodies:
``virtual`` in this process, ``remote`` through a python-can-remote hub in its own process
(127.0.0.1, a free port), ``socketcan`` on vcan0 where it exists. Every "nothing keeps moving"
check reads the servo's own state and the frames on the bus, decoded by an independent client
with its own copy of the DBC."""

from __future__ import annotations

import json
import math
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
from can_rig import (DBC, HAS_VCAN, NO_VCAN, ROOT, RT_PRIORITY, BusEnv, Hub, Monitor, cycle,
                     in_fifo_thread, sim_process)

from drivers.pa10_can import Pa10CanDriver, ServoSim
from drivers.pa10_can import protocol as p
from drivers.pa10_can.driver import StatusListener
from hal import ArmInfo, CommunicationTimeout, DriverConfigError, DriverFault, Lifecycle, LimitFault

RATE_HZ = 50.0  # test cycles: 3 missed cycles = 60 ms, clear of this shared machine's hiccups
Q0 = np.array([0.1, 0.4, -0.2, 0.8, 0.0, -0.5, 0.3])
MOVE = np.array([0.2, -0.1, 0.15, 0.0, 0.3, 0.0, -0.4])  # rad/s, inside every limit


@pytest.fixture(scope="module")
def arm(pa10):
    return ArmInfo.of(pa10.arm)


@pytest.fixture(scope="module")
def module_hub():
    hub = Hub()
    yield hub
    hub.kill()


@pytest.fixture(params=["virtual", "remote", "socketcan"])
def bus(request):
    if request.param == "socketcan" and not HAS_VCAN:
        pytest.skip(NO_VCAN)
    if request.param == "remote":
        return BusEnv("remote", request.getfixturevalue("module_hub"))
    return BusEnv(request.param)


@pytest.fixture(params=["virtual", "remote"])
def fault_bus(request):
    """The fault tests run on the virtual and the remote bus; "the hub goes away" kills a hub of
    the test's own."""
    if request.param == "remote":
        hub = Hub()
        yield BusEnv("remote", hub)
        hub.kill()
    else:
        yield BusEnv("virtual")


class Rig:
    """Servo simulator, driver and monitor on one bus; activated."""

    def __init__(self, bus: BusEnv, arm, activate=True, watchdog_cycles=3, **driver_config):
        self.bus = bus
        self.sim = in_fifo_thread(ServoSim(bus.config(), arm.lower_rad, arm.upper_rad, arm.vmax_rad_s, Q0,
                                           watchdog_cycles=watchdog_cycles).start)
        self.monitor = Monitor(bus.config())
        cfg = {"bus": bus.config(), "control_rate_hz": RATE_HZ, "rx_priority": RT_PRIORITY, **driver_config}
        self.driver = Pa10CanDriver(arm, cfg)
        self.driver.configure()
        if activate:
            self.driver.activate()

    def close(self):
        for f in (self.driver.shutdown, self.sim.close, self.monitor.close):
            try:
                f()
            except Exception:  # noqa: BLE001 - a bus taken away by the test
                pass

    def settle(self, s=0.15):
        time.sleep(s)

    def assert_nothing_moves(self, bus_up=True):
        """The servo is braked and at rest; on the bus, a STOP after the last moving command
        and every axis's last command at zero speed with its brake engaged."""
        t_end = time.monotonic() + 1.0
        while not self.sim.snapshot()["braked"] and time.monotonic() < t_end:
            time.sleep(0.01)
        snap = self.sim.snapshot()
        assert snap["braked"], snap
        assert not any(snap["qdot"]), snap["qdot"]
        if not bus_up:
            return
        frames = self.monitor.frames
        moving = [i for i, f in enumerate(frames) if f[2] and f[2].startswith("PA10_Cmd")
                  and (f[3]["SpeedCmd"] != 0 or f[3]["BrakeRelease"])]
        stops = [i for i, f in enumerate(frames) if f[2] == "PA10_Control"
                 and f[3]["ControlCommand"] == p.CTRL_STOP]
        assert stops and (not moving or stops[-1] > moving[-1]), "no STOP after the last motion"
        for a in p.AXES:
            last = [f for f in frames if f[2] == f"PA10_Cmd_{a}"][-1][3]
            assert last["SpeedCmd"] == 0 and last["BrakeRelease"] == 0 and last["DeadMan"] == 0, (a, last)


# For tests that are not about the 3-cycle watchdogs: this VM stalls for 30-100 ms by itself, and
# at 100 Hz a 3-cycle watchdog (the servo's or the driver's) then trips in a test about something
# else (seen in full runs: the lifecycle, the rate and the angle-limit tests, once each). The
# watchdog tests keep the real 3 cycles.
STALL_TOLERANT = {"watchdog_cycles": 20, "status_missing_cycles": 20}


@pytest.fixture
def rig_factory(arm):
    rigs = []

    def make(bus, **kw):
        rigs.append(Rig(bus, arm, **kw))
        return rigs[-1]
    yield make
    for r in rigs:
        r.close()


# --------------------------------------------------------------------------- protocol


def test_dbc_loads_and_carries_the_pa10_words_and_units():
    db = cantools.database.load_file(str(DBC))
    ids = {m.frame_id for m in db.messages}
    assert ids == {p.CONTROL_ID, p.SYNC_ID, *p.CMD_IDS, *p.STATUS_IDS}
    c = p.codec()
    # 0.5 rad/s is 2500 PA10 speed counts; an independent decode gives both views
    f = c.command(2, p.MODE_RUN, 7, p.speed_counts(0.5))
    raw = db.decode_message(f.arbitration_id, f.data, scaling=False, decode_choices=False)
    phys = db.decode_message(f.arbitration_id, f.data, decode_choices=False)
    assert raw["SpeedCmd"] == 2500 and phys["SpeedCmd"] == pytest.approx(0.5)
    assert f.data[0] | f.data[1] << 8 == p.MODE_RUN  # bytes 0-1: the PA10 command word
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
    n, err = cycle(d, 25, fast, RATE_HZ)
    assert err is None, err
    s = d.read()
    assert time.monotonic() - s.t_s < 0.1 and (s.status & 0x0FF7) == 0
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
    sim = ServoSim(bus.config()).start()
    sim.drop_status(10_000, axes=[2, 5])
    d = Pa10CanDriver(arm, {"bus": bus.config(), "configure_timeout_s": 0.3})
    try:
        with pytest.raises(CommunicationTimeout) as e:
            d.configure()
        assert "S3, W1" in str(e.value) and d.state is Lifecycle.ERROR
    finally:
        d.shutdown()
        sim.close()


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
        procs.append(subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "remote", "-c",
                                       bus.hub.url, "-f", str(log)], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        time.sleep(1.5)  # the logger connected (the simulator is: sim_process waits for it)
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
        for pr in procs:
            pr.send_signal(signal.SIGINT)
            pr.wait(10)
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
    """Garbage from a third client while the driver cycles: unknown ids, wrong lengths, remote
    and extended frames, statuses out of range or with an echo of no recent sync, replayed
    (stale) commands. The driver stays active, the servo obeys none of it, both count it."""
    rig = rig_factory(bus, **STALL_TOLERANT)
    rnd = np.random.default_rng(11)
    inject = can.Bus(**bus.config())
    try:
        def junk(k):
            if k < 2:
                return  # the servo has taken a command: a replay is older than it
            for _ in range(20):
                kind = int(rnd.integers(0, 6))
                if kind == 0:
                    m = can.Message(arbitration_id=int(rnd.choice([0x7FF, 0x200, 0x181 + 9])),
                                    data=bytes(rnd.integers(0, 256, 8).tolist()), is_extended_id=False)
                elif kind == 1:
                    i = int(rnd.choice([*p.CMD_IDS, *p.STATUS_IDS, p.SYNC_ID, p.CONTROL_ID]))
                    m = can.Message(arbitration_id=i, data=bytes(rnd.integers(0, 256, int(rnd.choice([0, 1, 5, 7]))).tolist()),
                                    is_extended_id=False)
                elif kind == 2:
                    m = can.Message(arbitration_id=p.CMD_IDS[0], data=bytes(8), is_extended_id=True)
                elif kind == 3:  # an angle far outside the joint's range
                    m = p.codec().status_frame(2, p.Status(p.ST_CONTROL, p.ANGLE_COUNTS_MAX, 0, rig.driver._sync))
                elif kind == 4:  # an echo of no recent sync
                    m = p.codec().status_frame(1, p.Status(p.ST_CONTROL, 0, 0, (rig.driver._sync + 64) & 0xFF))
                else:  # a command with an old alive counter (a replay)
                    m = p.codec().command(0, p.MODE_RUN, (rig.driver._alive - 3) & 0xFF, 30000)
                inject.send(m)
        n, err = cycle(rig.driver, 40, MOVE, RATE_HZ, junk)
        assert err is None and n == 40, err
    finally:
        inject.shutdown()
    c, s = rig.driver.counters, rig.sim.counters
    assert c["out_of_range"] > 0 and c["stale"] > 0 and c["unknown_id"] > 0 and c["bad_frame"] > 0
    assert c["bad_length"] > 0 and c["foreign_controller"] > 0
    assert s["stale_alive"] > 0 and s["bad_length"] > 0 and s["bad_frame"] > 0
    assert max(abs(v) for v in rig.sim.snapshot()["qdot"]) <= 0.4 + 1e-9  # never the 30000 counts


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


status_frames = st.builds(
    lambda j, word, angle, speed, echo: can.Message(
        arbitration_id=p.STATUS_IDS[j], data=_status_data(word, angle, speed, echo), is_extended_id=False),
    st.integers(0, 6), st.integers(0, 0xFFFF), st.integers(-p.ANGLE_COUNTS_MAX, p.ANGLE_COUNTS_MAX),
    st.integers(-32767, 32767), st.integers(0, 255))


@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
@given(batch=st.lists(st.one_of(frames, status_frames), min_size=1, max_size=4))
def test_the_driver_listener_counts_every_frame_and_keeps_only_valid_statuses(arm, batch):
    """Any frame, malformed or not: the listener never raises, counts it exactly once, and a
    status it keeps is plausible, answers a recent sync and is newer than the one before."""
    lo = [p.angle_counts(v - 0.1) for v in arm.lower_rad]
    hi = [p.angle_counts(v + 0.1) for v in arm.upper_rad]
    smax = [p.speed_counts(2 * v) for v in arm.vmax_rad_s]
    L = StatusListener(lo, hi, smax)
    L.expect(100)
    for m in batch:
        before = dict(L.counts)
        prev = list(L.latest)
        L.on_message_received(m)
        changed = {k for k in L.counts if L.counts[k] != before[k]}
        assert len(changed) == 1 and sum(L.counts.values()) == sum(before.values()) + 1
        if changed == {"status"}:
            j = m.arbitration_id - p.STATUS_BASE_ID
            st_ = L.latest[j][1]
            assert lo[j] <= st_.angle <= hi[j] and abs(st_.speed) <= smax[j]
            assert (100 - st_.echo) & 0xFF < 128
            if prev[j] is not None:
                assert (100 - st_.echo) & 0xFF < (100 - prev[j][1].echo) & 0xFF
        else:
            assert L.latest == prev


command_frames = st.builds(
    lambda j, mode, alive, speed, torque: can.Message(
        arbitration_id=p.CMD_IDS[j], is_extended_id=False,
        data=p.codec().cmd[j].encode({"ServoOn": mode & 1, "BrakeRelease": mode >> 1 & 1,
                                      "TorqueMode": mode >> 2 & 1, "DeadMan": mode >> 3 & 1,
                                      "ModeReserved": mode >> 4 & 0xFFF, "AliveCounter": alive,
                                      "CmdReserved": 0, "SpeedCmd": speed, "TorqueCmd": torque},
                                     scaling=False, strict=False)),
    st.integers(0, 6), st.integers(0, 0xFFFF), st.integers(0, 255), st.integers(-32768, 32767),
    st.integers(-32768, 32767) | st.just(0))
control_frames = st.builds(lambda c, m: can.Message(arbitration_id=p.CONTROL_ID, data=bytes([c, m]),
                                                    is_extended_id=False),
                           st.integers(0, 255), st.integers(0, 255))
sync_frames = st.builds(lambda k, per: p.codec().sync_frame(k, per), st.integers(0, 255),
                        st.floats(0, 7, allow_nan=False))


@pytest.fixture(scope="module")
def lone_sim(arm):
    """A simulator on a virtual bus of its own (its status replies go nowhere)."""
    sim = ServoSim({"interface": "virtual", "channel": "hypothesis-sim"}, arm.lower_rad,
                   arm.upper_rad, arm.vmax_rad_s, Q0, time_constant_s=0.0).start()
    yield sim
    sim.close()


@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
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
    for f in (c.control_frame(p.CTRL_CLEAR_ALARMS), c.control_frame(p.CTRL_ENTER_CONTROL),
              c.control_frame(p.CTRL_BRAKE_RELEASE), c.command(0, p.MODE_RUN, 10, 1000),
              c.sync_frame(1, 0.02)):
        sim.on_message_received(f)
    stale = sim.counters["stale_alive"]
    for alive in (10, 9, 200):  # repeated, older, far older
        sim.on_message_received(c.command(0, p.MODE_RUN, alive, 4000))
    sim.on_message_received(c.sync_frame(2, 0.02))
    assert sim.counters["stale_alive"] == stale + 3
    assert sim.snapshot()["cmd"][0] == pytest.approx(0.2)  # the stale 0.8 rad/s was not taken


def test_an_over_speed_command_alarms_the_servo_and_brakes_every_axis(arm):
    sim = ServoSim({"interface": "virtual", "channel": "over-speed"}, arm.lower_rad, arm.upper_rad,
                   arm.vmax_rad_s, Q0).start()
    c = p.codec()
    try:
        for f in (c.control_frame(p.CTRL_ENTER_CONTROL), c.control_frame(p.CTRL_BRAKE_RELEASE),
                  c.command(1, p.MODE_RUN, 1, 100), c.sync_frame(1, 0.02),
                  c.command(0, p.MODE_RUN, 1, p.speed_counts(1.2 * arm.vmax_rad_s[0])), c.sync_frame(2, 0.02)):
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
    from amsipd.runtime.daemon import Service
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
