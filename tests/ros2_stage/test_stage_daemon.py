"""The daemon's ROS 2 stage against a running daemon (``amsipd run`` of planar4_sim ``--idle``),
on each backend: a real rclpy node (backend rclpy, Fast DDS on the loopback) or an rmw_zenoh
participant of the project's wire code (backend zenoh) sees ``joint_states`` at the frame rate
(33 Hz) with the robot's joint names, ``hand_pose`` and ``job_state`` at the same rate, and a ``nav_msgs/msg/Path`` it publishes is a job that
runs to its end; bad Paths (NaN, out of reach) are refused with the reason on ``job_state``.
Discovery waits on the graph; nothing is left in /dev/shm, a SIGKILL of the daemon included."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from faultlib import children_of, shm_names, shm_orphans

from helpers import ROOT
from helpers.daemon import NotifySocket
from helpers.net import free_port, wait_for
from peers import RclpyPeer, ZenohPeer, wait_matched

pytestmark = pytest.mark.integration  # every test here runs the daemon

ROBOT = "planar4-sim"
JOINTS = ("q1", "q2", "q3", "q4")  # config/robots/planar4.yaml
RATE_HZ, TOL_HZ, WINDOW_S = 33.0, 8.0, 4.0  # 33 Hz frames; wide: a loaded machine drops frames
S = 1_000_000_000
ID = (0.0, 0.0, 0.0, 1.0)


def need_rclpy() -> None:
    """Skip without rclpy; found, not imported (the stage's own import unlinks the tracing
    library's /dev/shm files, a plain import here would leave them)."""
    if importlib.util.find_spec("rclpy") is None:
        pytest.skip("rclpy not importable: install the extra ros2-rclpy (the ros-rclpy[fastrtps] "
                    "wheels) to run the rclpy backend's tests")


def _domain() -> int:
    return 1 + (os.getpid() * 7 + time.monotonic_ns() // 1000) % 200


def _tree(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        out.add(p)
        todo.extend(children_of(p))
    return out


def shm_held_by(pids: set[int]) -> set[str]:
    """/dev/shm entries that one of ``pids`` maps or holds open (the directory is the whole
    machine's: other users' rclpy processes come and go in it)."""
    held = set()
    for pid in pids:
        d = f"/proc/{pid}"
        try:
            with open(f"{d}/maps") as f:
                held.update(line.rsplit("/dev/shm/", 1)[1].strip() for line in f
                            if "/dev/shm/" in line and "(deleted)" not in line)
            for fd in os.listdir(f"{d}/fd"):
                link = os.readlink(f"{d}/fd/{fd}")
                if link.startswith("/dev/shm/") and "(deleted)" not in link:
                    held.add(link[len("/dev/shm/"):])
        except OSError:
            continue
    return held


class Daemon:
    """``amsipd run`` of planar4_sim, idle, with the ROS 2 stage on ``backend`` (own process
    group: a SIGKILL reaches its children too)."""

    def __init__(self, tmp, backend: str, config: str = "planar4_sim.yaml"):
        self.tmp, self.backend, self.port, self.domain = tmp, backend, free_port(), _domain()
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", ROS_DOMAIN_ID=str(self.domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                        NOTIFY_SOCKET=str(tmp / "notify"), WATCHDOG_USEC="1000000")
        self.notify = NotifySocket(tmp / "notify")
        cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config",
               str(ROOT / "config" / config), "--idle", "--out", str(tmp / "out"),
               "--set", f"telemetry.listen=[tcp/127.0.0.1:{self.port}]",
               "--set", "telemetry.ros2.enabled=true", "--set", f"telemetry.ros2.backend={backend}",
               "--set", "telemetry.ros2.domain_id=null", "--set", "telemetry.ros2.router=null",
               "--set", "jobs.approach_speed_m_s=0.1", "--set", "realtime.sched_fifo_priority=0"]
        self.log = open(tmp / "daemon.log", "w+")
        self.proc = subprocess.Popen(cmd, env=self.env, stdout=self.log, stderr=subprocess.STDOUT,
                                     text=True, cwd=ROOT, start_new_session=True)

    def text(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return (self.tmp / "daemon.log").read_text()

    def wait_ready(self) -> None:
        assert wait_for(lambda: self.notify.lines("READY=1") or self.proc.poll() is not None,
                        240), self.text()[-3000:]
        assert self.proc.poll() is None, self.text()[-3000:]

    def peer(self, robot: str = ROBOT):
        if self.backend == "rclpy":
            os.environ["ROS_DOMAIN_ID"] = str(self.domain)
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
            return RclpyPeer(robot)
        return ZenohPeer(f"tcp/127.0.0.1:{self.port}", robot, self.domain)

    def stop(self, sig=signal.SIGTERM) -> int:
        try:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, sig)
            try:
                return self.proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                return self.proc.wait(5)
        finally:
            self.notify.close()
            self.log.close()


BACKENDS = [pytest.param("zenoh", id="zenoh"), pytest.param("rclpy", id="rclpy")]


@pytest.fixture(scope="module", params=BACKENDS)
def run(request, tmp_path_factory):
    if request.param == "rclpy":
        need_rclpy()
    before = shm_names()
    d = Daemon(tmp_path_factory.mktemp(f"ros2-{request.param}"), request.param)
    peer = None
    try:
        d.wait_ready()
        peer = d.peer()
        assert wait_matched(peer), (peer.got.joints[-1:], d.text()[-2000:])
        d.t_matched = time.monotonic()
        yield d, peer
    finally:
        if peer is not None:
            peer.close()
        rc = d.stop()
        print(d.text()[-4000:])
    assert rc == 0, d.text()[-3000:]
    left = (shm_names() - before) & shm_orphans()
    assert not left, f"left in /dev/shm: {sorted(left)}"


def test_subscriber_sees_joint_states_at_the_frame_rate_with_the_robots_names(run):
    d, peer = run
    t0 = time.monotonic()
    time.sleep(WINDOW_S)  # a window of reception, not a wait for discovery (matched above)
    with peer.got.lock:
        got = [j for j in peer.got.joints if t0 <= j[0] < t0 + WINDOW_S]
        states = [s for t, s in peer.got.states if t0 <= t < t0 + WINDOW_S]
        poses = [t for t in peer.got.poses if t0 <= t < t0 + WINDOW_S]
    rate = len(got) / WINDOW_S
    print(f"\nFIGURES {d.backend}: joint_states {rate:.1f} Hz, job_state {len(states) / WINDOW_S:.1f} Hz, "
          f"hand_pose {len(poses) / WINDOW_S:.1f} Hz")
    assert abs(rate - RATE_HZ) <= TOL_HZ, rate
    assert {names for _, names, _ in got} == {JOINTS}
    assert all(p.shape == (4,) and np.all(np.isfinite(p)) for _, _, p in got)
    assert abs(len(states) / WINDOW_S - RATE_HZ) <= TOL_HZ
    assert abs(len(poses) / WINDOW_S - RATE_HZ) <= TOL_HZ
    assert all(s["state"] == "idle" for s in states), states[-1]


def _answer(peer, n_before: int, timeout_s: float = 20.0) -> dict:
    assert wait_for(lambda: len(peer.got.answers()) > n_before, timeout_s, step_s=0.02), \
        peer.got.states[-1:]
    return peer.got.answers()[n_before]


def test_a_path_is_a_job_that_runs_and_bad_ones_are_refused(run):
    d, peer = run
    now = time.time_ns()
    good = ([now, now + 3 * S], [[0.3, 0.8], [0.6, 0.8]], [ID, ID])  # 0.1 m/s under the workpiece
    nan = ([now, now + S], [[0.3, float("nan")], [0.6, 0.8]], [ID, ID])
    far = ([now, now + 2 * S], [[3.5, 1.2], [4.5, 1.2]], [ID, ID])  # beyond the arm's reach
    n = len(peer.got.answers())
    peer.publish_path(*nan)
    a = _answer(peer, n)
    assert a["accepted"] is False and "poses.0.pose.position" in a["errors"][0], a
    peer.publish_path(*far)
    a = _answer(peer, n + 1)
    assert a["accepted"] is False and any("reach" in e for e in a["errors"]), a
    peer.publish_path(*good)
    a = _answer(peer, n + 2)
    assert a["accepted"] is True, a
    job = a["id"]
    assert wait_for(lambda: any(s["id"] == job and s["state"] == "tracking"
                                for s in peer.got.jobs()), 30, step_s=0.05)
    assert wait_for(lambda: f"job {job} (ros2 path) done" in d.text(), 30, step_s=0.1), \
        d.text()[-3000:]
    assert wait_for(lambda: peer.got.jobs()[-1]["state"] == "idle", 5, step_s=0.05)
    seen = [s["state"] for s in peer.got.jobs() if s["id"] == job]
    marks = [v for k, v in enumerate(seen) if k == 0 or v != seen[k - 1]]
    assert marks[-3:] == ["approaching", "tracking", "done"], marks  # the end, once
    assert seen.count("done") == 1
    log = d.text()
    assert "a Path on /amsip/planar4_sim/path refused: /amsip/planar4_sim/path: poses.0" in log
    assert "refused: job: " in log  # the daemon's own check, with its reason


def test_a_killed_rclpy_daemon_leaves_nothing_in_dev_shm(tmp_path):
    """SIGKILL of the daemon's process group once its node has matched ours: Fast DDS's
    segments (fastdds_port*, sem.fastdds_port*) would stay; with the loopback profile there are
    none, and the tracing library's files the import made are gone already."""
    need_rclpy()
    before = shm_names()
    d = Daemon(tmp_path, "rclpy")
    peer = None
    try:
        d.wait_ready()
        peer = d.peer()
        assert wait_matched(peer), d.text()[-2000:]
        assert wait_for(lambda: len(peer.got.joints) > 10, 5), "no joint states"
        during = shm_held_by(_tree(d.proc.pid) | {os.getpid()})
        assert d.stop(signal.SIGKILL) == -signal.SIGKILL
    finally:
        if peer is not None:
            peer.close()
        if d.proc.poll() is None:
            d.stop(signal.SIGKILL)
    assert not during, f"in /dev/shm while it ran: {sorted(during)}"
    left = (shm_names() - before) & shm_orphans()  # what nobody holds: left behind
    assert not left, f"left in /dev/shm by a SIGKILL: {sorted(left)}"
