"""The rclpy backend's configuration and environment (no ROS graph needed for most): rclpy absent
is a config error naming the extra; each backend refuses the other's keys; the discovery range
and the Fast DDS profile as the driver sets them; the shipped rclpy configs. Then, with rclpy: a
robot and a driver, each in a process of its own, killed with SIGKILL once matched, leave
nothing in /dev/shm."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from drivers.ros2_control import Ros2ControlDriver, rclpy_backend
from drivers.ros2_control.robot import from_config
from faultlib import shm_names, shm_orphans
from graphs import ARM, needs_rclpy, ros_domain
from helpers import ROOT
from helpers.net import wait_for

pytest.importorskip("xxhash", reason="xxhash (extra ros2) not installed")


def test_rclpy_absent_is_a_config_error_naming_the_extra(monkeypatch):
    real = rclpy_backend.importlib.util.find_spec
    monkeypatch.setattr(rclpy_backend.importlib.util, "find_spec",
                        lambda name, *a: None if name == "rclpy" else real(name, *a))
    with pytest.raises(Exception, match=r"backend: rclpy: rclpy is not importable \(pip install "
                                        r"'amsipd\[ros2-rclpy\]'"):
        Ros2ControlDriver(ARM, {"backend": "rclpy"})


@pytest.mark.parametrize("config,says", [
    ({"backend": "dds"}, "backend: 'dds'"),
    ({"backend": "zenoh", "discovery_range": "LOCALHOST"}, "discovery_range: not used by backend zenoh"),
    pytest.param({"backend": "rclpy", "router": "tcp/127.0.0.1:7447"},
                 "router: not used by backend rclpy", marks=needs_rclpy),
    pytest.param({"backend": "rclpy", "discovery_range": "INTERNET"}, "discovery_range: 'INTERNET'",
                 marks=needs_rclpy),
])
def test_each_backend_refuses_what_is_not_its_own(config, says):
    with pytest.raises(Exception, match=says.replace("(", r"\(")):
        Ros2ControlDriver(ARM, config)


@pytest.mark.parametrize("environ,changes", [
    ({}, {"FASTDDS_DEFAULT_PROFILES_FILE": str(rclpy_backend.PROFILE),
          "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}),
    ({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}, {"FASTDDS_DEFAULT_PROFILES_FILE": str(rclpy_backend.PROFILE),
                                                  "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}),
    ({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/lab.xml"}, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}),
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}),
])
def test_localhost_on_fast_dds_gets_the_loopback_profile(environ, changes):
    env = dict(environ)
    assert rclpy_backend.prepare_env("LOCALHOST", env) == changes
    assert {k: env[k] for k in changes} == changes


def test_the_profile_has_udp_on_the_loopback_and_no_builtin_transports():
    text = rclpy_backend.PROFILE.read_text()
    assert "<address>127.0.0.1</address>" in text and "<type>UDPv4</type>" in text
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert 'is_default_profile="true"' in text


def test_the_environment_wins_over_the_configs_range(monkeypatch):
    monkeypatch.setattr(rclpy_backend, "_prepared", None)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "subnet")
    assert rclpy_backend.requested_range("LOCALHOST") == "SUBNET"
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE")
    assert rclpy_backend.requested_range("off") == "OFF"
    assert rclpy_backend.requested_range(None) == "LOCALHOST"


@pytest.mark.parametrize("name,robot", [("pa10_ros2_dds.yaml", "pa10.yaml"),
                                        ("panda_ros2_dds.yaml", "panda.yaml")])
def test_the_shipped_rclpy_configs(name, robot):
    cfg = yaml.safe_load((ROOT / "config" / name).read_text())
    dcfg = cfg["driver"]["config"]
    assert dcfg["backend"] == "rclpy" and dcfg["discovery_range"] == "LOCALHOST"
    assert cfg["telemetry"]["ros2"]["discovery_range"] == "localhost"
    if rclpy_backend.missing() is None:
        bot = from_config(ROOT / "config" / name, ROOT / "config" / "robots" / robot, 100.0)
        assert bot.command_joints == dcfg["command_joints"] and bot.router is None
        np.testing.assert_array_equal(bot.q, dcfg["sim"]["initial_q_rad"])


DRIVER = """
import sys, time, numpy as np
sys.path[:0] = {paths!r}
from graphs import ARM
from drivers.ros2_control import Ros2ControlDriver
d = Ros2ControlDriver(ARM, {{"backend": "rclpy", "domain_id": {domain}, "configure_timeout_s": 20}})
d.configure(); d.activate()
print("active", flush=True)
while True:
    d.read(); d.write(np.full(7, 0.01)); time.sleep(0.01)
"""


@needs_rclpy
def test_nothing_is_left_in_dev_shm_after_a_kill_9(tmp_path):
    before = shm_names()
    domain = ros_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    cfg = tmp_path / "robot.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"config": {"backend": "rclpy"}}}))
    log = open(tmp_path / "robot.log", "w")
    robot = subprocess.Popen([str(os.path.dirname(sys.executable) + "/amsipd-ros2-robot"), "--config",
                              str(cfg)], env=env, stderr=log, stdout=subprocess.DEVNULL, cwd=ROOT)
    paths = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "ros2_driver"), str(ROOT / "bench")]
    driver = subprocess.Popen([sys.executable, "-c", DRIVER.format(paths=paths, domain=domain)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert driver.stdout.readline().strip() == "active"  # configured on the robot's states
        during = shm_names() - before
        print("\nIN /dev/shm WHILE RUNNING", sorted(during))
    finally:
        for p in (driver, robot):
            p.send_signal(signal.SIGKILL)
            p.wait(10)
    assert wait_for(lambda: not (shm_orphans() - before), 2.0), shm_orphans() - before
    assert not during, during  # nothing at all, not only nothing left


def test_the_daemons_profile_is_the_drivers():
    """The daemon's ROS 2 stage ships its own copy (amsipd may not import drivers): the same."""
    stage = ROOT / "amsipd" / "ros2" / "fastdds_loopback.xml"
    if not stage.exists():
        pytest.skip("no amsipd/ros2/fastdds_loopback.xml in this tree (the daemon's rclpy stage)")
    assert stage.read_bytes() == rclpy_backend.PROFILE.read_bytes()


@pytest.mark.parametrize("name", ["pa10_ros2_dds.yaml", "panda_ros2_dds.yaml"])
def test_the_shipped_rclpy_configs_load(name):
    from amsipd.schema.daemon import load_daemon_config
    from hosts import stage_has_backends

    if not stage_has_backends():
        pytest.skip("telemetry.ros2.backend is not in this tree's schema (the daemon's rclpy stage)")
    cfg = load_daemon_config(ROOT / "config" / name, [])
    assert cfg.telemetry.ros2.backend == "rclpy" and cfg.driver.config["backend"] == "rclpy"
