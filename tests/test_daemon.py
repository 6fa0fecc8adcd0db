"""The daemon end to end: telemetry rates seen by an independent Zenoh subscriber, the systemd
notify protocol on a real socket, SIGTERM/SIGHUP, and the failure rules (bad config, driver that
fails to configure or faults, optimizer exception): a clear log line, the arm stopped, exit != 0.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from amsipd.daemon import (EXIT_CONFIG, EXIT_DRIVER_FAULT, EXIT_DRIVER_START, EXIT_OPTIMIZER,
                           Daemon)
from amsipd.daemon_config import load_daemon_config
from amsipd.telemetry import NullTelemetry

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "planar4_sim.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class NotifySocket:
    """A systemd-style notify socket: collects the datagrams the daemon sends."""

    def __init__(self, path: Path):
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _loop(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            for line in data.decode().splitlines():
                self.messages.append((time.monotonic(), line))

    def lines(self, prefix: str) -> list[tuple[float, str]]:
        return [(t, m) for t, m in self.messages if m.startswith(prefix)]

    def close(self):
        self._stop.set()
        self._t.join(1)
        self.sock.close()


def subscriber(port: int):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)


def start_daemon(tmp_path: Path, port: int, *extra: str, env_extra=None):
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), WATCHDOG_USEC="1000000",
               PYTHONUNBUFFERED="1")
    env.update(env_extra or {})
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
           "--set", f"telemetry.listen=[tcp/127.0.0.1:{port}]", *extra]
    return subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)


def wait_for(pred, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.05)
    return False


def test_rates_notify_and_sigterm(tmp_path):
    """state, index and timing at 33 +- 1 Hz to an independent subscriber; READY=1 then
    WATCHDOG=1; SIGTERM: exit 0 within 1 s, the arm's last command zero velocity."""
    port = free_port()
    notify = NotifySocket(tmp_path / "notify")
    proc = start_daemon(tmp_path, port)
    counts = {"state": [], "index": [], "timing": []}
    last_state = {}
    session = None
    try:
        assert wait_for(lambda: notify.lines("READY=1"), 60), "no READY=1 within 60 s"
        session = subscriber(port)

        def on_sample(sample):
            topic = str(sample.key_expr).rsplit("/", 1)[-1]
            if topic in counts:
                counts[topic].append(time.monotonic())
            if topic == "state":
                last_state.update(json.loads(sample.payload.to_string()))

        sub = session.declare_subscriber("amsip/planar4-sim/**", on_sample)
        time.sleep(1.0)  # let the subscription settle
        for v in counts.values():
            v.clear()
        t0 = time.monotonic()
        time.sleep(5.0)
        t1 = time.monotonic()
        rates = {k: sum(t0 <= t < t1 for t in v) / (t1 - t0) for k, v in counts.items()}
        sub.undeclare()
        for topic, hz in rates.items():
            assert 32.0 <= hz <= 34.0, (topic, rates)
        assert last_state["schema"].startswith("amsipd.telemetry/")
        ready_t = notify.lines("READY=1")[0][0]
        pings = [t for t, _ in notify.lines("WATCHDOG=1") if t > ready_t]
        assert len(pings) >= 5  # every 0.5 s (half of WATCHDOG_USEC) while healthy
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5)
        elapsed = time.monotonic() - t_term
        err = proc.stderr.read()
        assert rc == 0, err
        assert elapsed < 1.0, (elapsed, err[-2000:])
        assert notify.lines("STOPPING=1")
        assert "zero velocity commanded, arm stopped" in err
    finally:
        if proc.poll() is None:
            proc.kill()
        if session is not None:
            session.close()
        notify.close()


def test_sighup_applies_live_fields_and_refuses_others(tmp_path):
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["optimizer"]["isolation"] = "thread"
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(cfg))
    notify = NotifySocket(tmp_path / "notify")
    port = free_port()
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"))
    proc = subprocess.Popen([sys.executable, "-m", "amsipd.cli", "run", "--config", str(path),
                             "--set", f"telemetry.listen=[tcp/127.0.0.1:{port}]"],
                            env=env, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert wait_for(lambda: notify.lines("READY=1"), 60)
        cfg["control"] = {"kv_per_s": 1.0}  # live
        cfg["loop"]["control_rate_hz"] = 50  # needs a restart
        path.write_text(yaml.safe_dump(cfg))
        proc.send_signal(signal.SIGHUP)
        assert wait_for(lambda: len(notify.lines("READY=1")) >= 2, 10)
        assert notify.lines("RELOADING=1") and notify.lines("MONOTONIC_USEC=")
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5)
        err = proc.stderr.read()
        assert rc == 0
        assert "reload: applied control" in err
        assert "loop.control_rate_hz cannot change while running" in err
    finally:
        if proc.poll() is None:
            proc.kill()
        notify.close()


def test_bad_config_file_and_bad_set(tmp_path):
    bad = tmp_path / "bad.yaml"
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["loop"]["control_rate_hz"] = -5
    bad.write_text(yaml.safe_dump(cfg))
    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(bad)],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == EXIT_CONFIG
    assert f"{bad}: loop.control_rate_hz:" in r.stderr and "(allowed:" in r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                        "--set", "optimizer.isolation=fiber"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert r.returncode == EXIT_CONFIG
    assert "--set optimizer.isolation=fiber" in r.stderr and "optimizer.isolation" in r.stderr
    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                        "--set", "telemetry.listen=[tcp/0.0.0.0:7447]"], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == EXIT_CONFIG and "loopback" in r.stderr


def in_process(*sets: str, duration_s: float = 3.0):
    sets = ["optimizer.isolation=thread", "realtime.sched_fifo_priority=0", *sets]
    cfg = load_daemon_config(CONFIG, list(sets))
    return Daemon(cfg, CONFIG, list(sets), duration_s=duration_s,
                  telemetry_factory=lambda c, e: NullTelemetry(), install_signals=False)


def test_driver_that_fails_to_configure(caplog):
    d = in_process("driver.config.fail_configure=true")
    assert d.run() == EXIT_DRIVER_START
    assert "did not start" in caplog.text
    assert d.driver.state.value in ("error", "finalized")


def test_driver_fault_while_active_stops_the_arm(caplog):
    d = in_process("driver.config.fault_after_s=1.0", duration_s=10.0)
    t0 = time.monotonic()
    assert d.run() == EXIT_DRIVER_FAULT
    assert time.monotonic() - t0 < 8.0
    assert "faulted" in caplog.text
    assert not d.driver.last_command.any()  # nothing left moving


@pytest.mark.parametrize("where", ["read", "write"])
def test_a_fault_raised_by_the_driver_call_stops_the_arm(where, caplog, monkeypatch):
    """A servo fault that a read() reports in its state or that a write() raises: either way
    the same clear line, exit 5, and the last command zero."""
    from drivers.pa10_sim.arm import SimArm
    from hal import DriverFault

    calls = {"n": 0}
    real = getattr(SimArm, f"_{where}")

    def failing(self, *a):
        calls["n"] += 1
        if calls["n"] > 50:
            raise DriverFault(self.name, f"synthetic servo fault in {where}()", "check the servo")
        return real(self, *a)

    monkeypatch.setattr(SimArm, f"_{where}", failing)
    d = in_process(duration_s=10.0)
    assert d.run() == EXIT_DRIVER_FAULT
    assert "driver pa10_sim faulted: " in caplog.text and f"synthetic servo fault in {where}()" in caplog.text
    assert not d.driver.last_command.any()


def test_optimizer_exception_stops_the_arm(caplog, monkeypatch):
    from amsipd import worker

    calls = {"n": 0}
    real = worker.Planner.step

    def flaky(self, t, q):
        calls["n"] += 1
        if calls["n"] > 40:
            raise RuntimeError("synthetic optimizer failure")
        return real(self, t, q)

    monkeypatch.setattr(worker.Planner, "step", flaky)
    d = in_process(duration_s=10.0)
    assert d.run() == EXIT_OPTIMIZER
    assert "optimizer failed: RuntimeError: synthetic optimizer failure" in caplog.text
    assert not d.driver.last_command.any()


def test_daemon_keeps_the_arm_out_of_the_object(tmp_path):
    """S of the actual arm stays > 0 over the paper's path in real time (here its first 12 s;
    `make run` covers the whole 50 s path)."""
    d = in_process(duration_s=12.0)
    d.out_dir = tmp_path
    assert d.run() == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["S_actual_min"] > 0 and summary["collisions"] == 0
    assert summary["tracking_error_max_m"] < 2e-3


WARM_UP_PROBE = """
import json, sys
from pathlib import Path
import numba
from amsipd import _control_kernel, _kernels
from amsipd.daemon import Daemon
from amsipd.daemon_config import load_daemon_config
from amsipd.telemetry import NullTelemetry

def loaded():
    return sorted(f"{m.__name__}.{k}" for m in (_kernels, _control_kernel)
                  for k, v in vars(m).items()
                  if isinstance(v, numba.core.registry.CPUDispatcher) and v.signatures)

seen = {}
real = Daemon._warm_up
def warm_up(self):
    real(self)
    seen["after_warm_up"] = loaded()
Daemon._warm_up = warm_up
sets = ["optimizer.isolation=process", "realtime.sched_fifo_priority=0", "loop.control_rate_hz=100"]
cfg = load_daemon_config(Path(sys.argv[1]), sets)
d = Daemon(cfg, Path(sys.argv[1]), sets, duration_s=1.5, install_signals=False,
           telemetry_factory=lambda c, e: NullTelemetry())
code = d.run()
seen["end"] = loaded()
seen["code"] = code
seen["frames"] = d.frame_stats.n
print(json.dumps(seen))
"""


def test_no_kernel_is_first_called_while_the_loops_run():
    """A kernel's first call loads it from numba's cache or compiles it, holding the GIL for up
    to seconds: all of them must happen in the warm-up, none in a timed cycle. A fresh
    interpreter, so that no earlier test has loaded them already."""
    out = subprocess.run([sys.executable, "-c", WARM_UP_PROBE, str(CONFIG)], capture_output=True,
                         text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["code"] == 0 and seen["frames"] > 20, seen
    # the loops' kernels were loaded by the warm-up (the check sees them) ...
    assert {"amsipd._control_kernel.control_step", "amsipd._kernels.fk_batch",
            "amsipd._kernels.index_batch", "amsipd._kernels.polyline_points"} <= set(seen["after_warm_up"])
    # ... and none was first called afterwards
    assert sorted(set(seen["end"]) - set(seen["after_warm_up"])) == []


def test_notify_never_blocks_when_nobody_reads(tmp_path):
    """A notify socket that nobody reads fills after a few datagrams; WATCHDOG=1 comes from the
    control thread, so a send must drop the datagram rather than block."""
    from amsipd.sdnotify import Notifier

    path = tmp_path / "deaf"
    deaf = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    deaf.bind(str(path))  # bound, never read
    n = Notifier({"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "1000000"})
    done = threading.Event()

    def ping_a_lot():
        for _ in range(200):  # far more than the queue holds
            n.watchdog()
        done.set()

    threading.Thread(target=ping_a_lot, daemon=True).start()
    try:
        assert done.wait(10.0), "Notifier.watchdog() blocked on a full notify socket"
        deaf.settimeout(1.0)
        assert deaf.recv(64) == b"WATCHDOG=1"  # the ones that fit were delivered
    finally:
        n.close()
        deaf.close()
