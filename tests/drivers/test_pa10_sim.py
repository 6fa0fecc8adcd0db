"""The simulated arm (first-order servo lag, real-time integration on a fake clock, servo-like
faults) and the scene camera."""

import math
import threading
import time

import numpy as np
import pytest

from drivers.pa10_sim import SceneCamera, SimArm
from hal import (
    STATUS_LIMIT_NEG,
    STATUS_LIMIT_POS,
    STATUS_SERVO_OFF,
    STATUS_VELOCITY_LIMIT,
    DriverConfigError,
    DriverFault,
    Lifecycle,
    LimitFault,
    NotActiveError,
)
from helpers.clock import FakeClock


@pytest.fixture
def clock():
    return FakeClock()


def active(arm, clock, **config):
    d = SimArm(arm, config, name="sim", clock=clock)
    d.configure()
    d.activate()
    return d


def test_read_while_inactive_is_at_rest_with_servo_off(planar, clock):
    d = SimArm(planar.arm, {"initial_q_rad": [0.1, 0.2, 0.3, 0.4]}, clock=clock)
    d.configure()
    clock.step(1.0)
    s = d.read()
    assert s.state is Lifecycle.INACTIVE and s.status == STATUS_SERVO_OFF and s.t_s == clock.t
    np.testing.assert_allclose(s.q_rad, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(s.qdot_rad_s, 0)
    with pytest.raises(NotActiveError):
        d.write(np.zeros(4))


def test_configure_failure_is_error_and_driver_fault(planar, clock):
    d = SimArm(planar.arm, {"fail_configure": True}, clock=clock)
    with pytest.raises(DriverConfigError, match="fail_configure") as e:
        d.configure()
    assert isinstance(e.value, DriverFault)
    assert d.state is Lifecycle.ERROR and d.faults == (str(e.value),)
    assert d.read().state is Lifecycle.ERROR


def test_first_order_lag_step_response_is_exact(planar, clock):
    tau = 0.1
    d = active(planar.arm, clock, time_constant_s=tau)
    v = np.array([0.5, -0.5, 0.25, 1.0])
    d.write(v)
    clock.step(tau)
    s = d.read()
    np.testing.assert_allclose(s.qdot_rad_s, v * (1 - math.exp(-1)), rtol=1e-12)  # 63 %
    np.testing.assert_allclose(s.q_rad, v * tau * math.exp(-1), rtol=1e-9)  # v (t - tau (1 - e^-t/tau))
    # the same over many small steps: the integration is exact for a held command
    e = active(planar.arm, FakeClock(), time_constant_s=tau)
    e.write(v)
    for _ in range(10):
        e._clock.step(tau / 10)
        e.read()
    np.testing.assert_allclose(e.read().q_rad, s.q_rad, rtol=1e-9)


def test_constant_velocity_integrates_without_lag(pa10, clock):
    d = active(pa10.arm, clock, time_constant_s=0)
    v = np.array([0.1, -0.2, 0.3, 0.1, -0.5, 0.4, 0.2])
    d.write(v)
    clock.step(0.5)
    d.write(v)  # the write advances the state as a read does
    clock.step(0.5)
    s = d.read()
    np.testing.assert_allclose(s.q_rad, v * 1.0, atol=1e-12)
    np.testing.assert_allclose(s.qdot_rad_s, v)
    np.testing.assert_array_equal(d.last_command, v)
    assert s.status == 0 and s.faults == ()


def test_position_limit_stops_at_the_limit_and_names_the_joint(pa10, clock):
    arm = pa10.arm  # S2 (index 1) is bounded at +-91 deg
    q0 = np.zeros(7)
    q0[1] = arm.upper_rad[1] - 0.05
    d = SimArm(arm, {"initial_q_rad": q0.tolist(), "time_constant_s": 0}, name="sim", clock=clock)
    d.configure()
    d.activate()
    cmd = np.zeros(7)
    cmd[1] = 0.5
    d.write(cmd)
    clock.step(1.0)
    with pytest.raises(LimitFault, match=r"joint S2 at its positive limit 91\.0 deg.*STATUS_LIMIT_POS") as e:
        d.write(cmd)
    assert e.value.joint == "S2" and e.value.status == STATUS_LIMIT_POS and e.value.device == "sim"
    s = d.read()
    assert s.state is Lifecycle.ERROR and s.status & STATUS_LIMIT_POS and s.status & STATUS_SERVO_OFF
    assert s.q_rad[1] == arm.upper_rad[1]
    np.testing.assert_array_equal(s.qdot_rad_s, 0)
    np.testing.assert_array_equal(d.last_command, 0)
    assert any("S2" in f for f in s.faults)
    clock.step(1.0)
    assert d.read().q_rad[1] == arm.upper_rad[1]  # braked


def test_negative_limit_found_by_a_read(pa10, clock):
    arm = pa10.arm
    d = active(arm, clock, time_constant_s=0.02)
    cmd = np.zeros(7)
    cmd[3] = -1.0  # E1, +-137 deg
    d.write(cmd)
    clock.step(5.0)
    s = d.read()
    assert s.state is Lifecycle.ERROR and s.status & STATUS_LIMIT_NEG
    assert s.q_rad[3] == arm.lower_rad[3]
    assert "joint E1 at its negative limit" in s.faults[0] and "STATUS_LIMIT_NEG" in s.faults[0]
    with pytest.raises(NotActiveError, match="faulted"):
        d.write(np.zeros(7))


def test_velocity_over_limit_faults(pa10, clock):
    arm = pa10.arm
    d = active(arm, clock)
    ok = 1.04 * arm.vmax_rad_s
    d.write(ok)
    bad = np.zeros(7)
    bad[4] = 1.06 * arm.vmax_rad_s[4]  # E2, 2 rad/s
    with pytest.raises(LimitFault, match="E2 .*STATUS_VELOCITY_LIMIT") as e:
        d.write(bad)
    assert e.value.status == STATUS_VELOCITY_LIMIT and e.value.joint == "E2"
    s = d.read()
    assert s.state is Lifecycle.ERROR and s.status & STATUS_VELOCITY_LIMIT
    np.testing.assert_array_equal(s.qdot_rad_s, 0)
    np.testing.assert_array_equal(d.last_command, 0)


def test_nan_command_faults_and_stops(planar, clock):
    d = active(planar.arm, clock)
    d.write([0.1, 0.1, 0.1, 0.1])
    clock.step(0.1)
    with pytest.raises(DriverFault, match="rejected the command"):
        d.write([0.1, np.nan, 0.1, 0.1])
    s = d.read()
    assert s.state is Lifecycle.ERROR
    np.testing.assert_array_equal(s.qdot_rad_s, 0)
    np.testing.assert_array_equal(d.last_command, 0)


def test_stop_brakes_at_once_and_stays_active(planar, clock):
    d = active(planar.arm, clock, time_constant_s=0.05)
    d.write([0.5, 0.5, 0.5, 0.5])
    clock.step(0.2)
    assert np.all(d.read().qdot_rad_s > 0.4)
    d.stop()
    s = d.read()
    np.testing.assert_array_equal(s.qdot_rad_s, 0)
    np.testing.assert_array_equal(d.last_command, 0)
    assert s.state is Lifecycle.ACTIVE
    clock.step(1.0)
    np.testing.assert_array_equal(d.read().q_rad, s.q_rad)


def test_shutdown_from_active_stops_first(planar, clock):
    d = active(planar.arm, clock)
    d.write([0.3, 0.0, 0.0, 0.0])
    clock.step(0.1)
    d.shutdown()
    assert d.state is Lifecycle.FINALIZED
    np.testing.assert_array_equal(d.last_command, 0)
    np.testing.assert_array_equal(d._qdot, 0)
    with pytest.raises(NotActiveError):
        d.read()


def test_deactivate_stops(planar, clock):
    d = active(planar.arm, clock)
    d.write([0.3, 0.0, 0.0, 0.0])
    clock.step(0.1)
    d.deactivate()
    s = d.read()
    assert s.state is Lifecycle.INACTIVE and s.status & STATUS_SERVO_OFF
    np.testing.assert_array_equal(s.qdot_rad_s, 0)


def test_continuous_planar_joints_wrap(planar, clock):
    assert planar.arm.continuous.all()
    d = SimArm(planar.arm, {"initial_q_rad": [3.0, -3.0, 0.0, 0.0], "time_constant_s": 0}, clock=clock)
    d.configure()
    d.activate()
    d.write([1.0, -1.0, 0.0, 0.0])
    clock.step(0.5)
    s = d.read()
    np.testing.assert_allclose(s.q_rad, [3.5 - 2 * math.pi, -3.5 + 2 * math.pi, 0, 0], atol=1e-12)
    assert s.state is Lifecycle.ACTIVE and s.faults == ()


def test_measurement_noise_is_seeded(planar, clock):
    cfg = {"noise_rad": 0.01, "noise_seed": 7}
    a, b = (SimArm(planar.arm, cfg, clock=clock) for _ in range(2))
    for d in (a, b):
        d.configure()
    qa, qb = a.read().q_rad, b.read().q_rad
    np.testing.assert_array_equal(qa, qb)
    assert 0 < np.abs(qa).max() < 0.1
    np.testing.assert_array_equal(a._q, 0)  # noise is on the measurement only


def test_simulated_servo_fault_after_activation(planar, clock):
    d = active(planar.arm, clock, time_constant_s=0, fault_after_s=1.0)
    d.write([0.2, 0, 0, 0])
    clock.step(0.5)
    assert d.read().state is Lifecycle.ACTIVE
    clock.step(0.7)
    with pytest.raises(DriverFault, match="fault_after_s"):
        d.write([0.2, 0, 0, 0])
    s = d.read()
    assert s.state is Lifecycle.ERROR
    np.testing.assert_allclose(s.q_rad[0], 0.2)  # moved until the fault at 1.0 s


def test_set_initial_when_not_active(pa10, clock):
    d = SimArm(pa10.arm, {}, clock=clock)
    d.set_initial(np.full(7, 0.1))
    d.configure()
    d.set_initial(np.full(7, 0.2))
    np.testing.assert_allclose(d.read().q_rad, 0.2)
    d.activate()
    with pytest.raises(DriverFault, match="set_initial"):
        d.set_initial(np.zeros(7))
    with pytest.raises(DriverConfigError):
        SimArm(pa10.arm, {}).set_initial([0.0] * 6)


@pytest.mark.parametrize("config, match", [
    ({"speed": 1}, r"unknown config key\(s\) speed \(allowed: initial_q_rad, time_constant_s"),
    ({"time_constant_s": -0.1}, r"time_constant_s: -0.1 is not valid \(allowed: a number >= 0"),
    ({"time_constant_s": "0.02"}, "time_constant_s"),
    ({"noise_rad": True}, "noise_rad"),
    ({"noise_seed": 1.5}, "noise_seed"),
    ({"fail_configure": "yes"}, "fail_configure"),
    ({"fault_after_s": float("nan")}, "fault_after_s"),
    ({"initial_q_rad": [0.0] * 6}, r"initial_q_rad: .*allowed: a list of n numbers"),
    ({"initial_q_rad": [0, 2.0, 0, 0, 0, 0, 0]},
     r"initial_q_rad: joint S2 at 2.0000 rad is outside its limits"),
])
def test_bad_config_names_the_key_and_the_allowed_values(pa10, config, match):
    with pytest.raises(DriverConfigError, match=match):
        SimArm(pa10.arm, config)


def test_real_clock_and_threads_smoke(planar):
    d = SimArm(planar.arm, {"time_constant_s": 0})
    d.configure()
    d.activate()
    stop = threading.Event()
    errors = []

    def reader():
        try:
            while not stop.is_set():
                d.read()
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    t = threading.Thread(target=reader)
    t.start()
    before_first = time.monotonic()
    d.write([0.5, 0, 0, 0])
    after_first = time.monotonic()
    while time.monotonic() - after_first < 0.05:
        d.write([0.5, 0, 0, 0])
    stop.set()
    t.join()
    before_last = time.monotonic()
    s = d.read()
    after_last = time.monotonic()
    assert not errors and s.state is Lifecycle.ACTIVE
    # 0.5 rad/s on the real clock from the first write to the last read, whatever the machine's
    # stalls: the sim's interval lies within [before_first, after_last] and contains
    # [after_first, before_last]
    assert 0.5 * (before_last - after_first) - 1e-9 <= s.q_rad[0] <= 0.5 * (after_last - before_first) + 1e-9
    assert s.q_rad[1:] == pytest.approx(0.0)
    d.shutdown()


# --------------------------------------------------------------------------- camera


def test_scene_camera_by_name_returns_the_scene_with_increasing_seq(planar):
    clock = FakeClock()
    cam = SceneCamera({"scene": "paper-planar4"}, clock=clock)
    with pytest.raises(NotActiveError):
        cam.grab()
    cam.start()
    frames = []
    for _ in range(3):
        frames.append(cam.grab())
        clock.step(0.01)
    assert [f.seq for f in frames] == [0, 1, 2]
    assert [f.t_s for f in frames] == pytest.approx([100.0, 100.01, 100.02])
    assert all(f.image is None for f in frames)
    np.testing.assert_array_equal(frames[0].outlines_m[0], planar.scene.polygon_m)
    assert frames[0].outlines_m is frames[2].outlines_m
    cam.stop()


def test_scene_camera_of_a_spatial_scene_sees_no_outline():
    cam = SceneCamera({"scene": "paper-pa10"})
    cam.start()
    f = cam.grab()
    assert f.outlines_m is None and f.t_s <= time.monotonic()


@pytest.mark.parametrize("config, match", [
    ({}, "scene is missing"),
    ({"scene": "paper-planar4", "fps": 30}, r"unknown config key\(s\) fps"),
    ({"scene": 3}, "scene is a int"),
    ({"scene": "no-such-scene"}, "no such scene"),
])
def test_scene_camera_bad_config(config, match):
    with pytest.raises(DriverConfigError, match=match):
        SceneCamera(config)
