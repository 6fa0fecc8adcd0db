"""The MuJoCo driver on its own (docs/writing-a-driver.md, section 5): found by its entry point,
the lifecycle, the command as what the joint does (gravity compensated), the physics paced in
real time on its own thread, stop, limits, a contact with the workpiece (a fault naming the link
and the geom, or counted), bad options named with the allowed values. Real time, short: each
test runs the physics for well under a second."""

import math
import threading
import time

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the mujoco extra is not installed "
                             "(pip install -e '.[mujoco]'): the MuJoCo driver cannot run")

from drivers.mujoco_sim import MujocoArm  # noqa: E402
from hal import (  # noqa: E402
    STATUS_LIMIT_POS,
    STATUS_SERVO_OFF,
    STATUS_VELOCITY_LIMIT,
    ArmDriver,
    DriverConfigError,
    DriverFault,
    Lifecycle,
    LimitFault,
    NotActiveError,
    Placeable,
    Summarized,
    load_driver,
)


def running(world, scene, **config):
    d = MujocoArm(world.arm, {"scene": scene, **config})
    d.configure()
    d.activate()
    return d


def hold(d, qdot, seconds: float, period_s: float = 0.01):
    """Command ``qdot`` every period for ``seconds`` (the control loop's part)."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        d.write(qdot)
        time.sleep(period_s)


def physics_threads():
    return [t for t in threading.enumerate() if t.name == "mujoco physics"]


def test_found_by_its_entry_point_with_its_capabilities(planar):
    cls = load_driver("mujoco_sim", ArmDriver)
    assert cls is MujocoArm
    d = cls(planar.arm, {"scene": "paper-planar4"})
    assert isinstance(d, Placeable) and isinstance(d, Summarized)


def test_lifecycle_in_order_and_the_thread_ends_at_shutdown(planar):
    d = MujocoArm(planar.arm, {"scene": "paper-planar4", "initial_q_rad": [0.1, 0.2, 0.3, 0.4]})
    with pytest.raises(NotActiveError):
        d.read()
    d.configure()
    s = d.read()
    assert s.state is Lifecycle.INACTIVE and s.status & STATUS_SERVO_OFF
    np.testing.assert_allclose(s.q_rad, [0.1, 0.2, 0.3, 0.4], atol=1e-6)
    with pytest.raises(NotActiveError):
        d.write(np.zeros(4))
    d.activate()
    d.write(np.full(4, 0.1))
    time.sleep(0.05)
    d.deactivate()
    assert d.read().state is Lifecycle.INACTIVE
    d.shutdown()
    assert d.state is Lifecycle.FINALIZED and not physics_threads()
    assert d.summary()["mujoco"]["steps"] > 0


def test_the_command_is_what_the_joint_does_and_gravity_is_compensated(pa10):
    """The PA10 in gravity, at rest for 0.3 s: it does not sag; then one joint commanded: it
    turns at the command, the others (their servos, the coupling) within a few mrad/s."""
    q0 = np.array([0.3, -0.6, 0.2, 1.3, 0.1, 0.7, 0.0])
    d = running(pa10, "paper-pa10", initial_q_rad=q0.tolist())
    try:
        time.sleep(0.3)
        s = d.read()
        np.testing.assert_allclose(s.q_rad, q0, atol=1e-4)
        cmd = np.zeros(7)
        cmd[1] = 0.2
        hold(d, cmd, 0.4)
        s = d.read()
        assert s.qdot_rad_s[1] == pytest.approx(0.2, rel=0.02)
        assert np.abs(np.delete(s.qdot_rad_s, 1)).max() < 0.01
    finally:
        d.shutdown()


def test_the_physics_runs_in_real_time_on_its_own_thread(planar):
    """Steps at 500 Hz against the monotonic clock (loose bounds: the machine stalls), samples
    stamped with the step's time, increasing."""
    d = running(planar, "paper-planar4", initial_q_rad=[0.1, 0.2, 0.3, 0.4])
    try:
        assert len(physics_threads()) == 1
        t0, s0 = time.monotonic(), d.read()
        stamps = []
        while time.monotonic() - t0 < 0.6:
            stamps.append(d.read().t_s)
            time.sleep(0.005)
        elapsed = time.monotonic() - t0
        s = d.read()
        assert s.t_s > s0.t_s and all(b >= a for a, b in zip(stamps, stamps[1:]))
        assert s.t_s >= stamps[-1]  # the latest step's sample
        fig = d.summary()["mujoco"]
        assert 0.8 * 500 * elapsed < fig["steps"] < 1.2 * 500 * (elapsed + 0.1)
        assert 0.9 < fig["realtime_factor"] < 1.1
        assert fig["step_cost_us_mean"] > 0 and fig["distance_queries"] > 0
    finally:
        d.shutdown()


def test_stop_zeroes_the_command_at_once_in_every_state(planar, tmp_path):
    log = tmp_path / "commands.csv"
    d = running(planar, "paper-planar4", initial_q_rad=[0.1, 0.2, 0.3, 0.4], command_log=str(log))
    try:
        hold(d, np.full(4, 0.3), 0.1)
        d.stop()
        time.sleep(0.1)  # ten servo time constants
        assert np.abs(d.read().qdot_rad_s).max() < 1e-3
        assert d.state is Lifecycle.ACTIVE
        d.write(np.full(4, 0.3))
    finally:
        d.shutdown()  # from ACTIVE: stops first
    kinds = [line.split(",")[1] for line in log.read_text().splitlines()]
    assert kinds[-2:] == ["stop", "write"] or kinds[-1] == "halt"
    assert "stop" in kinds and kinds[-1] == "halt"


def test_a_joint_at_its_limit_is_a_limit_fault_naming_it(pa10):
    q0 = np.array([0.0, 0.0, 0.0, math.radians(134), 0.0, 0.0, 0.0])  # E1 3 deg from its limit
    d = running(pa10, "paper-pa10", initial_q_rad=q0.tolist())
    try:
        cmd = np.zeros(7)
        cmd[3] = 0.5
        with pytest.raises(DriverFault):
            hold(d, cmd, 1.0)
        s = d.read()
        assert s.state is Lifecycle.ERROR and s.status & STATUS_LIMIT_POS
        assert "joint E1 at its positive limit 137.0 deg" in s.faults[0]
        time.sleep(0.1)
        assert abs(d.read().qdot_rad_s[3]) < 0.05  # braked (the limit's soft constraint lets go slowly)
    finally:
        d.shutdown()


def test_a_command_over_the_velocity_limit_faults(planar):
    d = running(planar, "paper-planar4")
    try:
        with pytest.raises(LimitFault, match=r"q2 \+2\.000 rad/s \(limit 1\.000\)") as e:
            d.write([0.0, 2.0, 0.0, 0.0])
        assert e.value.status == STATUS_VELOCITY_LIMIT and d.state is Lifecycle.ERROR
    finally:
        d.shutdown()


# the planar arm along +x, its first joint turned up into the workpiece's hanging block
# (its underside at y = 0.65 for x in 0.85 .. 1.60): link 2 touches it at about 0.39 rad
INTO_THE_BLOCK = [0.5, 0.0, 0.0, 0.0]


def test_a_contact_is_a_fault_naming_the_link_and_the_geom(planar, tmp_path):
    log = tmp_path / "commands.csv"
    d = running(planar, "paper-planar4", initial_q_rad=[0.0, 0.0, 0.0, 0.0], command_log=str(log))
    try:
        with pytest.raises(NotActiveError, match="the driver is error"):  # the fault came between writes
            hold(d, INTO_THE_BLOCK, 2.0)
        s = d.read()
        assert s.state is Lifecycle.ERROR
        assert s.faults[0].startswith("mujoco_sim[planar4]: contact between link 2 (joint q2) "
                                      "and workpiece piece")
        assert "on_contact: fault" in s.faults[0] and "the arm was stopped" in s.faults[0]
        fig = d.summary()["mujoco"]
        assert fig["contacts"] >= 1 and fig["first_contact"] in s.faults[0]
        assert fig["min_distance_m"] < 0.02
    finally:
        d.shutdown()
    rows = [line.split(",") for line in log.read_text().splitlines()]
    kinds = [r[1] for r in rows]
    i = kinds.index("contact")
    assert kinds[i + 1] == "brake" and float(rows[i + 1][2]) == 0.0  # zero command at once
    assert "write" not in kinds[i + 1:]


def test_on_contact_count_counts_and_does_not_stop(planar):
    d = running(planar, "paper-planar4", initial_q_rad=[0.0, 0.0, 0.0, 0.0], on_contact="count")
    try:
        hold(d, INTO_THE_BLOCK, 1.2)
        assert d.state is Lifecycle.ACTIVE and not d.read().faults
        fig = d.summary()["mujoco"]
        assert fig["contacts"] >= 1 and fig["contact_steps"] > 1 and fig["deepest_penetration_m"] > 0
        assert fig["min_distance_m"] < 0
    finally:
        d.shutdown()


@pytest.mark.parametrize("config, match", [
    ({}, r"scene: None is not valid \(allowed: the daemon's own scene"),
    ({"scene": "no-such-scene"}, "scene: .*no-such-scene"),
    ({"scene": "paper-pa10"}, "is the scene of robot pa10 .* the arm driven is planar4"),
    ({"on_contact": "warn"}, r"on_contact: 'warn' is not valid \(allowed: fault \| count"),
    ({"radius_m": 0}, r"radius_m: 0 is not valid \(allowed: a number 0.001 .. 0.5"),
    ({"physics_rate_hz": 100}, r"physics_rate_hz: 100 is not valid \(allowed: a number 500 .. 5000"),
    ({"servo_time_constant_s": 0.002}, "servo_time_constant_s: 0.002 is not valid .*at least two physics steps"),
    ({"thread_priority": True}, r"thread_priority: True is not valid \(allowed: an integer 1 .. 99"),
    ({"initial_q_rad": [0, 0]}, r"initial_q_rad: \[0.0, 0.0\] is not valid"),
    ({"distance_rate_hz": "33"}, "distance_rate_hz: '33' is not valid"),
    ({"spin": 1}, r"unknown config key\(s\) spin \(allowed: scene, on_contact"),
])
def test_bad_config_names_the_key_and_the_allowed_values(planar, config, match):
    if config and "scene" not in config:
        config = {"scene": "paper-planar4", **config}
    with pytest.raises(DriverConfigError, match=match):
        MujocoArm(planar.arm, config)


def test_a_timed_obstacle_appears_on_the_drivers_clock():
    """paper-planar4-obstacle: the square is parked (left out of the distance queries) until
    its time after the first command, then where the scene puts it."""
    from amsipd.core.world import load_world

    w = load_world("paper-planar4-obstacle")
    d = MujocoArm(w.arm, {"scene": "paper-planar4-obstacle", "initial_q_rad": [1.2, 1.8, 2.5, 2.4]})
    ob = d.built.obstacles[0]
    mine = [g for g, label in d.built.scene_geoms if label.startswith("obstacle 1")]
    d._move_obstacles(10.0)  # no command yet
    assert d.data.mocap_pos[ob.mocap][2] < -100
    d._t_first_cmd = 100.0
    d._move_obstacles(100.0 + 44.9)
    mujoco.mj_forward(d.model, d.data)
    assert set(mine) <= d._parked_geoms()
    d._move_obstacles(100.0 + 45.1)
    mujoco.mj_forward(d.model, d.data)
    assert not d._parked_geoms()
    np.testing.assert_allclose(d.data.geom_xpos[mine[0]][:2], [2.30, 0.90], atol=1e-9)  # its centre


def test_model_out_writes_the_mjcf_that_mujoco_loads_again(pa10, tmp_path):
    out = tmp_path / "pa10.xml"
    d = MujocoArm(pa10.arm, {"scene": "paper-pa10", "model_out": str(out)})
    d.configure()
    d.shutdown()
    m = mujoco.MjModel.from_xml_path(str(out))
    assert (m.nbody, m.ngeom, m.njnt) == (d.model.nbody, d.model.ngeom, d.model.njnt)
