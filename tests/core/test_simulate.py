"""The simulate command end to end on a short scene: files, header, summary keys, figures."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from amsipd.cli import main
from helpers import ROOT as REPO

# the offline simulator end to end: no daemon, no /dev/shm, no timing (beside the daemon tests)
pytestmark = [pytest.mark.integration, pytest.mark.alongside]

ROOT = REPO / "config"


def short_scene(tmp_path: Path, end_m=None) -> Path:
    data = yaml.safe_load((ROOT / "scenes" / "paper-planar4.yaml").read_text())
    data["path"]["points_m"] = data["path"]["points_m"][:2]  # A -> B, 10 s
    if end_m is not None:
        data["path"]["points_m"][1] = end_m
    data["preview_s"] = 2.0
    data["robot"] = str(ROOT / "robots" / "planar4.yaml")
    f = tmp_path / "short.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


def test_simulate_writes_log_summary_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--scene", str(short_scene(tmp_path)), "--out", str(out),
               "--scan-every", "66", "--seed", "3", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    with open(out / "log.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "q1", "q2", "q3", "q4", "x", "y", "xd", "yd", "qx_tcp", "qy_tcp", "qz_tcp",
                       "qw_tcp", "qx_d", "qy_d", "qz_d", "qw_d", "E", "U", "S", "S_ga", "S_max"]
    # a planar TCP turns about z; a path without orientation leaves the desired empty
    body = rows[1:]
    quat = np.array([[float(c) for c in r[9:13]] for r in body])
    np.testing.assert_allclose(quat[:, :2], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    q_sum = np.array([sum(float(c) for c in r[1:5]) for r in body])
    np.testing.assert_allclose(np.cos(q_sum / 2) ** 2, quat[:, 3] ** 2, atol=1e-12)
    assert all(c == "" for r in body for c in r[13:17])
    assert summary["orientation_error_max_deg"] is None and summary["orientation_error_rms_deg"] is None
    assert len(rows) - 1 == summary["frames"] == 331
    assert sum(1 for r in rows[1:] if r[-1] != "") == 6  # frames 0, 66, ..., 330
    for key in ("frames", "tracking_error_rms_m", "tracking_error_max_m", "S_actual_min", "collisions",
                "ga_over_max_mean", "ga_over_max_p05", "wall_time_s", "seed"):
        assert key in summary
    assert summary["seed"] == 3
    assert json.loads((out / "summary.json").read_text())["frames"] == 331
    for name in ("fig_tracking.png", "fig_shapes.png", "fig_amsip_map.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_unknown_scene_is_a_clear_error(tmp_path, capsys):
    rc = main(["simulate", "--scene", "no-such-scene", "--out", str(tmp_path)])
    assert rc == 2
    assert "no such scene" in capsys.readouterr().err


def test_unreachable_path_point_is_a_clear_error(tmp_path, capsys):
    data = yaml.safe_load((ROOT / "scenes" / "paper-planar4.yaml").read_text())
    data["path"]["points_m"] = [[0.1, 1.4], [4.5, 1.4]]  # its end is beyond the 4 m reach
    data["path"]["speed_m_s"] = 1.0
    data["preview_s"] = 1.0
    data["robot"] = str(ROOT / "robots" / "planar4.yaml")
    f = tmp_path / "far.yaml"
    f.write_text(yaml.safe_dump(data))
    from amsipd.core.world import load_world
    from amsipd.offline.simulate import run

    # the start is reachable; the GA holds its last best where the preview point is not
    tr = run(load_world(str(f)), "ga", seed=0)
    assert len(tr.t) > 0 and np.all(np.isfinite(tr.S_ga))
    assert np.all(tr.S_ga[-40:] == tr.S_ga[-1])  # held over the unreachable end
    data["path"]["points_m"] = [[9.0, 1.4], [9.5, 1.4]]
    f.write_text(yaml.safe_dump(data))
    rc = main(["simulate", "--scene", str(f), "--out", str(tmp_path / "o")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "cannot reach" in err and "Traceback" not in err


def test_fixed_seed_reproduces_a_run_and_scan_optimizer_runs(tmp_path, capsys):
    scene = str(short_scene(tmp_path, [0.25, 1.4]))  # 2 s
    logs = []
    for k in range(2):
        assert main(["simulate", "--scene", scene, "--out", str(tmp_path / f"r{k}"), "--seed", "7",
                     "--json"]) == 0
        logs.append((tmp_path / f"r{k}" / "log.csv").read_text())
    assert logs[0] == logs[1]
    assert main(["simulate", "--scene", scene, "--out", str(tmp_path / "scan"), "--optimizer", "scan",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["optimizer"] == "scan" and summary["collisions"] == 0
