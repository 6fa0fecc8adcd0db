"""``amsipd run`` with the ros2_control driver on each backend, the stand-in robot and the nodes
that do not belong in processes of their own (hosts.py): the PA10 path over real rclpy
(config/pa10_ros2_dds.yaml: S of the actual arm > 0, the hand within 2 mm, commands at 100 Hz,
the last one zero), the stand-in going silent or killed (exit 5 within 1 s, zeros sent), the
two hostile publishers on each backend (exit 5, the line naming the node, no forged state used),
and nothing left in /dev/shm after any of them, the group's kill -9 included."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest

from faultlib import DETECTED, stamp
from graphs import BACKENDS, needs_rclpy
from helpers.net import wait_for
from hosts import DaemonHost

pytest.importorskip("xxhash", reason="xxhash (extra ros2) not installed")
pytestmark = pytest.mark.integration

RATE_HZ = 100.0


@pytest.fixture
def make_host(tmp_path):
    made = []

    def make(backend):
        h = DaemonHost(backend, tmp_path)
        made.append(h)
        return h
    yield make
    for h in made:
        h.close()
        left = h.left_in_shm()
        assert not left, f"left in /dev/shm: {left}"


@needs_rclpy
@pytest.mark.parametrize("duration_s", [
    pytest.param(8.0, id="first 8 s"),
    pytest.param(22.0, id="whole path", marks=pytest.mark.slow),
])
def test_the_pa10_path_over_rclpy(make_host, duration_s):
    host = make_host("rclpy")
    t_ready = host.start_daemon(duration_s=duration_s)
    rc, t_exit = host.wait_daemon(90)
    log = host.text("daemon")
    assert rc == 0, log[-3000:]
    figures, robot, cmd = host.path_run(t_ready, t_exit)
    figures["timing"] = [ln.split("stopped: ", 1)[1] for ln in log.splitlines() if "stopped: " in ln]
    print("\nFIGURES", json.dumps(figures))
    assert figures["S_actual_min"] > 0
    assert figures["path_error_max_mm"] < 2.0
    assert abs(figures["command_rate_median_hz"] - RATE_HZ) < 0.05 * RATE_HZ
    assert not cmd[-1].any() and robot["last_command"] == [0.0] * 7


@needs_rclpy
@pytest.mark.parametrize("fault", ["robot stops publishing", "robot killed -9"])
def test_the_robot_gone_over_rclpy(make_host, fault):
    host = make_host("rclpy")
    host.start_daemon(duration_s=60, out=False)
    time.sleep(2.0)  # past READY, the arm moving
    t_fault = time.monotonic()
    host.robot.send_signal(signal.SIGUSR1 if fault == "robot stops publishing" else signal.SIGKILL)
    rc, t_exit = host.wait_daemon(20)
    log = host.text("daemon")
    figures = {"fault": fault, "rc": rc, "exit_after_fault_s": t_exit - t_fault}
    print("\nFIGURES", json.dumps(figures), "\n", log[-600:])
    assert rc == 5, log[-3000:]
    assert figures["exit_after_fault_s"] < 1.0, figures
    if fault == "robot stops publishing":
        robot = host.stop_robot()
        t, cmd = host.command_log()
        t_detect = stamp(DETECTED, log) or t_fault
        zeros = t[(t >= t_detect) & ~cmd.any(axis=1)]
        assert zeros.size and zeros[0] - t_detect < 1.0 / RATE_HZ + 0.05, (t_detect, zeros[:3])
        assert not cmd[t > zeros[0]].any() and robot["last_command"] == [0.0] * 7


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("intruder", ["a second joint-state publisher", "a second commander"])
def test_a_participant_that_does_not_belong_stops_the_daemon(make_host, backend, intruder):
    host = make_host(backend)
    role = "forger" if "joint-state" in intruder else "commander"
    node = host.intruder(role)  # started, not yet publishing
    says = ("a second publisher of /joint_states: node /forger" if role == "forger" else
            "another publisher of /forward_velocity_controller/commands: node /rogue_commander")
    host.start_daemon(duration_s=60)
    time.sleep(2.0)  # past READY, the arm moving
    host.arm(node)
    wait_for(lambda: "publishing" in host.text(role) or host.daemon.poll() is not None, 30, step_s=0.005)
    t_appeared = time.monotonic()  # its publisher exists (it printed so), to 5 ms
    rc, t_exit = host.wait_daemon(30)
    log = host.text("daemon")
    lines = [ln for ln in log.splitlines() if says in ln]
    summary_file = host.tmp / "out" / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    figures = {"backend": backend, "intruder": intruder, "rc": rc,
               "fault_after_its_publisher_s": (stamp(DETECTED, log) or np.nan) - t_appeared,
               "exit_after_its_publisher_s": t_exit - t_appeared,
               "S_actual_min": summary.get("S_actual_min"),
               "path_error_max_mm": 1e3 * summary["path_error_max_m"] if summary else None,
               "line": lines[:1]}
    print("\nFIGURES", json.dumps(figures))
    assert rc == 5, log[-3000:]
    assert lines, log[-3000:]
    # no forged state used: the arm as in a clean run up to the stop
    assert summary and summary["S_actual_min"] > 0 and figures["path_error_max_mm"] < 2.0, figures
    t, cmd = host.command_log() if host.stop_robot() else (None, None)
    if role == "forger":
        assert not cmd[-1].any()  # the daemon's zeros were the last the robot took
