"""The daemon end to end: telemetry rates seen by an independent Zenoh subscriber, the systemd
notify protocol on a real socket, SIGTERM and SIGHUP, and the failure rules. Every "nothing left
moving" check reads the commands the driver received with their times: the zero command must
come within one control cycle of the fault, and no motion after it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import jsonschema
import pytest
import yaml

from amsipd.runtime.control_loop import ControlLoop
from amsipd.runtime.exits import Exit
from amsipd.schema.telemetry import PAYLOADS, json_schema

from helpers import CONFIG, ROOT
from helpers.daemon import (STALL_S, NotifySocket, assert_stopped_in_one_cycle, in_process,
                            read_command_log, start_daemon, writes_between)
from helpers.net import free_port, wait_for
from helpers.net import zenoh_client as subscriber

pytestmark = pytest.mark.integration  # every test here runs the daemon or its unit


def test_rates_notify_and_sigterm(tmp_path):
    """state, index and timing at 33 +- 1 Hz to an independent subscriber; every sample of
    every topic valid against its JSON schema from amsipd.schema.telemetry (no field it does
    not name, none missing); READY=1 then WATCHDOG=1; SIGTERM: the zero command within one
    control cycle, exit 0 within 1 s."""
    validators = {t: jsonschema.Draft202012Validator(json_schema(t)) for t in PAYLOADS}
    port = free_port()
    notify = NotifySocket(tmp_path / "notify")
    proc = start_daemon(tmp_path, port)
    counts = {"state": [], "index": [], "timing": []}
    samples = {t: [] for t in PAYLOADS}
    last_state = {}
    session = None
    try:
        assert wait_for(lambda: notify.lines("READY=1"), 60), "no READY=1 within 60 s"
        session = subscriber(port)

        def on_sample(sample):
            topic = str(sample.key_expr).rsplit("/", 1)[-1]
            if topic in counts:
                counts[topic].append(time.monotonic())
            if topic in samples:
                samples[topic].append(sample.payload.to_string())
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
        assert all(samples.values()), {t: len(v) for t, v in samples.items()}
        bad = [f"{t} seq {m.get('seq')}: {'.'.join(map(str, e.absolute_path))}: {e.message}"
               for t, got in samples.items() for m in map(json.loads, got)
               for e in validators[t].iter_errors(m)]
        assert not bad, f"{len(bad)} problems, e.g. {bad[:5]}"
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
        assert_stopped_in_one_cycle(read_command_log(tmp_path / "commands.csv"), t_term, 100.0, err)
    finally:
        if proc.poll() is None:
            proc.kill()
        if session is not None:
            session.close()
        notify.close()


@pytest.mark.untimed  # the gain in the status within 2 s, the config's replies, the lines, exit 0
def test_sighup_puts_the_new_gain_in_effect_and_refuses_the_rest(tmp_path):
    cfg = yaml.safe_load(CONFIG.read_text())
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(cfg))
    notify = NotifySocket(tmp_path / "notify")
    port = free_port()
    proc = start_daemon(tmp_path, port, config=path)
    session = None
    gains = []
    try:
        assert wait_for(lambda: notify.lines("READY=1"), 60)
        session = subscriber(port)
        sub = session.declare_subscriber(
            "amsip/planar4-sim/status",
            lambda s: gains.append(json.loads(s.payload.to_string())["gains"]["kv_per_s"]))
        assert wait_for(lambda: gains, 5) and gains[-1] == 2.0
        cfg["control"] = {"kv_per_s": 1.0}  # live
        cfg["loop"]["control_rate_hz"] = 50  # needs a restart
        path.write_text(yaml.safe_dump(cfg))
        proc.send_signal(signal.SIGHUP)
        assert wait_for(lambda: len(notify.lines("READY=1")) >= 2, 10)
        assert notify.lines("RELOADING=1") and notify.lines("MONOTONIC_USEC=")
        assert wait_for(lambda: gains[-1] == 1.0, 2), "the controller in use kept the old gain"
        replies = list(session.get("amsip/planar4-sim/config", timeout=5.0))
        conf = json.loads(replies[0].ok.payload.to_string())
        assert conf["daemon"]["control"]["kv_per_s"] == 1.0
        assert conf["scene"]["control"]["kv_per_s"] == 1.0
        assert conf["daemon"]["loop"]["control_rate_hz"] == 100.0  # refused: still the old one
        sub.undeclare()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5)
        err = proc.stderr.read()
        assert rc == 0
        assert "reload: applied control" in err
        assert "loop.control_rate_hz cannot change while running" in err
    finally:
        if proc.poll() is None:
            proc.kill()
        if session is not None:
            session.close()
        notify.close()


@pytest.mark.alongside  # the process refuses its configuration and exits before any loop runs
def test_bad_config_file_and_bad_set(tmp_path):
    bad = tmp_path / "bad.yaml"
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["loop"]["control_rate_hz"] = -5
    bad.write_text(yaml.safe_dump(cfg))
    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(bad)],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == Exit.CONFIG
    assert f"{bad}: loop.control_rate_hz:" in r.stderr and "(allowed:" in r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                        "--set", "optimizer.isolation=fiber"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert r.returncode == Exit.CONFIG
    assert "--set optimizer.isolation=fiber" in r.stderr and "optimizer.isolation" in r.stderr
    r = subprocess.run([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                        "--set", "telemetry.listen=[tcp/0.0.0.0:7447]"], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == Exit.CONFIG and "loopback" in r.stderr


# --------------------------------------------------------------------------- in process


@pytest.mark.alongside  # in process: the driver refuses to configure, no loop starts
def test_driver_that_fails_to_configure(caplog):
    d = in_process("driver.config.fail_configure=true")
    assert d.run() == Exit.DRIVER_START
    assert "did not start" in caplog.text
    assert d.driver.state.value in ("error", "finalized")


def test_driver_fault_while_active_stops_the_arm(caplog):
    d = in_process("driver.config.fault_after_s=1.0", duration_s=10.0)
    t0 = time.monotonic()
    assert d.run() == Exit.DRIVER_FAULT
    assert time.monotonic() - t0 < 8.0
    assert "faulted" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


@pytest.mark.parametrize("where", ["read", "write"])
def test_a_fault_raised_by_the_driver_call_stops_the_arm(where, caplog, monkeypatch):
    """A servo fault that a read() reports in its state or that a write() raises: either way
    the same clear line, exit 5, and the zero command within one cycle."""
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
    assert d.run() == Exit.DRIVER_FAULT
    assert "driver sim_arm faulted: " in caplog.text and f"synthetic servo fault in {where}()" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


@pytest.mark.parametrize("isolation", ["thread", "process"])
def test_optimizer_exception_stops_the_arm(isolation, caplog, monkeypatch):
    if isolation == "thread":
        from amsipd.preview.pipeline import FrameOptimizer

        calls = {"n": 0}
        real = FrameOptimizer.step

        def flaky(self, t, q, targets=None):
            calls["n"] += 1
            if calls["n"] > 40:
                raise RuntimeError("synthetic optimizer failure")
            return real(self, t, q, targets)

        monkeypatch.setattr(FrameOptimizer, "step", flaky)
        d = in_process(duration_s=10.0)
        assert d.run() == Exit.OPTIMIZER
        assert "optimizer failed: the optimizer raised RuntimeError: synthetic optimizer failure" in caplog.text
    else:  # a child that dies: SIGKILL it two seconds after READY
        d = in_process(duration_s=10.0, isolation="process")

        def kill_child():
            if wait_for(lambda: d.control is not None and d.control.first_cycle.is_set(), 60):
                time.sleep(2.0)
                os.kill(d.worker.proc.pid, signal.SIGKILL)

        threading.Thread(target=kill_child, daemon=True).start()
        assert d.run() == Exit.OPTIMIZER
        assert "optimizer failed: the optimizer process ended (killed by SIGKILL)" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_a_stale_arm_state_stops_the_arm(caplog, monkeypatch):
    """The driver stops answering (its state's time freezes): stale after loop.state_stale_s."""
    from drivers.pa10_sim.arm import SimArm

    real = SimArm._read
    frozen = {}

    def stale(self):
        t, q, qdot, st = real(self)
        if len(self.commands) > 100:
            frozen.setdefault("t", t)
            return frozen["t"], q, qdot, st
        return t, q, qdot, st

    monkeypatch.setattr(SimArm, "_read", stale)
    d = in_process(duration_s=10.0)
    assert d.run() == Exit.DRIVER_FAULT
    assert "s old (limit loop.state_stale_s = 0.1 s): stopping the arm" in caplog.text
    # the first cycle that saw the state over the limit judged it (counted in cycles: a stall of
    # the machine delays both), and within one cycle plus the machine's stall
    late = writes_between(d.driver.commands, frozen["t"] + 0.1, d.fault_t)
    assert len(late) <= 1, f"{len(late)} commands on a state over the limit"
    assert d.fault_t - frozen["t"] < 0.1 + 1.0 / 100 + STALL_S
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_a_stale_optimizer_result_holds_the_shape(monkeypatch):
    """Results stop coming (the worker ignores requests) but it stays alive: past
    loop.optimizer_stale_s the control law pulls towards the actual shape (hand tracking only),
    and the daemon runs on (for less than the 2 s after which an optimizer that answers nothing
    is a fault: tests/daemon/test_worker.py)."""
    from amsipd.runtime.worker import ThreadWorker

    real = ThreadWorker.request
    n = {"k": 0}

    def first_ones(self, *a):
        n["k"] += 1
        if n["k"] <= 30:
            real(self, *a)

    monkeypatch.setattr(ThreadWorker, "request", first_ones)
    d = in_process(duration_s=2.4)
    seen = []
    real_cycle = ControlLoop._cycle

    def watch_cycle(self, *a):
        ok = real_cycle(self, *a)
        if self.sample is not None:
            seen.append((self.sample.t_mono, self.sample.held))
        return ok

    monkeypatch.setattr(ControlLoop, "_cycle", watch_cycle)
    assert d.run() == Exit.OK
    first_result = min(t for t, h in seen if not h)  # held before the first result: expected
    held = [t for t, h in seen if h and t > first_result]
    assert held, "the shape was never held"
    stale_from = d.worker.last.t_done_s + d.cfg.loop.optimizer_stale_s  # monotonic (s)
    assert min(held) > stale_from - 0.02
    assert all(h for t, h in seen if t > stale_from + 0.02)
    assert d.telemetry.last["status"]["message"].startswith("holding the shape")


@pytest.mark.untimed  # either isolation: the GA's generations, the retune seen within 2 s
@pytest.mark.parametrize("isolation", ["thread", "process"])
def test_live_ga_retune(isolation):
    """A reload's optimizer.ga reaches the running GA in both isolation modes."""
    from amsipd.schema.daemon import load_daemon_config as load

    d = in_process(duration_s=4.0, isolation=isolation)
    done = {}

    def retune():
        wait_for(lambda: d.worker is not None and d.worker.last is not None
                 and d.worker.last.generation > 10, 60)
        new = load(CONFIG, d.sets + ["optimizer.ga={population: 50, random_immigrants: 5}"])
        done["before"] = d.worker.last.generation
        done["refused"] = d.apply_live(new, ["optimizer.ga.population",
                                              "optimizer.ga.random_immigrants"])
        t_end = time.monotonic() + 2
        while time.monotonic() < t_end and d.worker.last.generation >= done["before"]:
            time.sleep(0.01)
        done["after"] = d.worker.last.generation
        d.request_stop("the retune seen")  # the check is done: the rest of the run adds nothing

    threading.Thread(target=retune, daemon=True).start()
    assert d.run() == Exit.OK
    assert done["refused"] == {}
    assert done["after"] < done["before"], done  # a new population size restarts the GA


@pytest.mark.untimed  # the GA in this process; the log line and the order of the commands
def test_the_main_thread_stops_the_arm_when_the_control_thread_did_not(caplog, monkeypatch):
    monkeypatch.setattr(ControlLoop, "stop_arm", lambda self: False)
    d = in_process(duration_s=1.5)
    assert d.run() == Exit.OK
    assert "the control thread did not stop the arm: stopping it from the main thread" in caplog.text
    assert [c[1] for c in d.driver.commands if c[1] != "write"][:1] == ["stop"]


@pytest.mark.untimed  # the GA in this process; S > 0, no collision, tracking under 2 mm (0.2 mm seen)
def test_daemon_keeps_the_arm_out_of_the_object(tmp_path):
    """S of the actual arm stays > 0 over the paper's path in real time (here its first 12 s;
    `make run` covers the whole 50 s path)."""
    from amsipd.offline.runlog import daemon_trace, summarize

    d = in_process(duration_s=12.0, keep_records=True)
    assert d.run() == 0
    r = d.records.arrays()
    summary = summarize(daemon_trace(d.world, r["t"], r["q"], r["E"], r["U"], r["S"], r["S_ga"],
                                     r["q_target"]), 0, 12.0)
    assert summary["S_actual_min"] > 0 and summary["collisions"] == 0
    assert summary["tracking_error_max_m"] < 2e-3


WARM_UP_PROBE = """
import json, sys
from pathlib import Path
import numba
from amsipd.core import kernels
from amsipd.perception import extract, geometry
from amsipd.preview import control_kernel
from amsipd.runtime import shm, startup
from amsipd.runtime.service import Service
from amsipd.runtime.telemetry import NullTelemetry
from amsipd.schema.daemon import load_daemon_config

def loaded():
    return sorted(f"{m.__name__}.{k}{sig}" for m in (kernels, control_kernel, shm, extract, geometry)
                  for k, v in vars(m).items()
                  if isinstance(v, numba.core.registry.CPUDispatcher) for sig in v.signatures)

seen = {}
real = startup.warm_up
def warm_up(svc):
    real(svc)
    seen["after_warm_up"] = loaded()
startup.warm_up = warm_up
sets = ["optimizer.isolation=process", "realtime.sched_fifo_priority=0", "loop.control_rate_hz=100"]
cfg = load_daemon_config(Path(sys.argv[1]), sets)
d = Service(cfg, Path(sys.argv[1]), sets, duration_s=1.5, install_signals=False,
            telemetry_factory=lambda c, e: NullTelemetry())
code = d.run()
seen["end"] = loaded()
seen["code"] = int(code)
seen["frames"] = d.frame_stats.n
seen["overruns"] = d.control_stats.overruns
print(json.dumps(seen))
"""


@pytest.mark.parametrize("config", [CONFIG, ROOT / "config" / "planar4_camera.yaml"], ids=["sim", "camera"])
def test_no_kernel_signature_is_first_compiled_while_the_loops_run(config):
    """A kernel's first call with a new array type loads it from numba's cache or compiles it,
    holding the GIL for 20 ms up to seconds: every one must happen in the warm-up, none in a
    timed cycle. Signatures, not only kernels: a read-only array is another type than a writable
    one. A fresh interpreter, so that no earlier test has loaded them already. With the camera:
    the extraction's and the object map's kernels, and the control law around the map."""
    out = subprocess.run([sys.executable, "-c", WARM_UP_PROBE, str(config)], capture_output=True,
                         text=True, timeout=180, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["code"] == 0 and seen["frames"] > 20, seen
    names = {s.split("(")[0] for s in seen["after_warm_up"]}
    assert {"amsipd.core.kernels.index_batch", "amsipd.core.kernels.fk_batch",
            "amsipd.preview.control_kernel.control_step", "amsipd.core.kernels.polyline_points",
            "amsipd.runtime.shm._read", "amsipd.runtime.shm._write"} <= names
    assert sorted(set(seen["end"]) - set(seen["after_warm_up"])) == []


@pytest.mark.alongside  # no daemon: the notifier on a socket of its own
def test_notify_never_blocks_when_nobody_reads(tmp_path):
    """A notify socket that nobody reads fills after a few datagrams; WATCHDOG=1 comes from the
    control thread, so a send must drop the datagram rather than block."""
    from amsipd.runtime.sdnotify import Notifier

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


def test_after_a_stall_commands_are_judged_over_the_gap(monkeypatch):
    """A cycle that stalls 40 ms: the next commands are judged at least 40 ms ahead (the arm goes
    on at a command until the next one comes), and the horizon decays back to the lookahead."""
    from amsipd.preview.control import PreviewController

    real = PreviewController.command
    seen, n = [], {"k": 0}

    def command(self, q, r, rdot, q_target, horizon_s):
        n["k"] += 1
        if n["k"] == 150:
            time.sleep(0.04)  # the machine takes the CPU away mid-cycle
        seen.append(horizon_s)
        return real(self, q, r, rdot, q_target, horizon_s)

    monkeypatch.setattr(PreviewController, "command", command)
    d = in_process(duration_s=3.0)
    assert d.run() == Exit.OK
    look = d.cfg.control.lookahead_s if d.cfg.control is not None else 0.01
    assert 0.04 <= seen[150] <= 0.05, seen[148:153]  # one period (2 ms at 500 Hz) without the rule
    assert min(seen[151:]) < seen[150] and min(seen) >= look
