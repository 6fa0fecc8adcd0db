"""The simulated bus's processes: the hub launcher (``python -m drivers.pa10_can.hub``) and
pa10-servo-sim's scheduling. Both stand for hardware that never waits for the controller's CPU,
so both run above the daemon's real-time threads (drivers/pa10_can/README.md, "Measured": under
the normal scheduler every run of the config's header ended in exit 5 on a loaded machine)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
import urllib.parse

import can
import pytest
import yaml
from helpers.can_rig import ROOT

from drivers.pa10_can import hub, servo_sim
from faultlib import free_port

HUB_CONFIGS = [ROOT / "config" / "pa10_can_sim.yaml"]  # the shipped configs on a remote hub


@pytest.mark.parametrize("path", HUB_CONFIGS, ids=lambda p: p.name)
def test_the_hub_and_the_simulator_run_above_the_daemons_real_time_threads(path):
    cfg = yaml.safe_load(path.read_text())
    daemon = cfg["realtime"]["sched_fifo_priority"]  # the control thread; the others below it
    assert daemon < hub.PRIORITY < servo_sim.PRIORITY, (daemon, hub.PRIORITY, servo_sim.PRIORITY)
    assert servo_sim._parser().parse_args(["--config", str(path)]).priority == servo_sim.PRIORITY
    assert hub._parser().parse_args(["--config", str(path)]).priority == hub.PRIORITY
    header = [line for line in path.read_text().splitlines() if line.startswith("#")]
    starts = [line for line in header if "-m can_remote" in line or "-m drivers.pa10_can.hub" in line]
    assert starts and all("drivers.pa10_can.hub" in line for line in starts), starts


def test_the_hub_takes_its_port_from_the_daemon_config_and_names_a_bad_bus(tmp_path, capsys):
    path = HUB_CONFIGS[0]
    channel = yaml.safe_load(path.read_text())["driver"]["config"]["bus"]["channel"]
    assert hub.port_of(path) == urllib.parse.urlparse(channel).port
    with pytest.raises(ValueError, match=r"driver\.config\.bus: .*socketcan.*allowed: interface: remote"):
        hub.port_of(ROOT / "config" / "pa10_can.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"driver": {"config": {}}}))
    assert hub.main(["--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "driver.config.bus: missing" in err and str(bad) in err


@pytest.mark.integration
def test_the_hub_serves_a_virtual_bus_at_its_priority_and_exits_0_on_sigterm():
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "drivers.pa10_can.hub", "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    buses, lines = [], []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        t_end = time.monotonic() + 30
        while not any("a virtual CAN bus on" in x for x in lines) and time.monotonic() < t_end \
                and proc.poll() is None:
            time.sleep(0.05)
        line = next((x for x in lines if "a virtual CAN bus on" in x), "".join(lines))
        assert f"ws://127.0.0.1:{port}/" in line, line
        assert f"SCHED_FIFO {hub.PRIORITY}" in line or "normal scheduler" in line, line
        if "SCHED_FIFO" in line:
            with open(f"/proc/{proc.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            assert int(fields[37]) == hub.PRIORITY and int(fields[38]) == 1  # rt_priority, SCHED_FIFO
        url = f"ws://127.0.0.1:{port}/"
        buses = [can.Bus(interface="remote", channel=url) for _ in range(2)]
        buses[0].send(can.Message(arbitration_id=0x080, data=[7, 100, 0], is_extended_id=False))
        got = buses[1].recv(5.0)
        assert got is not None and got.arbitration_id == 0x080 and bytes(got.data) == bytes([7, 100, 0])
    finally:
        for b in buses:
            b.shutdown()
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait(5)
    reader.join(5)
    assert rc == 0, "".join(lines)
