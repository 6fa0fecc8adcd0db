"""Issue 20, item 1: an rmw_zenoh participant that the project did not write (zenoh-ros2-sdk, with
rmw_zenoh's session defaults; participant.py) sees the daemon's ROS 2 stage through a router:
it lists the topics with their types (its own RIHS01 hashes, from the interface wheels' .msg
files, match ours: it subscribes by them) and receives both at the rate they are published,
decoded by its own CDR codec. The daemon itself is in test_daemon_ros2.py."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from helpers.net import free_port

pytest.importorskip("zenoh_ros2_sdk", reason="zenoh-ros2-sdk (extra test) not installed")
pytestmark = pytest.mark.integration  # the participant runs in a process of its own
pytest.importorskip("xxhash", reason="xxhash (extra ros2) not installed")

PARTICIPANT = Path(__file__).with_name("participant.py")
JS, HP = "/amsip/pa10_ros2/joint_states", "/amsip/pa10_ros2/hand_pose"


def run_participant(router_port: int, topics: dict[str, str], seconds: float = 2.0,
                    domain: int = 0, wait_topics: float = 10.0) -> dict:
    """participant.py in its own process; its JSON report."""
    cmd = [sys.executable, str(PARTICIPANT), "--router-port", str(router_port), "--listen-port",
           str(free_port()), "--domain", str(domain), "--seconds", str(seconds),
           "--wait-topics", str(wait_topics)]
    for t, ty in topics.items():
        cmd += ["--topic", f"{t}={ty}"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_participant_lists_and_receives_the_ros2_stage():
    import zenoh

    from amsipd.ros2.publisher import Ros2Publisher
    from drivers.ros2_control.router import router_config

    port = free_port()
    router = zenoh.open(router_config(f"tcp/127.0.0.1:{port}"))
    pub = Ros2Publisher(None, "pa10-ros2", ["S1", "S2"], domain_id=3,
                        router=f"tcp/127.0.0.1:{port}")
    stop = threading.Event()

    def frames():  # the frame loop's rate
        while not stop.wait(1 / 33):
            pub.publish(np.array([0.25, -0.5]), np.array([0.1, 0.0]), [0.5, 0.1, 0.3])
    t = threading.Thread(target=frames)
    t.start()
    try:
        rep = run_participant(port, {JS: "sensor_msgs/msg/JointState",
                                     HP: "geometry_msgs/msg/PoseStamped"}, domain=3)
    finally:
        stop.set()
        t.join()
        pub.close()
        router.close()
    assert rep["topics"] == {JS: ["sensor_msgs/msg/JointState"],
                             HP: ["geometry_msgs/msg/PoseStamped"],
                             "/amsip/pa10_ros2/job_state": ["std_msgs/msg/String"]}
    js, hp = rep["received"][JS], rep["received"][HP]
    assert js["last"]["name"] == ["S1", "S2"] and js["last"]["position"] == [0.25, -0.5]
    assert hp["last"]["position_xyz"] == [0.5, 0.1, 0.3]
    for r in (js, hp):  # 33 Hz published; a machine stall costs a few frames, not half
        assert r["per_s"] > 25 and 25 < r["rate_hz"] < 45, rep
