"""Every fault a lab meets ends the same way: the part named in one log line, the zero command
within one control cycle of detection (read from the commands the driver received), the
documented exit code, in bounded time, and nothing left behind (no process, no /dev/shm entry).
Signals as systemd sends them: SIGTERM to the main process and to the whole group, SIGINT to the
group (Ctrl-C), SIGKILL of the daemon."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from amsipd.runtime.exits import Exit

from faultlib import alive, child_of_kind

from helpers import CONFIG
from helpers.daemon import STALL_S, Daemon, assert_stopped_in_one_cycle, in_process, read_command_log
from helpers.net import wait_for

pytestmark = pytest.mark.integration  # every test here runs the daemon or its unit


@pytest.fixture
def daemon(tmp_path):
    made = []

    def start(*sets, env=None):
        made.append(Daemon(tmp_path, *sets, env=env))
        return made[-1]

    yield start
    for d in made:
        d.close()


# --------------------------------------------------------------------------- signals


@pytest.mark.parametrize("how", ["SIGTERM to the PID", "SIGTERM to the group", "SIGINT to the group"])
def test_a_stop_signal_ends_in_exit_0_within_1_s_with_nothing_left(daemon, how):
    d = daemon()
    assert d.children, "the optimizer child process"
    time.sleep(0.5)
    t = time.monotonic()
    sig = signal.SIGINT if "SIGINT" in how else signal.SIGTERM
    if "group" in how:
        os.killpg(d.proc.pid, sig)
    else:
        d.proc.send_signal(sig)
    rc, took, err = d.wait(5.0)
    assert rc == 0, err[-2000:]
    assert took < 1.0, f"exit took {took:.2f} s"
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]
    assert_stopped_in_one_cycle(read_command_log(d.log), t, 100.0, err)
    d.assert_nothing_left()


def test_sigkill_of_the_daemon_takes_the_optimizer_with_it(daemon):
    d = daemon()
    child = child_of_kind(d.proc.pid, "optimizer")
    os.kill(d.proc.pid, signal.SIGKILL)
    d.proc.wait(5)
    assert wait_for(lambda: not alive(child), 1.0), "the optimizer outlived its daemon"
    d.assert_nothing_left()


# --------------------------------------------------------------------------- parts


def test_sigstop_of_the_optimizer_stops_the_arm_and_never_freezes_the_frames(daemon):
    d = daemon()
    child = child_of_kind(d.proc.pid, "optimizer")
    t = time.monotonic()
    os.kill(child, signal.SIGSTOP)
    rc, took, err = d.wait(5.0)
    assert rc == Exit.OPTIMIZER, err[-2000:]
    assert "optimizer failed: the optimizer process has shown no life for" in err
    detected = float(err.split("(detected at monotonic ")[1].split(" s)")[0])
    assert detected - t < 0.5
    assert_stopped_in_one_cycle(read_command_log(d.log), detected, 100.0, err)
    assert time.monotonic() - t < 2.0  # detection, stop and exit, the stopped child killed
    d.assert_nothing_left()


@pytest.mark.parametrize("isolation", ["process", "thread"])
def test_an_optimizer_exception_stops_the_arm(daemon, isolation):
    d = daemon(f"optimizer.isolation={isolation}", env={"AMSIPD_INJECT_OPTIMIZER_RAISE_S": "1.0"})
    rc, took, err = d.wait(10.0)
    assert rc == Exit.OPTIMIZER, err[-2000:]
    assert "injected optimizer fault" in err
    detected = float(err.split("(detected at monotonic ")[1].split(" s)")[0])
    assert_stopped_in_one_cycle(read_command_log(d.log), detected, 100.0, err)
    d.assert_nothing_left()


def test_a_camera_that_hangs_stops_the_arm(caplog):
    d = in_process("camera.config.stall_after_s=1.0", duration_s=10.0)
    t0 = time.monotonic()
    assert d.run() == Exit.CAMERA
    assert time.monotonic() - t0 < 8.0
    assert "camera failed: the camera's grab() has not returned for" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_a_driver_that_stops_answering_stops_the_arm(caplog):
    d = in_process("driver.config.stall_after_s=1.0", duration_s=10.0)
    assert d.run() == Exit.DRIVER_FAULT
    assert "s old (limit loop.state_stale_s" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_a_telemetry_stage_that_hangs_stops_the_arm(caplog, monkeypatch):
    from amsipd.runtime.telemetry import NullTelemetry

    real = NullTelemetry.publish
    calls = {"n": 0}

    def stuck(self, topic, payload):
        calls["n"] += 1
        if calls["n"] > 200:
            time.sleep(30)
        return real(self, topic, payload)

    monkeypatch.setattr(NullTelemetry, "publish", stuck)
    d = in_process(duration_s=10.0)
    assert d.run() == Exit.LOOP
    assert "telemetry failed: telemetry has shown no life" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_a_frame_loop_that_raises_stops_the_arm(caplog, monkeypatch):
    from amsipd.runtime.frame_loop import FrameLoop

    real = FrameLoop.step

    def broken(self, k):
        if k > 30:
            raise ValueError("synthetic frame fault")
        return real(self, k)

    monkeypatch.setattr(FrameLoop, "step", broken)
    d = in_process(duration_s=10.0)
    assert d.run() == Exit.LOOP
    assert "frame loop failed: the frame loop raised ValueError: synthetic frame fault" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_a_control_loop_that_stalls_is_stopped_from_the_main_thread(caplog, monkeypatch):
    from amsipd.runtime.control_loop import ControlLoop

    real = ControlLoop._cycle
    calls = {"n": 0}

    def stall(self, now, dt):
        calls["n"] += 1
        if calls["n"] == 150:
            time.sleep(1.0)  # stuck (not in the driver)
        return real(self, now, dt)

    monkeypatch.setattr(ControlLoop, "_cycle", stall)
    d = in_process(duration_s=10.0)
    assert d.run() == Exit.LOOP
    assert "control loop failed: the control loop has not cycled for" in caplog.text
    assert "the arm was stopped from the main thread" in caplog.text
    stops = [t for t, kind, _ in d.driver.commands if kind == "stop" and t >= d.fault_t]
    assert stops and stops[0] - d.fault_t < 0.05 + STALL_S


def test_reload_of_a_huge_file_is_refused_off_the_frame_loop(tmp_path, caplog):
    import yaml

    from amsipd.schema.loading import MAX_YAML_BYTES

    path = tmp_path / "site.yaml"
    path.write_text(CONFIG.read_text())
    d = in_process(duration_s=3.0)
    d.config_file = d.reloader.config_file = path
    # made before the run: PyYAML's emitter takes seconds for a megabyte in a thread that shares
    # the interpreter with the loops, and the reload then came too late for a 3 s run
    huge = yaml.safe_dump({"robot_id": "x" * (MAX_YAML_BYTES + 10)})

    def hup():
        wait_for(lambda: d.frames is not None and d.frames.started, 60)
        time.sleep(0.5)
        path.write_text(huge)
        d.reload_flag.set()

    threading.Thread(target=hup, daemon=True).start()
    assert d.run() == Exit.OK
    assert f"bytes (allowed: at most {MAX_YAML_BYTES} bytes)" in caplog.text
    assert d.frame_stats.overruns == 0
