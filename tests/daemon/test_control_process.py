"""The control loop in a process of its own (loop.control_isolation: process): the
whole path through it, and its faults as promised: the control process killed, stopped, or
cycling without telling (its arm slot not updated), a driver fault inside it, a driver that does
not start, SIGTERM to the group and SIGKILL of the daemon. Each ends in the documented exit, the
arm zeroed where a side is alive to do it (read from the simulated arm's command log, written by
the control process), and nothing left behind."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from amsipd.runtime.control_process import INJECT_SILENT_ENV
from amsipd.runtime.exits import Exit
from amsipd.runtime.telemetry import NullTelemetry
from amsipd.runtime.service import Service
from amsipd.schema.daemon import load_daemon_config

from faultlib import alive, child_of_kind, children_of, kind_of

from helpers import CONFIG, ROOT
from helpers.daemon import STALL_S, Daemon, NotifySocket, assert_stopped_in_one_cycle, read_command_log
from helpers.net import free_port, wait_for

pytestmark = pytest.mark.integration  # every test here runs the daemon or its unit

PROCESS = "loop.control_isolation=process"


def control_child(d) -> int:
    child = child_of_kind(d.proc.pid, "control")
    assert child is not None, [(p, kind_of(p)) for p in children_of(d.proc.pid)]
    return child


@pytest.fixture
def daemon(tmp_path):
    made = []

    def start(*sets, env=None):
        made.append(Daemon(tmp_path, PROCESS, *sets, env=env))
        return made[-1]

    yield start
    for d in made:
        d.close()


def test_the_whole_path_through_the_control_process(tmp_path):
    """In-process daemon, the control loop and the driver in the child: commands at the control
    rate in the child's command log, the statistics in the shared region, the frame loop's
    samples moving along the path, a clean stop: the last command zero, no warning, exit 0."""
    log = tmp_path / "commands.csv"
    sets = [PROCESS, "realtime.sched_fifo_priority=0", f"driver.config.command_log={log}",
            "supervisor.optimizer_s=2", "supervisor.frames_s=2"]
    cfg = load_daemon_config(CONFIG, sets)
    d = Service(cfg, CONFIG, sets, duration_s=5.0, keep_records=True,
                telemetry_factory=lambda c, e: NullTelemetry(), install_signals=False)
    assert d.run() == Exit.OK and d.fault is None
    assert d.driver is None  # the driver lived in the child
    rows = read_command_log(log)
    writes = [t for t, kind, _ in rows if kind == "write"]
    rate = (len(writes) - 1) / (writes[-1] - writes[0])
    assert 60 < rate < 101, rate  # about the control rate (a loaded machine skips cycles)
    assert rows[-1][1] in ("stop", "halt") and rows[-1][2] == 0.0
    assert d.control_stats.n >= 0.9 * len(writes)  # the child's statistics, read by the daemon
    r = d.records.arrays()
    assert r["t"].max() > 3.0 and np.ptp(r["q"], axis=0).max() > 0.01  # the arm went along the path
    assert d.control.stopped_at is not None


def test_sigkill_of_the_control_process_is_a_fault(daemon):
    d = daemon()
    child = control_child(d)
    time.sleep(0.5)
    t = time.monotonic()
    os.kill(child, signal.SIGKILL)
    rc, took, err = d.wait(5.0)
    assert rc == Exit.LOOP, err[-2000:]
    assert "the control process ended (killed by SIGKILL)" in err
    detected = float(err.split("(detected at monotonic ")[1].split(" s)")[0])
    # at once (the child's exit, not the 0.2 s silence: the line says which), within the
    # machine's stall
    assert detected - t < STALL_S + 0.05 and time.monotonic() - t < 1.5
    d.assert_nothing_left()


def test_sigstop_of_the_control_process_is_detected_killed_and_never_resumes(daemon):
    d = daemon()
    child = control_child(d)
    time.sleep(0.5)
    t = time.monotonic()
    os.kill(child, signal.SIGSTOP)
    rc, took, err = d.wait(5.0)
    assert rc == Exit.LOOP, err[-2000:]
    assert "the control process has not reported a cycle for" in err and "killed" in err
    detected = float(err.split("(detected at monotonic ")[1].split(" s)")[0])
    assert detected - t < 0.2 + 0.1 + STALL_S  # supervisor.control_s, one supervision period
    assert not alive(child)
    last = read_command_log(d.log)[-1]
    assert last[0] < t + 0.02  # nothing after the stop: it never ran again
    d.assert_nothing_left()


def test_a_control_process_that_stops_telling_has_the_arm_zeroed_within_0_1_s(daemon):
    """Its arm slot not updated while it still cycles: the supervisor tells it to stop, the zero
    command follows at its next cycle."""
    d = daemon(env={INJECT_SILENT_ENV: "1.0"})
    rc, took, err = d.wait(8.0)
    assert rc == Exit.LOOP, err[-2000:]
    assert "fault injection: the control process stops updating its arm slot" in err
    t_silent = float(err.split("stops updating its arm slot at monotonic ")[1].split(" s")[0])
    detected = float(err.split("(detected at monotonic ")[1].split(" s)")[0])
    rows = read_command_log(d.log)
    assert_stopped_in_one_cycle(rows, detected, 100.0, err)
    stops = [t for t, kind, _ in rows if kind == "stop" and t >= detected]
    assert stops[0] - t_silent < 0.2 + 0.1 + 0.011 + STALL_S  # within the stall bound of the silence
    d.assert_nothing_left()


def test_a_driver_fault_in_the_control_process_is_exit_5_with_its_line(daemon):
    d = daemon("driver.config.fault_after_s=4.0")  # from activation, before the start-up's end
    rc, took, err = d.wait(8.0)
    assert rc == Exit.DRIVER_FAULT, err[-2000:]
    assert "driver sim_arm faulted" in err
    detected = float(err.split("(detected at monotonic ")[1].split(" s)")[0])
    assert_stopped_in_one_cycle(read_command_log(d.log), detected, 100.0, err)
    d.assert_nothing_left()


@pytest.mark.alongside  # the control process's driver does not configure: exit before any loop runs
def test_a_driver_that_does_not_start_in_the_control_process_is_exit_3(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                        "--set", PROCESS, "--set", "driver.config.fail_configure=true",
                        "--set", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == Exit.DRIVER_START, r.stderr[-2000:]
    assert "driver sim_arm did not start" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("how", ["SIGTERM to the group", "SIGTERM to the control process"])
def test_sigterm_stops_the_arm_first_and_ends_in_exit_0(daemon, how):
    d = daemon()
    child = control_child(d)
    time.sleep(0.5)
    t = time.monotonic()
    if how == "SIGTERM to the group":
        os.killpg(d.proc.pid, signal.SIGTERM)
    else:
        os.kill(child, signal.SIGTERM)
    rc, took, err = d.wait(5.0)
    assert rc == 0, err[-2000:]
    assert took < 1.5, took
    assert "Traceback" not in err
    assert_stopped_in_one_cycle(read_command_log(d.log), t, 100.0, err)
    d.assert_nothing_left()


def test_sigkill_of_the_daemon_takes_the_control_process_with_it_and_stops_the_arm(daemon):
    d = daemon()
    child = control_child(d)
    time.sleep(0.5)
    t = time.monotonic()
    os.kill(d.proc.pid, signal.SIGKILL)
    d.proc.wait(5)
    assert wait_for(lambda: not alive(child), 1.0), "the control process outlived its daemon"
    stops = [tt for tt, kind, _ in read_command_log(d.log) if kind == "stop" and tt >= t]
    assert stops and stops[0] - t < 0.2, stops[:1]  # PDEATHSIG or the lifeline: it stopped the arm
    d.assert_nothing_left()


@pytest.mark.untimed  # the reload's READY=1 within 10 s, exit 0, the control process's line
def test_a_reload_puts_the_new_gain_in_effect_in_the_control_process(tmp_path):
    import subprocess
    import sys

    import yaml

    cfg = yaml.safe_load(CONFIG.read_text())
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(cfg))
    notify = NotifySocket(tmp_path / "notify")
    proc = subprocess.Popen([sys.executable, "-m", "amsipd.cli", "run", "--config", str(path),
                             "--set", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]"],
                            env=dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify")),
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, cwd=ROOT)
    try:
        assert wait_for(lambda: notify.lines("READY=1"), 60)
        cfg["control"] = {"kv_per_s": 1.5}
        path.write_text(yaml.safe_dump(cfg))
        proc.send_signal(signal.SIGHUP)
        assert wait_for(lambda: len(notify.lines("READY=1")) >= 2, 10)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
        err = proc.stderr.read()
        assert "the reloaded control law is in effect (kp 30 /s, kv 1.5 /s)" in err, err[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
        notify.close()
