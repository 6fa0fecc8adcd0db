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

import numpy as np
import pytest
import yaml

from faultlib import DETECTED, shm_names, shm_orphans, stamp
from helpers import ROOT
from helpers.daemon import NotifySocket
from helpers.net import free_port, wait_for

pytest.importorskip("xxhash", reason="xxhash (extra ros2) not installed")
pytestmark = pytest.mark.integration

CONFIG = ROOT / "config" / "pa10_ros2.yaml"
BIN = Path(sys.executable).parent
RATE_HZ = 100.0


class Ros2Host:
    """The router and the stand-in robot (what a ROS 2 host runs), then the daemon, all in the
    router's process group; the config is config/pa10_ros2.yaml on free ports."""

    def __init__(self, tmp: Path, robot_file: Path | None = None):
        self.tmp = tmp
        self.router_port = free_port()
        ep = f"tcp/127.0.0.1:{self.router_port}"
        cfg = yaml.safe_load(CONFIG.read_text())
        cfg["driver"]["config"]["router"] = ep
        cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
        cfg["telemetry"]["ros2"]["router"] = ep
        if robot_file is not None:  # a robot of other joints: each side's controller its own
            del cfg["driver"]["config"]["command_joints"]
        self.config = tmp / "pa10_ros2.yaml"
        self.config.write_text(yaml.safe_dump(cfg))
        self.shm_before = shm_names()
        self.env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.env.pop("NOTIFY_SOCKET", None)
        self.daemon = self.robot = self.notify = None
        # a process group of its own in this session (the others join it: setpgid)
        self.router = self._start("router", [str(BIN / "amsipd-zenoh-router"), "--listen", ep],
                                  process_group=0)
        self.pgid = self.router.pid
        try:
            assert wait_for(lambda: "listening on" in self.text("router"), 20), self.text("router")
            self.commands = tmp / "commands.csv"
            self.robot = self._start("robot", [str(BIN / "amsipd-ros2-robot"), "--config",
                                               str(self.config), "--command-log", str(self.commands)]
                                     + (["--robot", str(robot_file)] if robot_file else []),
                                     process_group=self.pgid, stdout=subprocess.PIPE)
            assert wait_for(lambda: "joints +" in self.text("robot"), 20), self.text("robot")
        except BaseException:
            self.close()
            raise

    def _start(self, name, cmd, **kw):
        f = open(self.tmp / f"{name}.log", "w")
        return subprocess.Popen(cmd, cwd=ROOT, env=self.env, stderr=f, text=True,
                                stdin=subprocess.DEVNULL, **kw)

    def text(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def start_daemon(self, duration_s: float, out: bool = True) -> float:
        """The daemon (with ``--out``: its report, figures included, written before it exits);
        the monotonic time of its READY=1."""
        self.notify = NotifySocket(self.tmp / "notify")
        self.env["NOTIFY_SOCKET"] = str(self.tmp / "notify")
        self.daemon = self._start("daemon", [sys.executable, "-m", "amsipd.cli", "run", "--config",
                                             str(self.config), "--duration", str(duration_s)]
                                  + (["--out", str(self.tmp / "out")] if out else []),
                                  process_group=self.pgid)
        assert wait_for(lambda: self.notify.lines("READY=1") or self.daemon.poll() is not None,
                        150), self.text("daemon")[-3000:]
        assert self.daemon.poll() is None, self.text("daemon")[-3000:]
        return self.notify.lines("READY=1")[0][0]

    def wait_daemon(self, timeout_s: float) -> tuple[int, float]:
        rc = self.daemon.wait(timeout_s)
        return rc, time.monotonic()

    def stop_robot(self) -> dict:
        """SIGTERM to the stand-in; its JSON summary."""
        if self.robot.poll() is None:
            self.robot.send_signal(signal.SIGTERM)
        out, _ = self.robot.communicate(timeout=10)
        assert self.robot.returncode == 0, self.text("robot")
        return json.loads(out.strip().splitlines()[-1])

    def command_log(self) -> tuple[np.ndarray, np.ndarray]:
        rows = np.loadtxt(self.commands, delimiter=",", ndmin=2)
        return rows[:, 0], rows[:, 1:]

    def close(self) -> None:
        """Everything ended (SIGKILL to what is left), then nothing may be left."""
        procs = [p for p in (self.daemon, self.robot, self.router) if p is not None]
        try:
            os.killpg(self.pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        for p in procs:
            p.wait(10)
        if self.notify is not None:
            self.notify.close()

    def assert_nothing_left(self) -> None:
        assert wait_for(lambda: not _group_alive(self.pgid), 5.0), f"left in group {self.pgid}"
        left = shm_orphans() - self.shm_before
        assert not left, f"left in /dev/shm: {left}"


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


@pytest.fixture
def host(tmp_path):
    h = Ros2Host(tmp_path)
    try:
        yield h
    finally:
        h.close()


def median_rate(t: np.ndarray) -> float:
    return 1.0 / float(np.median(np.diff(t)))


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
    summary = json.loads((host.tmp / "out" / "summary.json").read_text())
    robot = host.stop_robot()
    t, cmd = host.command_log()
    run = (t > t_ready) & (t < t_exit)
    figures = {"S_actual_min": summary["S_actual_min"],
               "path_error_max_mm": 1e3 * summary["path_error_max_m"],
               "tracking_error_max_mm": 1e3 * summary["tracking_error_max_m"],
               "command_rate_median_hz": median_rate(t[run]),
               "command_rate_mean_hz": (run.sum() - 1) / (t[run][-1] - t[run][0]),
               "commands": int(run.sum()), "last_command": cmd[-1].tolist(),
               "participant": {k: (v["n"], round(v["per_s"], 1), round(v["rate_hz"], 1))
                               for k, v in rep["received"].items()},
               "topics": rep["topics"]}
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
