"""A ROS 2 host for a daemon run on either backend, every part a process of its own in one
process group: rmw_zenoh (a loopback router on a free port, ``config/pa10_ros2.yaml``) or rclpy
(a ROS domain of the run's own, LOCALHOST, ``config/pa10_ros2_dds.yaml``); the stand-in robot
(``amsipd-ros2-robot``), then the daemon; the participants that do not belong on demand (a
forger of the joint states, a second commander). Discovery waits on the graph: the daemon's
READY=1 comes after its driver matched the robot."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from faultlib import shm_names, shm_orphans
from graphs import ros_domain
from helpers import ROOT
from helpers.daemon import NotifySocket
from helpers.net import free_port, wait_for

BIN = Path(sys.executable).parent
CONFIGS = {"zenoh": ROOT / "config" / "pa10_ros2.yaml", "rclpy": ROOT / "config" / "pa10_ros2_dds.yaml"}


def stage_has_backends() -> bool:
    """Whether this tree's telemetry.ros2 section takes ``backend`` (the daemon's rclpy stage)."""
    from amsipd.schema.daemon import Ros2Section

    return "backend" in Ros2Section.model_fields


class DaemonHost:
    def __init__(self, backend: str, tmp: Path, robot_file: Path | None = None):
        """``robot_file``: the stand-in's robot of other joints (each side's controller its own)."""
        self.backend, self.tmp = backend, tmp
        cfg = yaml.safe_load(CONFIGS[backend].read_text())
        if robot_file is not None:
            del cfg["driver"]["config"]["command_joints"]
        cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.env.pop("NOTIFY_SOCKET", None)
        self.env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
        self.daemon = self.robot = self.router = self.notify = None
        self.extra: list[subprocess.Popen] = []
        self.shm_before = shm_names()
        if backend == "zenoh":
            self.router_port = free_port()
            ep = f"tcp/127.0.0.1:{self.router_port}"
            cfg["driver"]["config"]["router"] = ep
            cfg["telemetry"]["ros2"]["router"] = ep
        else:
            self.domain = ros_domain()
            self.env["ROS_DOMAIN_ID"] = str(self.domain)
            if not stage_has_backends():  # the daemon's own rclpy topics are another branch's
                cfg["telemetry"]["ros2"] = {"enabled": False}
        self.cfg = cfg
        self.config = self._write("daemon.yaml", cfg)
        self.pgid = None
        try:
            if backend == "zenoh":
                self.router = self._start("router", [str(BIN / "amsipd-zenoh-router"), "--listen", ep])
                assert wait_for(lambda: "listening on" in self.text("router"), 20), self.text("router")
            self.commands = tmp / "commands.csv"
            self.robot = self._start("robot", [str(BIN / "amsipd-ros2-robot"), "--config",
                                               str(self.config), "--command-log", str(self.commands)]
                                     + (["--robot", str(robot_file)] if robot_file else []),
                                     stdout=subprocess.PIPE)
            assert wait_for(lambda: "joints +" in self.text("robot"), 30), self.text("robot")
        except BaseException:
            self.close()
            raise

    def _write(self, name: str, cfg: dict) -> Path:
        path = self.tmp / name
        path.write_text(yaml.safe_dump(cfg))
        return path

    def _start(self, name, cmd, **kw):
        f = open(self.tmp / f"{name}.log", "w")
        if kw.get("stdout") == "stderr":
            kw["stdout"] = f
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen(cmd, cwd=ROOT, env=self.env, stderr=f, text=True,
                             process_group=self.pgid or 0, **kw)
        if self.pgid is None:
            self.pgid = p.pid
        return p

    def text(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def start_daemon(self, duration_s: float, out: bool = True) -> float:
        """The daemon; the monotonic time of its READY=1."""
        self.notify = NotifySocket(self.tmp / "notify")
        self.env["NOTIFY_SOCKET"] = str(self.tmp / "notify")
        self.daemon = self._start("daemon", [sys.executable, "-m", "amsipd.cli", "run", "--config",
                                             str(self.config), "--duration", str(duration_s)]
                                  + (["--out", str(self.tmp / "out")] if out else []))
        assert wait_for(lambda: self.notify.lines("READY=1") or self.daemon.poll() is not None,
                        150), self.text("daemon")[-3000:]
        assert self.daemon.poll() is None, self.text("daemon")[-3000:]
        return self.notify.lines("READY=1")[0][0]

    def intruder(self, role: str) -> subprocess.Popen:
        """A node that does not belong (intruder.py: ``forger``, node /forger, the joint states
        0.05 rad off; ``commander``, node /rogue_commander), started now and waiting for
        :meth:`arm`: its interpreter's start is not timed."""
        where = (["--router-port", str(self.router_port)] if self.backend == "zenoh"
                 else ["--domain", str(self.domain)])
        p = self._start(role, [sys.executable, str(ROOT / "tests" / "ros2_driver" / "intruder.py"),
                               "--backend", self.backend, "--role", role, "--config",
                               str(self.config), *where], stdout="stderr", stdin=subprocess.PIPE)
        self.extra.append(p)
        assert wait_for(lambda: "ready" in self.text(role) or p.poll() is not None, 60), self.text(role)
        return p

    @staticmethod
    def arm(p: subprocess.Popen) -> None:
        p.stdin.write("go\n")
        p.stdin.flush()

    def wait_daemon(self, timeout_s: float) -> tuple[int, float]:
        rc = self.daemon.wait(timeout_s)
        return rc, time.monotonic()

    def stop_robot(self) -> dict:
        """SIGTERM to the stand-in; its JSON summary."""
        if self.robot.poll() is None:
            self.robot.send_signal(signal.SIGTERM)
        out, _ = self.robot.communicate(timeout=15)
        assert self.robot.returncode == 0, self.text("robot")
        return json.loads(out.strip().splitlines()[-1])

    def command_log(self) -> tuple[np.ndarray, np.ndarray]:
        rows = np.loadtxt(self.commands, delimiter=",", ndmin=2)
        return rows[:, 0], rows[:, 1:]

    def close(self) -> None:
        """Everything ended (SIGKILL to what is left: a kill -9 of the whole group)."""
        procs = [p for p in (self.daemon, self.robot, self.router, *self.extra) if p is not None]
        if self.pgid is not None:
            try:
                os.killpg(self.pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for p in procs:
            p.wait(10)
        if self.notify is not None:
            self.notify.close()

    def path_run(self, t_ready: float, t_exit: float) -> tuple[dict, dict, np.ndarray]:
        """After a clean exit with --out: (the figures of the path run, the robot's summary, the
        commands it took); the figures from the daemon's summary.json and the robot's log of
        the commands taken between READY and the exit."""
        summary = json.loads((self.tmp / "out" / "summary.json").read_text())
        robot = self.stop_robot()
        t, cmd = self.command_log()
        run = (t > t_ready) & (t < t_exit)
        return {"S_actual_min": summary["S_actual_min"],
                "path_error_max_mm": 1e3 * summary["path_error_max_m"],
                "tracking_error_max_mm": 1e3 * summary["tracking_error_max_m"],
                "command_rate_median_hz": 1.0 / float(np.median(np.diff(t[run]))),
                "command_rate_mean_hz": (run.sum() - 1) / (t[run][-1] - t[run][0]),
                "commands": int(run.sum()), "last_command": cmd[-1].tolist()}, robot, cmd

    def left_in_shm(self) -> set[str]:
        """What the run left in /dev/shm (no process of the group alive any more)."""
        assert wait_for(lambda: not group_alive(self.pgid), 5.0), f"left in group {self.pgid}"
        return shm_orphans() - self.shm_before


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False
