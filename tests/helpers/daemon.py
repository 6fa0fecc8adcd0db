"""The daemon as the tests run it: ``amsipd run`` of the shipped simulation in a process of its
own (:func:`start_daemon`, or :class:`Daemon` in its own process group as systemd runs it),
in-process (:func:`in_process`), a systemd-style notify socket (:class:`NotifySocket`), and the
simulated driver's command log read back (:func:`read_command_log`,
:func:`assert_stopped_in_one_cycle`: every "nothing left moving" check)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from faultlib import alive, children_of, shm_names, shm_orphans

from amsipd.runtime.service import Service
from amsipd.runtime.telemetry import NullTelemetry
from amsipd.schema.daemon import load_daemon_config

from . import CONFIG, ROOT
from .net import free_port, wait_for

STALL_S = 0.1  # a virtual machine's CPUs can stall by themselves for tens of ms (bench/probe.py)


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


def start_daemon(tmp_path: Path, port: int, *extra: str, config: Path = CONFIG, env_extra=None):
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), WATCHDOG_USEC="1000000",
               PYTHONUNBUFFERED="1")
    env.update(env_extra or {})
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(config),
           "--set", f"telemetry.listen=[tcp/127.0.0.1:{port}]",
           "--set", f"driver.config.command_log={tmp_path / 'commands.csv'}", *extra]
    return subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)


def read_command_log(path: Path) -> list[tuple[float, str, float]]:
    rows = []
    for line in path.read_text().splitlines():
        t, kind, vmax = line.split(",")
        rows.append((float(t), kind, float(vmax)))
    return rows


def writes_between(commands, t0_s: float, t1_s: float) -> list:
    """The commands that moved the arm ("write") at t0_s <= t < t1_s (monotonic s)."""
    return [c for c in commands if t0_s <= c[0] < t1_s and c[1] == "write"]


def assert_stopped_in_one_cycle(commands, t_detect: float, rate_hz: float, log: str = "") -> None:
    """The first explicit zero command after ``t_detect`` was the control thread's next command
    (at most the one cycle in flight wrote after the detection), from the control thread (not
    the main thread's fallback, ``log`` tells), and nothing moved the arm after it. Counted in
    cycles, not milliseconds: a stall of the machine delays the cycle and the stop alike; the
    time bound is one cycle plus the machine's stall (bench/bench_faults.py measures the delay)."""
    assert "did not stop the arm" not in log, "the control thread did not stop the arm itself"
    stops = [t for t, kind, *_ in commands if kind == "stop" and t >= t_detect]
    assert stops, f"no zero command after the fault at {t_detect:.4f}: {commands[-5:]}"
    between = writes_between(commands, t_detect, stops[0])
    assert len(between) <= 1, f"{len(between)} commands between the fault and the zero command"
    delay = stops[0] - t_detect
    assert delay <= 1.0 / rate_hz + STALL_S, f"zero command {1e3 * delay:.1f} ms after the fault"
    later = [c for c in commands if c[0] > stops[0] and c[1] == "write"]
    assert not later, f"{len(later)} commands after the zero command"


def in_process(*sets: str, duration_s: float = 3.0, isolation: str = "thread",
               keep_records: bool = False) -> Service:
    # the control loop as a thread: these tests read the simulated driver's record in-process
    # (tests/daemon/test_control_process.py runs the process)
    sets = [f"optimizer.isolation={isolation}", "realtime.sched_fifo_priority=0",
            "loop.control_isolation=thread", *sets]
    cfg = load_daemon_config(CONFIG, list(sets))
    return Service(cfg, CONFIG, list(sets), duration_s=duration_s, keep_records=keep_records,
                   telemetry_factory=lambda c, e: NullTelemetry(), install_signals=False)


class Daemon:
    """The daemon in its own process group (as systemd runs it), optimizer in a child process."""

    def __init__(self, tmp_path: Path, *sets: str, env=None):
        self.tmp = tmp_path
        self.notify = NotifySocket(tmp_path / "notify")
        self.log = tmp_path / "commands.csv"
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), PYTHONUNBUFFERED="1",
                   **(env or {}))
        cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
               "--set", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]",
               "--set", f"driver.config.command_log={self.log}", *sum((["--set", s] for s in sets), [])]
        self.shm_before = shm_names()  # everything there before, ours or not
        self.proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     text=True, cwd=ROOT, start_new_session=True)
        assert wait_for(lambda: self.notify.lines("READY=1") or self.proc.poll() is not None, 90)
        assert self.proc.poll() is None, self.proc.stderr.read()[-3000:]
        self.children = children_of(self.proc.pid)

    def wait(self, timeout_s: float = 5.0) -> tuple[int, float, str]:
        t0 = time.monotonic()
        rc = self.proc.wait(timeout_s)
        return rc, time.monotonic() - t0, self.proc.stderr.read()

    def assert_nothing_left(self) -> None:
        assert wait_for(lambda: not any(alive(p) for p in self.children), 2.0), \
            f"left running: {[p for p in self.children if alive(p)]}"
        left = shm_orphans() - self.shm_before  # new since the start, and nobody uses them
        assert not left, f"left in /dev/shm: {left}"

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        self.notify.close()
