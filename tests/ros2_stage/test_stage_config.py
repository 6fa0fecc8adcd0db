"""telemetry.ros2's backend in the configuration (no daemon): zenoh by default; rclpy needs no
Zenoh session and no free router port; a bad value names the file, the field and the allowed
values; without rclpy the stage does not open, the line naming the extra."""

from __future__ import annotations

import importlib.util

import pytest

from amsipd.errors import ConfigError
from amsipd.schema.daemon import load_daemon_config

from helpers import ROOT

CONFIG = ROOT / "config" / "planar4_sim.yaml"


def test_backend_defaults_and_rclpy_without_a_zenoh_session():
    r = load_daemon_config(CONFIG, []).telemetry.ros2
    assert (r.backend, r.domain_id, r.discovery_range, r.paths) == ("zenoh", None, "localhost", True)
    # rclpy: no Zenoh session needed, the router's port no conflict
    t = load_daemon_config(CONFIG, ["telemetry.ros2.enabled=true", "telemetry.ros2.backend=rclpy",
                                    "telemetry.enabled=false"]).telemetry
    assert t.ros2.backend == "rclpy" and not t.enabled


@pytest.mark.parametrize("sets, field, allowed", [
    (["telemetry.ros2.backend=dds"], "telemetry.ros2.backend", "'zenoh' or 'rclpy'"),
    (["telemetry.ros2.discovery_range=world"], "telemetry.ros2.discovery_range", "'localhost'"),
    (["telemetry.ros2.enabled=true", "telemetry.ros2.backend=zenoh", "telemetry.enabled=false"],
     "telemetry.ros2.enabled", "telemetry.enabled = true"),
])
def test_bad_backend_config_names_file_field_and_allowed(sets, field, allowed):
    with pytest.raises(ConfigError) as e:
        load_daemon_config(CONFIG, sets)
    (line,) = e.value.problems
    assert line.startswith(str(CONFIG)) and f": {field}: " in line and allowed in line, line


@pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None,
                    reason="rclpy is importable here: the missing-extra line is not reachable")
def test_without_rclpy_the_stage_does_not_open_naming_the_extra(planar):
    from amsipd.ros2.stage import open_stage

    cfg = load_daemon_config(CONFIG, ["telemetry.ros2.enabled=true",
                                      "telemetry.ros2.backend=rclpy"])
    with pytest.raises(ConfigError, match=r"backend: 'rclpy' needs rclpy .* extra ros2-rclpy"):
        open_stage(cfg, planar.arm)
