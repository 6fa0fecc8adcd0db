"""A Path's orientations reach the daemon's pose task (the Panda, panda_pose_sim, ``--idle``,
backend rclpy): a Path with the tool pointing down at the box (the quaternion [1, 0, 0, 0],
rpy 180 0 0) runs as a job to ``done``; the same place with the tool pointing away from the
base (rpy 0 -90 0) is refused by the daemon's pose check, and a Path whose quaternions are zero
is refused naming the pose's orientation: the orientations are not dropped on the way."""

from __future__ import annotations

import math
import time

import pytest

from helpers.net import wait_for
from peers import wait_matched
from test_stage_daemon import S, Daemon, _answer, need_rclpy

pytestmark = pytest.mark.integration  # the daemon runs

DOWN = (1.0, 0.0, 0.0, 0.0)  # rpy 180 0 0
AWAY = (0.0, -math.sqrt(0.5), 0.0, math.sqrt(0.5))  # rpy 0 -90 0


def test_a_paths_quaternions_reach_the_pose_task(tmp_path):
    need_rclpy()
    d = Daemon(tmp_path, "rclpy", config="panda_pose_sim.yaml")
    peer = None
    try:
        d.wait_ready()
        peer = d.peer(robot="panda-pose-sim")
        assert wait_matched(peer), d.text()[-2000:]
        now = time.time_ns()
        t = [now, now + 2 * S]
        peer.publish_path(t, [[0.85, -0.05, 0.3], [0.85, 0.05, 0.3]], [AWAY, AWAY])
        a = _answer(peer, 0, 60)
        assert a["accepted"] is False and any("cannot meet its pose task" in e
                                              for e in a["errors"]), a
        peer.publish_path(t, [[0.5, -0.25, 0.5], [0.5, -0.15, 0.5]], [(0, 0, 0, 0)] * 2)
        a = _answer(peer, 1)
        assert a["accepted"] is False and "poses.0.pose.orientation" in a["errors"][0], a
        peer.publish_path(t, [[0.5, -0.25, 0.5], [0.5, -0.15, 0.5]], [DOWN, DOWN])
        a = _answer(peer, 2, 60)
        assert a["accepted"] is True, a
        assert wait_for(lambda: any(s["id"] == a["id"] and s["state"] == "done"
                                    for s in peer.got.jobs()), 90, step_s=0.1), d.text()[-3000:]
    finally:
        if peer is not None:
            peer.close()
        rc = d.stop()
        print(d.text()[-5000:])
    assert rc == 0
