"""Bad input is refused up front with one line and exit 2 (or, from a device, a driver fault with
the arm stopped): numbers that are not numbers, values that would make the arm unsafe, a path out
of reach, YAML bombs and huge files, arguments out of range, an --out that cannot be written."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from amsipd.cli import main
from helpers import ROOT

CONFIG = ROOT / "config" / "planar4_sim.yaml"


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def run_cli(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "amsipd.cli", *argv], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


@pytest.mark.parametrize("setting, expect", [
    ("loop.control_rate_hz=true", "loop.control_rate_hz"),  # a YAML bool is not a number
    ("loop.control_rate_hz=10", "allowed: >= 50"),  # too slow for the safety layer
    ("loop.state_stale_s=.inf", "not finite"),
    ("loop.optimizer_stale_s=.inf", "not finite"),
    ("control={clearance_m: .inf}", "not finite"),
    ("loop.state_stale_s=0.001", "two control periods"),
    ("realtime.mlockall=1", "realtime.mlockall"),  # 1 is not a flag
    ("telemetry.listen=[tcp/127.0.0.1:99999]", "invalid port"),
    ("telemetry.every_n_frames='3'", "telemetry.every_n_frames"),  # a string is not an integer
])
def test_a_bad_setting_is_one_line_and_exit_2(setting, expect):
    r = run_cli("run", "--config", str(CONFIG), "--set", setting)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and expect in lines[0] and "(allowed:" in lines[0], r.stderr


@pytest.mark.parametrize("argv, expect", [
    (["index", "--scene", "paper-planar4", "--q", "nan,0,0,0"], "not finite"),
    (["index", "--scene", "paper-pa10", "--q", "0,inf,0,0,0,0,0"], "not finite"),
    (["scan", "--scene", "paper-planar4", "--s", "1", "--grid", "-5"], "--grid: -5 is out of range"),
    (["scan", "--scene", "paper-planar4", "--s", "1", "--grid", "100000"], "too large"),
    (["scan", "--scene", "paper-pa10", "--t", "nan"], "not finite"),
    (["simulate", "--scene", "paper-planar4", "--out", "/tmp/x", "--seed", "-1"], "--seed"),
    (["simulate", "--scene", "paper-planar4", "--out", "/tmp/x", "--scan-every", "-1"], "--scan-every"),
    (["simulate", "--scene", "paper-planar4", "--out", "/proc/none"], "cannot write there"),
    (["run", "--config", str(CONFIG), "--duration", "-1"], "--duration"),
])
def test_a_bad_argument_is_one_line_and_exit_2(argv, expect, capsys):
    with pytest.raises(SystemExit) as e:
        code = main(argv)
        raise SystemExit(code)
    assert e.value.code == 2
    assert expect in one_line(capsys)


def test_out_is_checked_before_the_run_starts():
    t0 = time.monotonic()
    r = run_cli("run", "--config", str(CONFIG), "--out", "/proc/cannot/write")
    assert r.returncode == 2 and "cannot write there" in r.stderr and "ready" not in r.stderr
    assert time.monotonic() - t0 < 20


@pytest.mark.integration
@pytest.mark.alongside  # the offline simulator: no daemon, no real-time loop
def test_a_full_disk_while_writing_the_report_is_one_line(capsys, monkeypatch, tmp_path):
    import errno

    from amsipd.offline import simulate

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "log.csv"))

    monkeypatch.setattr(simulate, "write_log", full)
    code = main(["simulate", "--scene", "paper-pa10", "--out", str(tmp_path)])
    assert code == 1
    line = one_line(capsys)
    assert "No space left on device" in line and "log.csv" in line


def test_a_yaml_alias_bomb_is_refused_in_milliseconds(tmp_path, capsys):
    # 9^12 strings in a typed field once expanded; 108 aliases in the text
    levels = "abcdefghijklm"
    anchors = "".join(f"  - &{c} [" + ", ".join([f"*{p}"] * 9) + "]\n"
                      for p, c in zip(levels, levels[1:]))
    path = tmp_path / "bomb.yaml"
    path.write_text("robot_id: x\nscene: paper-planar4\ndriver: {name: sim_arm}\n"
                    "anchors:\n  - &a [tcp/127.0.0.1:1]\n" + anchors + "telemetry: {listen: *m}\n")
    t0 = time.perf_counter()
    assert main(["check-config", str(path)]) == 2
    assert time.perf_counter() - t0 < 2.0
    assert "more than 100 YAML aliases" in one_line(capsys)


def test_a_huge_file_is_refused_before_it_is_read(tmp_path, capsys):
    path = tmp_path / "huge.yaml"
    with open(path, "w") as fh:
        fh.write("robot_id: x\n# " + "x" * (50 << 20) + "\n")
    t0 = time.perf_counter()
    assert main(["check-config", str(path)]) == 2
    assert time.perf_counter() - t0 < 2.0
    assert "bytes (allowed: at most 1048576 bytes)" in one_line(capsys)


def _robot(tmp_path, **change) -> Path:
    data = yaml.safe_load((ROOT / "config" / "robots" / "planar4.yaml").read_text())
    data.update(change)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_planar_robot_without_redundancy_is_refused(tmp_path, capsys):
    path = _robot(tmp_path, links_m=[1.0, 1.0], amsi_points=[1],
                  joints=[{"name": n, "position_limits_deg": [-180, 180], "velocity_limit_rad_s": 1.0}
                          for n in ("q1", "q2")],
                  specified_points={"per_link": 4, "links": [{"from_frame": 0, "to_frame": 1}]})
    assert main(["check-config", str(path)]) == 2
    assert "not redundant for a 2D hand position (allowed: at least 3 joints" in one_line(capsys)


def _scene(tmp_path, **change) -> Path:
    data = yaml.safe_load((ROOT / "config" / "scenes" / "paper-planar4.yaml").read_text())
    data["robot"] = str(ROOT / "config" / "robots" / "planar4.yaml")
    for k, v in change.items():
        data[k] = v
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_self_intersecting_polygon_is_refused(tmp_path, capsys):
    path = _scene(tmp_path, object={"polygon_m": [[0, 2], [1, 3], [1, 2], [0, 3]]})
    assert main(["check-config", str(path)]) == 2
    assert "object.polygon_m: edges 0 and 2 intersect" in one_line(capsys)


@pytest.mark.integration
@pytest.mark.alongside  # the process refuses its configuration and exits before any loop runs
def test_a_path_out_of_reach_is_reported_by_check_config_and_refused_by_the_daemon(tmp_path, capsys):
    data = yaml.safe_load((ROOT / "config" / "scenes" / "paper-planar4.yaml").read_text())
    pts = data["path"]["points_m"]
    pts[-1] = [4.8, 1.4]  # beyond the 4 m reach
    path = _scene(tmp_path, path={**data["path"], "points_m": pts})
    assert main(["check-config", str(path)]) == 2
    line = one_line(capsys)
    assert "path: the hand of planar4 cannot reach" in line and "(3.750, 1.400) m" in line
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["scene"] = str(path)
    daemon_file = tmp_path / "site.yaml"
    daemon_file.write_text(yaml.safe_dump(cfg))
    r = run_cli("run", "--config", str(daemon_file))
    assert r.returncode == 2 and "cannot reach" in r.stderr and "ready" not in r.stderr


@pytest.mark.integration
def test_a_nan_from_the_device_is_a_driver_fault_with_the_arm_stopped(caplog, monkeypatch):
    import numpy as np

    from drivers.pa10_sim.arm import SimArm
    from helpers.daemon import assert_stopped_in_one_cycle, in_process

    real = SimArm._read
    calls = {"n": 0}

    def nan_after(self):
        t, q, qdot, st = real(self)
        calls["n"] += 1
        return (t, np.full_like(q, np.nan), qdot, st) if calls["n"] > 80 else (t, q, qdot, st)

    monkeypatch.setattr(SimArm, "_read", nan_after)
    d = in_process(duration_s=10.0)
    assert d.run() == 5
    assert "need a finite time and 4 finite numbers" in caplog.text
    halts = [c for c in d.driver.commands if c[1] in ("stop", "halt") and c[0] >= d.fault_t - 0.02]
    assert halts  # the driver stopped itself on the bad sample, the daemon after it
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)
