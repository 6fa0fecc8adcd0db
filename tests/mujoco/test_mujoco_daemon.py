"""``amsipd run`` on the MuJoCo arm (issue 19): a contact on purpose (the driver's scene has a
box across the hand's way that the daemon's scene has not) is a driver fault within one
control cycle of the contact, a zero command, exit 5, the contact in summary.json; SIGTERM ends
a run with exit 0, its summary.json carrying the ``"mujoco"`` figures (from the control process,
and from the control thread), nothing left behind; the whole path of each MuJoCo config (``-m slow``: the acceptance runs)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("mujoco", reason="the mujoco extra is not installed (pip install -e "
                    "'.[mujoco]'): the MuJoCo driver cannot run")

from amsipd.core.world import load_world  # noqa: E402
from faultlib import DETECTED, children_of, shm_names, shm_orphans, stamp  # noqa: E402
from helpers import ROOT  # noqa: E402
from helpers.daemon import (STALL_S, NotifySocket, assert_stopped_in_one_cycle,  # noqa: E402
                            read_command_log, writes_between)
from helpers.net import free_port, wait_for  # noqa: E402

pytestmark = pytest.mark.integration
RATE_HZ = 100.0


def run(tmp: Path, config: str, *sets: str, duration_s: float, out: bool = True,
        start_new_session: bool = False) -> subprocess.Popen:
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify"), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(ROOT / "config" / config),
           "--duration", str(duration_s), "--set", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]",
           "--set", f"driver.config.command_log={tmp / 'commands.csv'}",
           *sum((["--set", s] for s in sets), [])]
    if out:
        cmd += ["--out", str(tmp / "out")]
    return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=start_new_session)


def box_across_the_hand(tmp: Path) -> Path:
    """paper-pa10 with a second, small box around the hand's line 0.2 m along it (the hand's
    capsule touches it after about 3 s of path): the driver's scene, not the daemon's."""
    scene = yaml.safe_load((ROOT / "config" / "scenes" / "paper-pa10.yaml").read_text())
    scene["name"] = "paper-pa10-hidden-box"
    scene["robot"] = str(ROOT / "config" / "robots" / "pa10.yaml")
    scene["object"]["boxes"].append({"min_m": [-0.78, -0.25, 0.62], "max_m": [-0.62, -0.20, 0.78]})
    path = tmp / "hidden-box.yaml"
    path.write_text(yaml.safe_dump(scene))
    return path


def test_a_contact_on_purpose_is_a_fault_within_one_cycle_zero_and_exit_5(tmp_path):
    scene = box_across_the_hand(tmp_path)
    shm_before = shm_names()
    p = run(tmp_path, "pa10_mujoco.yaml", f"driver.config.scene={scene}", duration_s=30)
    try:
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
    assert p.returncode == 5, err[-3000:]
    lines = [ln for ln in err.splitlines() if "faulted" in ln and "contact between" in ln]
    assert lines and "and workpiece box 2" in lines[0], err[-3000:]
    commands = read_command_log(tmp_path / "commands.csv")
    t_contact = next(t for t, kind, _ in commands if kind == "contact")
    t_detect = stamp(DETECTED, lines[0])
    brake = next((t, v) for t, kind, v in commands if kind == "brake")
    print(f"\nFIGURES contact {t_contact:.6f} brake +{1e3 * (brake[0] - t_contact):.2f} ms, "
          f"detected +{1e3 * (t_detect - t_contact):.2f} ms\n{lines[0]}")
    assert brake[1] == 0.0 and brake[0] - t_contact < 0.001  # the driver's zero at once
    # the daemon: at the next cycle (counted in cycles: a stall of the machine delays both)
    between = writes_between(commands, t_contact, t_detect)
    assert len(between) <= 1 and t_detect - t_contact <= 1.0 / RATE_HZ + STALL_S, between
    assert_stopped_in_one_cycle(commands, t_detect, RATE_HZ, err)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["mujoco"]["contacts"] >= 1 and "workpiece box 2" in summary["mujoco"]["first_contact"]
    assert wait_for(lambda: not (shm_orphans() - shm_before), 2.0)


def test_sigterm_ends_the_run_with_exit_0_and_the_figures_in_the_summary(tmp_path):
    """The control loop as a thread this time (the contact test runs the control process): the
    figures come from the driver in the daemon's own process."""
    notify = NotifySocket(tmp_path / "notify")
    shm_before = shm_names()
    p = run(tmp_path, "pa10_mujoco.yaml", "loop.control_isolation=thread", duration_s=60,
            start_new_session=True)
    try:
        assert wait_for(lambda: notify.lines("READY=1") or p.poll() is not None, 90)
        assert p.poll() is None, p.stderr.read()[-3000:]
        children = children_of(p.pid)
        time.sleep(2.0)
        t_term = time.monotonic()
        os.killpg(p.pid, signal.SIGTERM)  # as systemd stops the unit: the whole group
        _, err = p.communicate(timeout=30)
    finally:
        notify.close()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
    assert p.returncode == 0, err[-3000:]
    commands = read_command_log(tmp_path / "commands.csv")
    assert_stopped_in_one_cycle(commands, t_term, RATE_HZ / 2, err)  # a signal, not a fault
    fig = json.loads((tmp_path / "out" / "summary.json").read_text())["mujoco"]
    print("\nFIGURES", json.dumps({k: fig[k] for k in ("contacts", "min_distance_m", "steps",
                                                        "realtime_factor", "step_cost_us_mean")}))
    assert fig["contacts"] == 0 and fig["steps"] > 500 and fig["min_distance_m"] > 0
    assert 0.9 < fig["realtime_factor"] < 1.1
    assert wait_for(lambda: not any(Path(f"/proc/{c}").exists() for c in children), 2.0)
    assert wait_for(lambda: not (shm_orphans() - shm_before), 2.0)


@pytest.mark.slow
@pytest.mark.parametrize("config, duration_s", [("planar4_mujoco.yaml", 56), ("pa10_mujoco.yaml", 24),
                                                ("panda_mujoco.yaml", 24)])
def test_the_whole_path_on_the_mujoco_arm(tmp_path, config, duration_s):
    """The acceptance run: the whole path, no contact, MuJoCo's distance >= the clearance
    margin, S of the actual arm > 0, the hand within 1 mm, no overrun after READY."""
    p = run(tmp_path, config, duration_s=duration_s)
    out, err = p.communicate(timeout=duration_s + 180)
    assert p.returncode == 0, err[-3000:]
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    cfg = yaml.safe_load((ROOT / "config" / config).read_text())
    scene = yaml.safe_load((ROOT / "config" / "scenes" / f"{cfg['scene']}.yaml").read_text())
    margin = scene.get("control", {}).get("clearance_margin_m", 0.005)
    fig = s["mujoco"]
    print("\nFIGURES", config, json.dumps({
        "contacts": fig["contacts"], "min_distance_m": fig["min_distance_m"],
        "min_distance_at": fig["min_distance_at"], "S_min": s["S_actual_min"],
        "hand_error_max_mm": 1e3 * s["tracking_error_max_m"], "wall_time_s": s["wall_time_s"],
        "overruns": s["control"]["overruns"], "frame_overruns": s["frame"]["overruns"],
        "realtime_factor": fig["realtime_factor"], "step_cost_us_mean": fig["step_cost_us_mean"]}))
    path = load_world(cfg["scene"]).scene.path
    assert s["wall_time_s"] >= path.duration_s  # the whole path: its last frame's path time
    assert fig["contacts"] == 0 and fig["min_distance_m"] >= margin
    assert s["S_actual_min"] > 0 and s["collisions"] == 0
    assert s["tracking_error_max_m"] <= 0.001
    assert s["control"]["overruns"] == 0
