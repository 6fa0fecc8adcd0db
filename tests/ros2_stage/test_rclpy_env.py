"""The environment the rclpy backend sets up before rclpy is imported (no rclpy needed): the
domain, the discovery range, and Fast DDS's loopback profile in place of rmw's LOCALHOST (which
adds the shared-memory transport); a lab's own settings left as they are; and the ConfigError
naming the extra when rclpy does not import."""

from __future__ import annotations

import builtins

import pytest

from amsipd.errors import ConfigError
from amsipd.ros2 import rclpy_env as E

VARS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", E.PROFILE_VAR)


@pytest.fixture
def env(monkeypatch):
    for v in VARS:
        monkeypatch.delenv(v, raising=False)
    return monkeypatch


def test_localhost_on_fast_dds_takes_the_loopback_profile(env):
    import os

    r = E.prepare(None, "localhost")
    assert r == E.RosEnv("rmw_fastrtps_cpp", 0, "LOCALHOST", str(E.PROFILE_FILE))
    assert os.environ[E.PROFILE_VAR] == str(E.PROFILE_FILE)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    text = E.PROFILE_FILE.read_text()
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text and "127.0.0.1" in text
    # inherited (a child, a second node): LOCALHOST asked again, the profile is ours
    env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    assert E.prepare(None, "localhost").profile == str(E.PROFILE_FILE)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


def test_a_copy_of_the_profile_counts_as_ours(env, tmp_path):
    import os

    copy = tmp_path / "driver_copy.xml"
    copy.write_bytes(E.PROFILE_FILE.read_bytes())
    env.setenv(E.PROFILE_VAR, str(copy))
    env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    assert E.prepare(None, None).profile == str(copy)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


def test_the_labs_own_settings_are_kept(env, tmp_path):
    import os

    own = tmp_path / "lab.xml"
    own.write_text("<dds/>")
    env.setenv(E.PROFILE_VAR, str(own))
    env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")
    assert E.prepare(None, "subnet") == E.RosEnv("rmw_fastrtps_cpp", 0, "LOCALHOST", str(own))
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    env.delenv(E.PROFILE_VAR)
    env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    assert E.prepare(None, "localhost").profile is None  # the environment's range wins
    env.setenv("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
    env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    r = E.prepare(None, None)
    assert r.rmw == "rmw_cyclonedds_cpp" and r.profile is None and E.PROFILE_VAR not in os.environ


def test_the_domain_the_configs_else_the_environments(env):
    assert E.prepare(None, None).domain_id == 0
    env.setenv("ROS_DOMAIN_ID", "42")
    assert E.prepare(None, None).domain_id == 42
    assert E.prepare(7, None).domain_id == 7
    for bad in ("300", "x"):
        env.setenv("ROS_DOMAIN_ID", bad)
        with pytest.raises(ConfigError, match="domain_id: null takes ROS_DOMAIN_ID"):
            E.prepare(None, None)
    env.setenv("ROS_DOMAIN_ID", "1")
    env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "everywhere")
    with pytest.raises(ConfigError, match="allowed: LOCALHOST, SUBNET, OFF, SYSTEM_DEFAULT"):
        E.prepare(None, None)


def test_without_rclpy_a_config_error_names_the_extra(monkeypatch):
    real = builtins.__import__

    def no_rclpy(name, *a, **k):
        if name.split(".")[0] in ("rclpy", "nav_msgs"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rclpy)
    with pytest.raises(ConfigError) as e:
        E.import_rclpy()
    line = e.value.problems[0]
    assert line.startswith("<telemetry.ros2>: backend: 'rclpy' needs rclpy")
    assert "ros2-rclpy" in line and "(allowed: 'zenoh'" in line
