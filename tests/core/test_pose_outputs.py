"""What a run leaves of the TCP's orientation (issue 28, item 6): log.csv's quaternion columns
(qx_tcp .. qw_tcp, qx_d .. qw_d), summary.json's orientation_error_max_deg and _rms_deg, the
same in a daemon run's streamed totals, judged against rotations computed here."""

from __future__ import annotations

import copy
import csv

import numpy as np
import pytest
import yaml

from amsipd.core import rotations as rot
from amsipd.core.task import tcp_pose
from amsipd.core.world import load_world
from amsipd.offline.runlog import (QUAT_COLUMNS, RunTotals, daemon_trace, log_header, pose_columns,
                                   summarize, write_log)
from helpers import ROOT as REPO

CONFIG = REPO / "config"
RPY_DEG = [180.0, 0.0, 30.0]


def pa10_world(tmp_path, task: str, **path_keys):
    data = yaml.safe_load((CONFIG / "scenes" / "paper-pa10.yaml").read_text())
    data = copy.deepcopy(data)
    data["task"] = task
    data["path"].update(path_keys)
    data["robot"] = str(CONFIG / "robots" / "pa10.yaml")
    f = tmp_path / f"pa10-{task}.yaml"
    f.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_world(str(f))


def shapes(arm, count: int, seed: int = 0) -> np.ndarray:
    return arm.random_q(np.random.default_rng(seed), count)


def trace(world, count: int = 40):
    t = np.linspace(0.0, world.scene.path.duration_s, count)
    q = shapes(world.arm, count)
    z = np.zeros(count)
    return daemon_trace(world, t, q, z, z, z, z, q, q)


def test_pose_columns_of_a_pose_task(tmp_path):
    world = pa10_world(tmp_path, "pose", orientation={"rpy_deg": RPY_DEG})
    tr = trace(world)
    R = tcp_pose(world.arm, tr.q)[1]
    R_d = rot.rpy_matrix(np.radians(RPY_DEG))
    np.testing.assert_allclose(rot.quat_matrix(tr.quat_tcp), R, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(tr.quat_tcp, axis=1), 1.0, atol=1e-12)
    assert np.all(tr.quat_tcp[:, 3] >= 0)
    np.testing.assert_allclose(rot.quat_matrix(tr.quat_d), np.broadcast_to(R_d, R.shape), atol=1e-12)
    # the rotation angle between the TCP's and the desired, computed here from the matrices
    want = np.degrees(np.arccos(np.clip((np.trace(R @ R_d.T, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    np.testing.assert_allclose(tr.orientation_error_deg, want, atol=1e-6)
    s = summarize(tr, 0, 1.0)
    assert s["orientation_error_max_deg"] == pytest.approx(float(want.max()), abs=1e-6)
    assert s["orientation_error_rms_deg"] == pytest.approx(float(np.sqrt(np.mean(want ** 2))), abs=1e-6)


def test_pose_columns_of_an_axis_task_measure_the_axis_only(tmp_path):
    axis = np.array([1.0, 0.0, -1.0])
    world = pa10_world(tmp_path, "axis", axis=axis.tolist())
    tr = trace(world)
    R = tcp_pose(world.arm, tr.q)[1]
    a = axis / np.linalg.norm(axis)
    want = np.degrees(np.arccos(np.clip(R[:, :, 2] @ a, -1, 1)))
    np.testing.assert_allclose(tr.orientation_error_deg, want, atol=1e-6)
    np.testing.assert_allclose(rot.quat_matrix(tr.quat_d)[:, :, 2], np.broadcast_to(a, (len(tr.t), 3)),
                               atol=1e-12)


def test_a_position_task_has_no_desired_orientation_nor_its_error(tmp_path):
    world = load_world("paper-pa10")
    tr = trace(world, 5)
    assert np.isnan(tr.quat_d).all() and tr.orientation_error_deg is None
    s = summarize(tr, 0, 1.0)
    assert s["orientation_error_max_deg"] is None and s["orientation_error_rms_deg"] is None
    write_log(tr, tmp_path / "log.csv", world.arm.m)
    with open(tmp_path / "log.csv") as fh:
        rows = list(csv.reader(fh))
    at = {c: i for i, c in enumerate(rows[0])}
    for r, quat in zip(rows[1:], tr.quat_tcp):
        np.testing.assert_allclose([float(r[at[c]]) for c in QUAT_COLUMNS[:4]], quat, rtol=0, atol=0)
        assert all(r[at[c]] == "" for c in QUAT_COLUMNS[4:])


def test_log_csv_has_the_quaternions_after_the_positions(tmp_path):
    world = pa10_world(tmp_path, "pose", orientation={"rpy_deg": RPY_DEG})
    header = log_header(7, 3, with_q_d=True)
    i = header.index("zd")
    assert header[i + 1:i + 9] == ["qx_tcp", "qy_tcp", "qz_tcp", "qw_tcp", "qx_d", "qy_d", "qz_d", "qw_d"]
    assert header[i + 9] == "E"
    tr = trace(world, 6)
    write_log(tr, tmp_path / "log.csv", 3)
    with open(tmp_path / "log.csv") as fh:
        rows = list(csv.reader(fh))
    got = np.array([[float(c) for c in r[rows[0].index("qx_tcp"):rows[0].index("qw_d") + 1]] for r in rows[1:]])
    np.testing.assert_array_equal(got, np.hstack([tr.quat_tcp, tr.quat_d]))


def test_a_daemon_runs_totals_give_summarizes_orientation_figures(tmp_path):
    world = pa10_world(tmp_path, "pose", orientation={"rpy_deg": RPY_DEG})
    tr = trace(world, 30)
    totals = RunTotals(world.scene.path.vertices_m)
    for k in range(0, 30, 7):  # in batches, as RunLog adds them
        part = daemon_trace(world, tr.t[k:k + 7], tr.q[k:k + 7], *([np.zeros(len(tr.t[k:k + 7]))] * 4),
                            tr.q[k:k + 7], tr.q[k:k + 7])
        totals.add(part, part.S)
    whole = summarize(tr, 0, 1.0)
    got = totals.summary()
    for key in ("orientation_error_max_deg", "orientation_error_rms_deg"):
        assert got[key] == pytest.approx(whole[key], rel=1e-12), key
    assert pose_columns(world, tr.t[:1], tr.q[:1])[2].shape == (1,)


def test_the_tracking_figure_of_a_pose_task_has_the_tcps_errors(tmp_path, monkeypatch):
    from amsipd.offline import figures

    world = pa10_world(tmp_path, "pose", orientation={"rpy_deg": RPY_DEG})
    tr = trace(world, 8)
    seen = {}
    real = figures._save

    def save(fig, out, name):
        seen[name] = [ax.get_title() for ax in fig.axes]
        return real(fig, out, name)

    monkeypatch.setattr(figures, "_save", save)
    path = figures.fig_tracking(world, tr, tmp_path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "(c) TCP, task pose" in seen["fig_tracking.png"]
