"""config/pa10_ros2.yaml: valid as shipped (the daemon's schema and the driver's own checks), the
stand-in robot's start shape the CAN simulator's, every endpoint on the loopback and the
telemetry off the router's port."""

from __future__ import annotations

import numpy as np
import yaml

from amsipd.schema.daemon import load_daemon_config
from drivers.ros2_control.robot import from_config
from helpers import ROOT

CONFIG = ROOT / "config" / "pa10_ros2.yaml"


def test_the_shipped_config_is_valid_and_the_driver_takes_it():
    from amsipd.runtime.service import driver_problems

    cfg = load_daemon_config(CONFIG, [])
    assert cfg.driver.name == "ros2_control"
    assert driver_problems(cfg, CONFIG) == []
    assert cfg.telemetry.ros2.enabled and cfg.telemetry.ros2.router == cfg.driver.config["router"]
    assert all(not e.endswith(":7447") for e in cfg.telemetry.listen)


def test_the_stand_in_starts_at_the_can_simulators_start_shape():
    can = yaml.safe_load((ROOT / "config" / "pa10_can_sim.yaml").read_text())
    robot = from_config(CONFIG, ROOT / "config" / "robots" / "pa10.yaml", 100.0)
    np.testing.assert_array_equal(robot.q, can["driver"]["config"]["sim"]["initial_q_rad"])
    assert robot.command_joints == list(robot.joints)  # the controller's order: the arm's
    assert robot.tau == can["driver"]["config"]["sim"]["time_constant_s"]
