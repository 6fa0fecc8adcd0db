"""Command latency of the ros2_control driver on each backend: from the driver's write() (the
daemon's command, in this process) to the stand-in robot's receipt of it (``amsipd-ros2-robot``
in a process of its own; its --command-log has the monotonic time of every command it took), on
the loopback: rmw_zenoh through a loopback router (``amsipd-zenoh-router``, its own process) and
real rclpy (Fast DDS, the driver's profile: UDPv4 on 127.0.0.1, LOCALHOST, a ROS domain of the
run's own). Also what read() + write() cost the control cycle (wall time per cycle, the
executor and Zenoh's threads running beside it).

    python bench/bench_ros2_latency.py [--seconds 30] [--backends zenoh,rclpy] [--json]
                                       [--report FILE.json]

The driver commands at 100 Hz on absolute deadlines, each command's first joint carrying its
sequence number (1e-6 rad/s steps, within the PA10's limits) so that the robot's log names the
command it took. Both clocks are CLOCK_MONOTONIC of this machine. Needs rclpy for the rclpy
backend (the ros2-rclpy extra); other processes on the machine move the figures: compare runs
made back to back.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402

from drivers.ros2_control import Ros2ControlDriver  # noqa: E402
from drivers.ros2_control.robot import _robot_file  # noqa: E402
from hal import ArmInfo  # noqa: E402

BIN = Path(sys.executable).parent
RATE_HZ = 100.0
WARMUP_S = 2.0
STEP = 1e-6  # rad/s per sequence number on the first joint


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_line(path: Path, text: str, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if text in path.read_text():
            return
        time.sleep(0.05)
    raise SystemExit(f"{path.name}: no {text!r} within {timeout_s} s: {path.read_text()[-800:]}")


def percentiles(ms: np.ndarray) -> dict:
    return {"n": int(ms.size), "p50_ms": float(np.percentile(ms, 50)),
            "p90_ms": float(np.percentile(ms, 90)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max())}


def trial(backend: str, seconds: float, tmp: Path) -> dict:
    names, lower, upper = _robot_file(ROOT / "config" / "robots" / "pa10.yaml")
    arm = ArmInfo("pa10", tuple(names), lower, upper, np.full(7, 1.0))
    env = dict(os.environ, PYTHONUNBUFFERED="1", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    dcfg: dict = {"backend": backend, "sim": {"initial_q_rad": [0.0] * 7, "time_constant_s": 0.01}}
    procs = []
    if backend == "zenoh":
        ep = f"tcp/127.0.0.1:{free_port()}"
        dcfg["router"] = ep
        dcfg["domain_id"] = 0
        log = open(tmp / "router.log", "w")
        procs.append(subprocess.Popen([str(BIN / "amsipd-zenoh-router"), "--listen", ep], env=env,
                                      stderr=log, stdin=subprocess.DEVNULL))
        wait_line(tmp / "router.log", "listening on", 20)
    else:
        domain = 201 + os.getpid() % 30
        env["ROS_DOMAIN_ID"] = str(domain)
        dcfg["domain_id"] = domain
        dcfg["discovery_range"] = "LOCALHOST"
    config = tmp / f"{backend}.yaml"
    config.write_text(yaml.safe_dump({"driver": {"name": "ros2_control", "config": dcfg}}))
    commands = tmp / f"{backend}_commands.csv"
    log = open(tmp / "robot.log", "w")
    robot = subprocess.Popen([str(BIN / "amsipd-ros2-robot"), "--config", str(config),
                              "--command-log", str(commands), "--drain-s", "0.3"],
                             env=env, stderr=log, stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    procs.append(robot)
    try:
        wait_line(tmp / "robot.log", "joints +", 30)
        if backend == "rclpy":
            os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
        d = Ros2ControlDriver(arm, {k: v for k, v in dcfg.items() if k != "sim"})
        d.configure()
        d.activate()
        n = int((seconds + WARMUP_S) * RATE_HZ)
        sent = np.zeros(n)
        cost = np.zeros(n)
        cmd = np.zeros(7)
        t_next = time.monotonic()
        for i in range(n):
            t_next += 1.0 / RATE_HZ
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            t0 = time.monotonic()
            d.read()
            cmd[0] = (i + 1) * STEP
            sent[i] = time.monotonic()
            d.write(cmd)
            cost[i] = time.monotonic() - t0
        d.shutdown()
    finally:
        robot.send_signal(signal.SIGTERM)
        robot.wait(20)
        for p in procs[:-1]:
            p.send_signal(signal.SIGTERM)
            p.wait(20)
    rows = np.loadtxt(commands, delimiter=",", ndmin=2)
    seq = np.rint(rows[:, 1] / STEP).astype(int) - 1
    ok = (seq >= int(WARMUP_S * RATE_HZ)) & (seq < n)
    lat_ms = 1e3 * (rows[ok, 0] - sent[seq[ok]])
    counted = n - int(WARMUP_S * RATE_HZ)
    return {"backend": backend, "commands_sent": counted, "commands_received": int(ok.sum()),
            "lost": counted - int(np.unique(seq[ok]).size),
            "latency": percentiles(lat_ms),
            "driver_read_write": percentiles(1e3 * cost[int(WARMUP_S * RATE_HZ):])}


def table(results: list[dict]) -> str:
    lines = ["| backend | commands | lost | latency p50 / p90 / p99 / max (ms) | read()+write() p50 / p99 / max (ms) |",
             "| --- | --- | --- | --- | --- |"]
    for r in results:
        la, c = r["latency"], r["driver_read_write"]
        lines.append(f"| {r['backend']} | {r['commands_received']} / {r['commands_sent']} | {r['lost']} | "
                     f"{la['p50_ms']:.2f} / {la['p90_ms']:.2f} / {la['p99_ms']:.2f} / {la['max_ms']:.2f} | "
                     f"{c['p50_ms']:.3f} / {c['p99_ms']:.3f} / {c['max_ms']:.3f} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--backends", default="zenoh,rclpy")
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    reportlib.add_argument(ap)
    args = ap.parse_args()
    rec = reportlib.start()
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_ros2_latency_") as tmp:
        for b in args.backends.split(","):
            results.append(trial(b.strip(), args.seconds, Path(tmp)))
    report = rec.finish({"rate_hz": RATE_HZ, "seconds": args.seconds, "results": results})
    if args.json:
        print(reportlib.dumps(report))
    else:
        print(table(results))
        print(reportlib.dumps(report))
    reportlib.write(report, args.report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
