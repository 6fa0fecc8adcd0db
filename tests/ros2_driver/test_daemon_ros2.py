"""``amsipd run --config config/pa10_ros2.yaml`` with the router (amsipd-zenoh-router) and the
stand-in robot (amsipd-ros2-robot) in processes of their own, in one process group, on free
loopback ports (issue 20, acceptance): the whole path (S of the actual arm > 0, the hand within
2 mm of the path), the commands at the control rate and the last one all zeros, an rmw_zenoh
participant the project did not write listing and receiving the topics during the run, and the
faults with real processes (the robot stops publishing, the router dies, SIGTERM to the whole
group), after each of which nothing is left behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from faultlib import DETECTED, stamp
from helpers import ROOT
from helpers.net import free_port
from hosts import DaemonHost

pytest.importorskip("xxhash", reason="xxhash (extra ros2) not installed")
pytestmark = pytest.mark.integration

CONFIG = ROOT / "config" / "pa10_ros2.yaml"
BIN = Path(sys.executable).parent
RATE_HZ = 100.0


class Ros2Host(DaemonHost):
    """The router and the stand-in robot (what a ROS 2 host runs), then the daemon, all in the
    router's process group; the config is config/pa10_ros2.yaml on free ports."""

    def __init__(self, tmp: Path, robot_file: Path | None = None):
        super().__init__("zenoh", tmp, robot_file)

    def assert_nothing_left(self) -> None:
        left = self.left_in_shm()
        assert not left, f"left in /dev/shm: {left}"


@pytest.fixture
def host(tmp_path):
    h = Ros2Host(tmp_path)
    try:
        yield h
    finally:
        h.close()


@pytest.mark.parametrize("duration_s", [
    pytest.param(8.0, id="first 8 s"),
    pytest.param(22.0, id="whole path", marks=pytest.mark.slow),  # the evidence of issue 20
])
def test_the_whole_path_through_the_ros2_control_driver(host, duration_s):
    """The PA10's path (20 s) through ros2_control's topics: in make test its first 8 s, the
    whole of it with `pytest -m slow`."""
    pytest.importorskip("zenoh_ros2_sdk", reason="zenoh-ros2-sdk (extra test) not installed")
    from test_participant import run_participant

    t_ready = host.start_daemon(duration_s=duration_s)
    # during the run: an rmw_zenoh participant of its own lists and receives the topics
    rep = run_participant(host.router_port, {
        "/amsip/pa10_ros2/joint_states": "sensor_msgs/msg/JointState",
        "/amsip/pa10_ros2/hand_pose": "geometry_msgs/msg/PoseStamped",
        "/forward_velocity_controller/commands": "std_msgs/msg/Float64MultiArray"}, seconds=3.0)
    rc, t_exit = host.wait_daemon(60)
    log = host.text("daemon")
    assert rc == 0, log[-3000:]
    figures, robot, cmd = host.path_run(t_ready, t_exit)
    figures.update(participant={k: (v["n"], round(v["per_s"], 1), round(v["rate_hz"], 1))
                                for k, v in rep["received"].items()}, topics=rep["topics"])
    print("\nFIGURES", json.dumps(figures))
    assert figures["S_actual_min"] > 0
    assert figures["path_error_max_mm"] < 2.0
    assert abs(figures["command_rate_median_hz"] - RATE_HZ) < 0.05 * RATE_HZ
    assert not cmd[-1].any() and robot["last_command"] == [0.0] * 7
    topics = rep["topics"]
    for name, ty in (("/amsip/pa10_ros2/joint_states", "sensor_msgs/msg/JointState"),
                     ("/amsip/pa10_ros2/hand_pose", "geometry_msgs/msg/PoseStamped"),
                     ("/joint_states", "sensor_msgs/msg/JointState"),
                     ("/forward_velocity_controller/commands", "std_msgs/msg/Float64MultiArray")):
        assert topics.get(name) == [ty], topics
    got = rep["received"]
    for name in ("/amsip/pa10_ros2/joint_states", "/amsip/pa10_ros2/hand_pose"):
        assert got[name]["per_s"] > 25 and 25 < got[name]["rate_hz"] < 45, got  # 33 Hz frames
    cmds = got["/forward_velocity_controller/commands"]
    assert cmds["per_s"] > 75 and 80 < cmds["rate_hz"] < 120, got  # 100 Hz commands
    host.router.send_signal(signal.SIGTERM)
    assert host.router.wait(10) == 0
    host.assert_nothing_left()


@pytest.mark.parametrize("fault", ["robot stops publishing", "router dies", "SIGTERM to the group"])
def test_faults_with_real_processes(host, fault):
    host.start_daemon(duration_s=60, out=False)  # the exit is not held by a report
    time.sleep(2.0)  # past READY, the arm moving
    t_fault = time.monotonic()
    if fault == "robot stops publishing":
        host.robot.send_signal(signal.SIGUSR1)
    elif fault == "router dies":
        host.router.send_signal(signal.SIGKILL)
    else:
        os.killpg(host.pgid, signal.SIGTERM)
    rc, t_exit = host.wait_daemon(20)
    log = host.text("daemon")
    figures = {"fault": fault, "rc": rc, "exit_after_fault_s": t_exit - t_fault}
    if fault == "router dies":
        host.robot.send_signal(signal.SIGTERM)  # its commands' log, though nothing reached it
    robot = host.stop_robot()
    t, cmd = host.command_log()
    t_detect = stamp(DETECTED, log) or t_fault  # SIGTERM: no fault line, the signal is the stop
    zero = ~cmd.any(axis=1)
    zeros = t[(t >= t_detect) & zero]
    figures.update(detected_after_fault_s=t_detect - t_fault,
                   first_zero_after_detection_s=float(zeros[0] - t_detect) if zeros.size else None,
                   last_command=cmd[-1].tolist())
    print("\nFIGURES", json.dumps(figures), "\n", log[-600:])
    if fault == "SIGTERM to the group":
        assert rc == 0, log[-3000:]
        assert host.router.wait(10) == 0
    else:
        assert rc == 5, log[-3000:]
        assert figures["exit_after_fault_s"] < 1.0, figures
    if fault != "router dies":  # a dead router carries nothing: the zeros go nowhere
        assert zeros.size, cmd[t >= t_detect][:3]
        assert zeros[0] - t_detect < 1.0 / RATE_HZ + 0.05, figures  # within a cycle (and a stall)
        assert not cmd[t > zeros[0]].any()  # nothing moves it after the first zero
        assert robot["last_command"] == [0.0] * 7
    if host.router.poll() is None:
        host.router.send_signal(signal.SIGTERM)
        assert host.router.wait(10) == 0
    host.assert_nothing_left()


@pytest.mark.alongside  # the process refuses its configuration and exits before any loop runs
@pytest.mark.parametrize("key,value,says", [
    ("router", "tcp/192.168.1.5:7447", "router: 'tcp/192.168.1.5:7447' is not on the loopback"),
    ("command_topic", "forward_velocity_controller/commands",
     "command_topic: 'forward_velocity_controller/commands' is not a fully qualified ROS topic name"),
    ("joint_states_topic", "/joint states", "joint_states_topic: '/joint states' is not a fully"),
])
def test_bad_config_is_a_clear_line_before_anything_moves(tmp_path, key, value, says):
    out = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                          "--set", f"driver.config.{key}={value}", "--set",
                          f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", "--set",
                          "telemetry.ros2.enabled=false", "--duration", "5"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in out.stderr.splitlines() if says in ln]
    print("\nLINE", out.returncode, lines)
    assert out.returncode in (2, 3) and len(lines) == 1, out.stderr[-2000:]


@pytest.mark.alongside  # the driver refuses to configure: the daemon exits before any loop runs
def test_a_joint_the_robot_never_lists_is_named_at_configure(tmp_path):
    """The robot's URDF calls the last joint W2_link: the daemon exits 3 (the driver did not
    configure) with one line naming W2 and the joints the robot lists."""
    robot = yaml.safe_load((ROOT / "config" / "robots" / "pa10.yaml").read_text())
    robot["joints"][6]["name"] = "W2_link"
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot))
    host = Ros2Host(tmp_path, robot_file=tmp_path / "robot.yaml")
    try:
        cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(host.config),
               "--set", "driver.config.configure_timeout_s=1.0", "--duration", "5"]
        out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"))
        lines = [ln for ln in out.stderr.splitlines() if "never list the arm joint(s) W2 " in ln]
        print("\nLINE", out.returncode, lines)
        assert out.returncode == 3 and len(lines) == 1, out.stderr[-2000:]
        assert "(they list: W2_link, W1, gripper_finger_joint, E2, E1, S3, S2, S1)" in lines[0]
    finally:
        host.close()
