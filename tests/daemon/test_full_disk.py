"""A full disk under a run's outputs. Each output that stops (the run's MCAP
file, the report's log.csv, the simulated arm's command_log, ``amsipd record``'s JSON lines and
MCAP files) says so in one line when its first write fails and writes no more; the arm and the
loops go on; the run ends at its --duration or its stop and then exits 1 (docs/daemon.md, "Exit codes").

The disk is an injected writer (:class:`FullDisk`: ENOSPC once N bytes are written, a short
write first, as a real file system does); one test mounts a real 512 kB tmpfs and skips where
mounting is not permitted.
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import logging
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from amsipd.cli import main
from helpers import ROOT
from helpers.net import free_port
from helpers.viewer import frame_message, stop_viewer, viewer
from helpers.clock import FakeClock

CONFIG = ROOT / "config" / "planar4_sim.yaml"
ENOSPC_TEXT = "No space left on device"
REAL_OPEN = builtins.open


class FullDisk(io.RawIOBase):
    """A file that takes ``limit`` bytes (the last write that crosses it is short) and then
    raises OSError(ENOSPC) on every write, counting the writes tried after the first failure."""

    def __init__(self, path: str, limit: int):
        super().__init__()
        self.path, self.limit = str(path), limit
        self.fh = REAL_OPEN(path, "wb", buffering=0)  # the real one: what fitted is there
        self.written = 0
        self.failed_at: float | None = None
        self.tries_after = 0

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self.fh.tell()

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.fh.seek(offset, whence)

    def write(self, b) -> int:
        room = self.limit - self.written
        if room <= 0:
            if self.failed_at is None:
                self.failed_at = time.monotonic()
            else:
                self.tries_after += 1
            raise OSError(errno.ENOSPC, ENOSPC_TEXT, self.path)
        data = bytes(b)[:room]
        self.fh.write(data)
        self.written += len(data)
        return len(data)

    def close(self) -> None:
        if not self.closed:
            self.fh.close()
        super().close()


class Disks:
    """``builtins.open`` for the test: the files named in ``limits`` open on a FullDisk, every
    other file as usual."""

    def __init__(self, **limits: int):
        self.limits = {k.replace("_", "."): v for k, v in limits.items()}
        self.disks: dict[str, FullDisk] = {}
        self.real = REAL_OPEN

    def open(self, file, mode="r", buffering=-1, encoding=None, errors=None, newline=None,
             closefd=True, opener=None):
        name = os.path.basename(os.fspath(file)) if isinstance(file, (str, os.PathLike)) else None
        if name in self.limits and ("w" in mode or "a" in mode):
            disk = self.disks[name] = FullDisk(file, self.limits[name])
            raw = io.BufferedWriter(disk, buffer_size=8192 if buffering in (-1, 0, 1) else buffering)
            if "b" in mode:
                return raw
            return io.TextIOWrapper(raw, encoding=encoding or "utf-8", errors=errors,
                                    newline=newline, line_buffering=buffering == 1)
        return self.real(file, mode, buffering, encoding, errors, newline, closefd, opener)


@pytest.fixture
def signals():
    """The in-process ``amsipd run`` installs its signal handlers: put the test's back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def lines_about(caplog, name: str) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if name in r.getMessage() and r.levelno >= logging.WARNING]


# --------------------------------------------------------------------------- command_log


def test_a_full_command_log_is_one_line_and_the_arm_goes_on(planar, tmp_path, monkeypatch, caplog):
    """The simulated arm's command_log runs out of disk: one line naming the file, the log
    stops (no write tried again), the commands and the stop still reach the arm."""
    from drivers.pa10_sim import SimArm
    from hal import Lifecycle

    disks = Disks(commands_csv=600)
    monkeypatch.setattr(builtins, "open", disks.open)
    clock = FakeClock()
    d = SimArm(planar.arm, {"command_log": str(tmp_path / "commands.csv")}, clock=clock)
    d.configure()
    d.activate()
    def write(count):
        for _ in range(count):
            clock.step(0.01)
            d.write(np.full(4, 0.01))

    write(100)  # the disk fills at about the 20th line
    disk = disks.disks["commands.csv"]
    tried = disk.tries_after
    write(200)
    d.stop()
    s = d.read()
    assert d.state is Lifecycle.ACTIVE and not s.faults
    kinds = [c[1] for c in d.commands]
    assert kinds.count("write") == 300 and kinds[-1] == "stop"
    lines = lines_about(caplog, "commands.csv")
    assert len(lines) == 1 and ENOSPC_TEXT in lines[0], lines
    assert disk.failed_at is not None
    assert disk.tries_after == tried == 0  # not even the close's flush
    d.deactivate()
    d.shutdown()


@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process; the one line, the commands to the end
def test_the_daemon_with_a_full_command_log_runs_to_its_end(tmp_path, monkeypatch, caplog):
    from amsipd.runtime.service import Service
    from amsipd.runtime.exits import Exit
    from amsipd.runtime.telemetry import NullTelemetry
    from amsipd.schema.daemon import load_daemon_config

    disks = Disks(commands_csv=2000)
    monkeypatch.setattr(builtins, "open", disks.open)
    caplog.set_level(logging.INFO)
    sets = ["optimizer.isolation=thread", "realtime.sched_fifo_priority=0",
            "loop.control_isolation=thread",  # the driver (and its command_log) in this process
            "supervisor.optimizer_s=2.0", "supervisor.camera_s=2.0",  # a shared machine's stalls
            f"driver.config.command_log={tmp_path / 'commands.csv'}"]
    cfg = load_daemon_config(CONFIG, sets)
    d = Service(cfg, CONFIG, sets, duration_s=3.0, install_signals=False,
                telemetry_factory=lambda c, e: NullTelemetry())
    assert d.run() == Exit.OK
    assert d.fault is None
    assert disks.disks["commands.csv"].failed_at is not None  # the disk did fill
    lines = lines_about(caplog, "commands.csv")
    assert len(lines) == 1 and ENOSPC_TEXT in lines[0], lines
    assert "control loop ended: zero velocity commanded" in caplog.text
    writes = [t for t, kind, _ in d.driver.commands if kind == "write"]
    assert writes[-1] - writes[0] > 2.5  # commanded to the end, past the disk's filling


# --------------------------------------------------------------------------- log.csv
@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process; the one line, the exit, frames counted with a 12 % margin
def test_a_full_log_csv_is_one_line_the_run_goes_on_and_exits_1(tmp_path, monkeypatch, caplog,
                                                                   signals):
    """``amsipd run --out DIR`` with DIR/log.csv on a full disk: one line when its first write
    fails, during the run; the run goes to its --duration; the summary covers every frame; exit 1."""
    disks = Disks(log_csv=4000)
    monkeypatch.setattr(builtins, "open", disks.open)
    caplog.set_level(logging.INFO)
    out = tmp_path / "run"
    code = main(["run", "--config", str(CONFIG), "--duration", "4", "--out", str(out),
                 "--set", "telemetry.enabled=false", "--set", "optimizer.isolation=thread",
                 "--set", "realtime.sched_fifo_priority=0", "--set", "loop.control_isolation=thread",
                 "--set", "supervisor.optimizer_s=2.0",
                 "--set", "supervisor.camera_s=2.0"])  # a shared machine's stalls are not this test's
    assert code == 1
    # one line per file that stopped: the run's log.csv, and the scene's path's own job record
    # (DIR/jobs/j0001/log.csv, on the same full disk), each once
    lines = lines_about(caplog, str(out / "log.csv"))
    assert len(lines) == 1 and ENOSPC_TEXT in lines[0], lines
    job_lines = lines_about(caplog, str(out / "jobs" / "j0001" / "log.csv"))
    assert len(job_lines) == 1 and ENOSPC_TEXT in job_lines[0], job_lines
    messages = [r.getMessage() for r in caplog.records]
    stopped = next(i for i, m in enumerate(messages) if m.startswith("stopped:"))
    assert messages.index(lines[0]) < stopped  # said when it happened, not at the end
    assert "control loop ended: zero velocity commanded" in caplog.text
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR and "log.csv" not in
                r.getMessage()], "nothing but the one line"
    assert disks.disks["log.csv"].tries_after == 0  # not even the close's flush
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] >= 3.5 * 33  # every frame of the run, not what fitted on disk


# --------------------------------------------------------------------------- run.mcap
def test_a_full_mcap_is_one_message_and_no_sdk_error_lines(tmp_path, monkeypatch, caplog):
    """The viewer process's MCAP file runs out of disk: it tells the daemon once (the daemon
    logs the one line, and exits 1 at the end), writes no more, and the SDK logs nothing (the
    issue saw 250 ``McapError(AttemptedWriteAfterFailure)`` lines a second)."""
    pytest.importorskip("foxglove", reason="foxglove-sdk (extra viz) not installed")
    disks = Disks(run_mcap=20_000)
    monkeypatch.setattr(builtins, "open", disks.open)
    parent, child, t = viewer(tmp_path)
    for k in range(400):
        parent.send(frame_message(k))
    got = stop_viewer(parent, child, t)
    assert "run.mcap" in disks.disks, "the MCAP file is not written through a writer of ours"
    disk = disks.disks["run.mcap"]
    assert disk.failed_at is not None  # the disk did fill
    failed = [m for m in got if m[0] == "output_failed"]
    assert len(failed) == 1, got[:-1]
    assert failed[0][1].endswith("run.mcap") and ENOSPC_TEXT in failed[0][2]
    assert disk.tries_after == 0
    sdk = [r.getMessage() for r in caplog.records if r.name.startswith("foxglove")]
    assert not sdk, sdk[:3]


# --------------------------------------------------------------------------- amsipd record
def test_a_full_disk_under_amsipd_record_is_one_line_per_file(tmp_path, monkeypatch, caplog):
    """``amsipd record --out r.jsonl --out r.mcap`` on a full disk: each file stops with one
    line (the other goes on) and writes no more; no SDK error line."""
    pytest.importorskip("foxglove", reason="foxglove-sdk (extra viz) not installed")
    from amsipd.clients.record import JsonlSink, McapSink

    disks = Disks(r_jsonl=3000, r_mcap=3000)
    monkeypatch.setattr(builtins, "open", disks.open)
    sinks = [JsonlSink(tmp_path / "r.jsonl"), McapSink(tmp_path / "r.mcap", "none")]
    for k in range(3000):
        for sk in sinks:
            sk.write("amsip/x/state", 1.0 + 0.03 * k, {"t": 0.03 * k, "q": [0.1] * 4, "pad": "x" * 200})
        if k % 50 == 0:
            for sk in sinks:
                sk.flush()
    for sk in sinks:
        sk.close()
    for name, sk in zip(("r.jsonl", "r.mcap"), sinks):
        disk = disks.disks[name]
        assert disk.failed_at is not None and disk.tries_after == 0, name
        lines = lines_about(caplog, name)
        assert len(lines) == 1 and ENOSPC_TEXT in lines[0] and sk.failed == lines[0], lines
    sdk = [r.getMessage() for r in caplog.records if r.name.startswith("foxglove")]
    assert not sdk, sdk[:3]


# --------------------------------------------------------------------------- a real tmpfs
@pytest.fixture
def tmpfs(tmp_path):
    """A 512 kB tmpfs at tmp_path/disk (skips where mounting is not permitted)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.slow
@pytest.mark.integration
def test_amsipd_run_out_on_a_small_tmpfs(tmpfs):
    """The whole daemon, ``--out`` and the command_log on a 512 kB tmpfs: one line per output
    that stops, no SDK error line, the arm commanded to the end of --duration, exit 1.

    Evidence only, marked slow (``pytest -m slow``; 32 s): every rule here is checked by the
    tests above on a disk that fills where they say (run.mcap, log.csv, commands.csv, the
    recordings); this one shows a real full filesystem does the same."""
    out = tmpfs / "run"
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG), "--duration", "20",
           "--out", str(out), "--set", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]",
           "--set", "realtime.sched_fifo_priority=0",
           "--set", "supervisor.optimizer_s=2.0", "--set", "supervisor.camera_s=2.0",  # a shared
           "--set", "supervisor.telemetry_s=2.0",  # machine's stalls (exit 4, 6, 7) are not this test's
           "--set", f"driver.config.command_log={tmpfs / 'commands.csv'}"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("NOTIFY_SOCKET", None)
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=240, env=env)
    err = r.stderr
    assert r.returncode == 1, err[-3000:]
    assert "error logging message" not in err and "AttemptedWriteAfterFailure" not in err
    assert "Traceback" not in err
    for name in ("run.mcap", "log.csv", "commands.csv"):
        about = [ln for ln in err.splitlines() if name in ln and ENOSPC_TEXT in ln]
        assert len(about) <= 1, about
    assert any("run.mcap" in ln and ENOSPC_TEXT in ln for ln in err.splitlines()), err[-3000:]
    assert "control loop ended: zero velocity commanded" in err
    assert not any(" failed: " in ln and "stopping the arm" in ln for ln in err.splitlines())
    stopped = [ln for ln in err.splitlines() if " stopped: t=" in ln]
    assert stopped and float(stopped[-1].split("t=")[1].split("s")[0]) > 15.0, stopped
