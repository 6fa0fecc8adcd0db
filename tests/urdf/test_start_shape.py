"""A URDF arm's start shape reaches the control process: the LBR iiwa 14's on iiwa-shelf
starts with a negative first angle, and "--q-start -0.5,..." was read as an option (the daemon
stopped with exit 7 before READY)."""

from __future__ import annotations

import numpy as np

from amsipd.runtime.control_process import child_argv, parse_child_args


def test_a_start_shape_with_a_negative_first_angle_gets_through():
    q = np.array([-0.5, 1e-17, -3.0, 0.25, -0.0, 2.5, -1.0])
    a = parse_child_args(child_argv('{"a": "-b"}', "--x.yaml", q, "-layout", 3, 4096, 5, 6))
    np.testing.assert_array_equal([float(v) for v in a.q_start.split(",")], q)
    assert (a.config_json, a.config_file, a.layout) == ('{"a": "-b"}', "--x.yaml", "-layout")
    assert (a.fd, a.size, a.wake_fd, a.parent) == (3, 4096, 5, 6)


def test_the_simulated_arm_starts_within_the_limits_of_an_arm_whose_zero_is_outside_them():
    """The Panda's joint 4 ranges over -3.0718..-0.0698 rad: the simulation driver's default
    start (zeros) is clipped into the limits, so panda_sim.yaml needs no initial_q_rad (which
    would also keep the daemon from placing the arm at the scene's start shape)."""
    from amsipd.core.world import load_world
    from drivers.pa10_sim import SimArm

    arm = load_world("panda-box").arm
    sim = SimArm(arm, {})
    sim.configure()
    try:
        q = sim.read().q_rad
    finally:
        sim.shutdown()
    assert np.all((q >= arm.lower_rad) & (q <= arm.upper_rad)), q
    np.testing.assert_array_equal(q, np.clip(0.0, arm.lower_rad, arm.upper_rad))
