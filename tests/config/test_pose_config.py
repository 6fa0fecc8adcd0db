"""The scene's tool, task and orientations (issue 28): each bad value is one line
``FILE: dotted.path: what is wrong (allowed: ...)`` from ``amsipd check-config``, and a good
pose, axis or waypoint scene loads.

Scenes are the shipped paper-pa10 (PA10, 7 joints) and paper-planar4 (4 joints) with the pose
keys added, written to ``tmp/scenes/`` beside copies of the shipped robots.
"""

from __future__ import annotations

import copy
import math
import shutil

import pytest
import yaml

from amsipd.cli import main
from amsipd.schema.loading import load_scene
from amsipd.schema.robot_scene import task_rows
from helpers import ROOT as REPO

CONFIG = REPO / "config"
PA10 = yaml.safe_load((CONFIG / "scenes" / "paper-pa10.yaml").read_text())
PLANAR = yaml.safe_load((CONFIG / "scenes" / "paper-planar4.yaml").read_text())
PA10_ROBOT = yaml.safe_load((CONFIG / "robots" / "pa10.yaml").read_text())
PLANAR_ROBOT = yaml.safe_load((CONFIG / "robots" / "planar4.yaml").read_text())


def scene_file(tmp_path, base: dict, **changes):
    """``base`` with top-level keys changed (None: removed), as tmp/scenes/s.yaml."""
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "scenes").mkdir(exist_ok=True)
    for p in (CONFIG / "robots").glob("*.yaml"):
        shutil.copy(p, tmp_path / "robots" / p.name)
    data = copy.deepcopy(base)
    for k, v in changes.items():
        if v is None:
            data.pop(k, None)
        else:
            data[k] = v
    path = tmp_path / "scenes" / "s.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def with_path(base: dict, **keys) -> dict:
    p = copy.deepcopy(base["path"])
    p.update(keys)
    return p


def problems(capsys, path) -> list[str]:
    rc = main(["check-config", str(path)])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2 and lines, (rc, err)
    for line in lines:
        assert line.startswith(f"{path}: ") and "(allowed:" in line and "Traceback" not in line, line
    return lines


def one_line(capsys, path, dotted: str, *contains: str) -> str:
    lines = problems(capsys, path)
    hit = [line for line in lines if line.startswith(f"{path}: {dotted}: ")]
    assert len(hit) == 1, (dotted, lines)
    for text in contains:
        assert text in hit[0], (text, hit[0])
    return hit[0]


# the tool's z axis along -x, away from the base (rpy [0, -90, 0]): within the PA10's reach all
# along paper-pa10's line (pointing down there would put the wrist out of it: 1.02 m > 0.93 m)
OUT = [0, -90, 0]
WAY3 = [{"position_m": [-0.70, -0.50, 0.70], "rpy_deg": OUT, "t_s": 0.0},
        {"position_m": [-0.70, 0.00, 0.70], "rpy_deg": [0, -90, 20], "t_s": 10.0},
        {"position_m": [-0.70, 0.50, 0.70], "rpy_deg": OUT, "t_s": 20.0}]


def waypoints(*edits, speed=None) -> dict:
    """A waypoint path from WAY3 with per-waypoint edits ``(i, key, value)`` (value None: removed)."""
    w = copy.deepcopy(WAY3)
    for i, k, v in edits:
        if v is None:
            w[i].pop(k, None)
        else:
            w[i][k] = v
    out = {"kind": "waypoints", "waypoints": w}
    if speed is not None:
        out["speed_m_s"] = speed
    return out


# ------------------------------------------------------------------------- good files


def test_good_pose_axis_and_waypoint_scenes_load(tmp_path, capsys):
    good = [
        dict(task="pose", path=with_path(PA10, orientation={"rpy_deg": OUT}),
             tool={"xyz_m": [0, 0, 0.1], "rpy_deg": [0, 0, 0]}),
        dict(task="pose", path=with_path(PA10, orientation={
            "quat_xyzw": [0, -0.7071067811865476, 0, 0.7071067811865476]})),
        dict(task="axis", path=with_path(PA10, axis=[-1, 0, 0])),
        dict(task="axis", path=with_path(PA10, orientation={"rpy_deg": OUT})),
        dict(task="pose", path=waypoints()),
        dict(task="axis", path=waypoints(*[(i, "rpy_deg", None) for i in range(3)],
                                         *[(i, "axis", [-1, 0.1 * i, 0]) for i in range(3)])),
        dict(task="position", path=waypoints(*[(i, "rpy_deg", None) for i in range(3)],
                                             *[(i, "t_s", None) for i in range(3)], speed=0.05)),
    ]
    for i, changes in enumerate(good):
        path = scene_file(tmp_path, PA10, **changes)
        assert main(["check-config", str(path)]) == 0, (i, capsys.readouterr().err)
    path = scene_file(tmp_path, PLANAR, task="pose", path=with_path(PLANAR, orientation={"angle_deg": 90}),
                      tool={"xyz_m": [0.05, 0, 0], "rpy_deg": [0, 0, 10]})
    assert main(["check-config", str(path)]) == 0, capsys.readouterr().err
    ls = load_scene(str(path))
    assert ls.scene.task == "pose" and ls.scene.tool.xyz_m == (0.05, 0.0, 0.0)


def test_the_shipped_scenes_stay_position_tasks_at_the_tip():
    for f in sorted((CONFIG / "scenes").glob("*.yaml")):
        s = load_scene(str(f)).scene
        if s.task == "position":
            assert s.path.orientation_key is None, f


def test_task_rows():
    assert [task_rows(t, 3) for t in ("position", "axis", "pose")] == [3, 5, 6]
    assert [task_rows(t, 2) for t in ("position", "pose")] == [2, 3]


# ------------------------------------------------------------------------- the error lines


def test_a_task_with_m_at_least_n_is_refused_naming_n_and_m(tmp_path, capsys):
    robots = tmp_path / "robots"
    robots.mkdir()
    r = copy.deepcopy(PA10_ROBOT)  # the PA10's first five joints: n = 5
    r["name"], r["dh"], r["joints"] = "pa10_5", r["dh"][:5], r["joints"][:5]
    r["amsi_points"] = [k for k in r["amsi_points"] if k < 5]
    r["specified_points"]["links"] = [s for s in r["specified_points"]["links"] if s["to_frame"] <= 5]
    (robots / "pa10_5.yaml").write_text(yaml.safe_dump(r))
    for task, m in (("pose", 6), ("axis", 5)):
        key = {"orientation": {"rpy_deg": [180, 0, 0]}} if task == "pose" else {"axis": [0, 0, -1]}
        path = scene_file(tmp_path, PA10, robot="pa10_5", task=task, path=with_path(PA10, **key))
        one_line(capsys, path, "task", f"{task} has m = {m}", "n = 5", "pa10_5", "m < n", "position")
    p3 = copy.deepcopy(PLANAR_ROBOT)  # a planar arm of 3 links: its pose (3 rows) leaves none
    p3["name"], p3["links_m"], p3["joints"] = "planar3", p3["links_m"][:3], p3["joints"][:3]
    p3["amsi_points"] = [1, 2]
    p3["specified_points"]["links"] = [s for s in p3["specified_points"]["links"] if s["to_frame"] <= 3]
    (robots / "planar3.yaml").write_text(yaml.safe_dump(p3))
    path = scene_file(tmp_path, PLANAR, robot="planar3", task="pose",
                      path=with_path(PLANAR, orientation={"angle_deg": 0}))
    one_line(capsys, path, "task", "pose has m = 3", "n = 3", "(allowed: m < n: position)")


BAD = [
    # a rotation that is not one
    pytest.param(PA10, dict(task="pose", path=with_path(PA10, orientation={"quat_xyzw": [1, 0, 0, 0.5]})),
                 "path.orientation.quat_xyzw", ("norm 1.118", "not a rotation", "unit quaternion"),
                 id="non-unit-quaternion"),
    pytest.param(PA10, dict(task="pose", path=with_path(PA10, orientation={"rpy_deg": [180, math.nan, 0]})),
                 "path.orientation.rpy_deg.1", ("not finite", "a finite number"), id="nan-rpy"),
    pytest.param(PA10, dict(task="pose", path=waypoints((1, "rpy_deg", None),
                                                        (1, "quat_xyzw", [0, 0, 0, 0]))),
                 "path.waypoints.1.quat_xyzw", ("norm 0", "unit quaternion"), id="zero-waypoint-quaternion"),
    pytest.param(PA10, dict(task="pose", path=waypoints((2, "rpy_deg", [0, math.inf, 0]))),
                 "path.waypoints.2.rpy_deg.1", ("not finite",), id="infinite-waypoint-rpy"),
    pytest.param(PA10, dict(task="pose", path=with_path(PA10, orientation={"rpy_deg": [0, 0, 0],
                                                                            "quat_xyzw": [0, 0, 0, 1]})),
                 "path.orientation.quat_xyzw", ("both rpy_deg and quat_xyzw", "one of"), id="two-rotations"),
    pytest.param(PA10, dict(task="pose", path=with_path(PA10, orientation={})),
                 "path.orientation", ("no orientation given", "rpy_deg, quat_xyzw, angle_deg"),
                 id="empty-orientation"),
    pytest.param(PA10, dict(tool={"xyz_m": [0, 0, 0.1], "rpy_deg": [0, math.nan, 0]}),
                 "tool.rpy_deg.1", ("not finite",), id="nan-tool-rpy"),
    # an axis of zero length
    pytest.param(PA10, dict(task="axis", path=with_path(PA10, axis=[0, 0, 0])),
                 "path.axis", ("zero length", "non-zero length"), id="zero-axis"),
    pytest.param(PA10, dict(task="axis", path=waypoints(*[(i, "rpy_deg", None) for i in range(3)],
                                                        (0, "axis", [0, 0, 1]), (1, "axis", [0, 0, 0]),
                                                        (2, "axis", [0, 0, 1]))),
                 "path.waypoints.1.axis", ("zero length",), id="zero-waypoint-axis"),
    # an oriented task without its orientation, and an orientation without its task
    pytest.param(PA10, dict(task="pose"), "path.orientation", ("task pose needs", "rpy_deg"),
                 id="pose-without-orientation"),
    pytest.param(PA10, dict(task="pose", path=with_path(PA10, axis=[0, 0, -1])), "path.orientation",
                 ("not only an axis",), id="pose-with-only-an-axis"),
    pytest.param(PA10, dict(task="axis"), "path.axis", ("task axis needs",), id="axis-without-axis"),
    pytest.param(PA10, dict(path=with_path(PA10, orientation={"rpy_deg": [180, 0, 0]})),
                 "path.orientation", ("for task position", "task: pose or axis"),
                 id="orientation-for-a-position-task"),
    pytest.param(PA10, dict(task="twist"), "task", ("'twist' is not a choice", "position", "axis", "pose"),
                 id="unknown-task"),
    # waypoints
    pytest.param(PA10, dict(task="pose", path=waypoints((1, "t_s", None))), "path.waypoints.1.t_s",
                 ("some waypoints only",), id="waypoint-time-missing"),
    pytest.param(PA10, dict(task="pose", path=waypoints((2, "t_s", 5.0))), "path.waypoints.2.t_s",
                 ("not after", "increasing times"), id="waypoint-times-not-increasing"),
    pytest.param(PA10, dict(task="pose", path=waypoints((0, "t_s", 1.0))), "path.waypoints.0.t_s",
                 ("starts at t = 0",), id="waypoint-first-time-not-zero"),
    pytest.param(PA10, dict(task="pose", path=waypoints(*[(i, "t_s", None) for i in range(3)])),
                 "path.speed_m_s", ("needs it", "t_s at every waypoint"), id="waypoints-without-times-or-speed"),
    pytest.param(PA10, dict(task="pose", path=waypoints(speed=0.05)), "path.speed_m_s",
                 ("does not belong to kind waypoints with t_s",), id="waypoints-with-times-and-speed"),
    pytest.param(PA10, dict(task="pose", path=waypoints((1, "position_m", [-0.70, -0.50, 0.70]))),
                 "path.waypoints.1.position_m", ("repeats waypoint 0",), id="waypoint-repeated"),
    pytest.param(PA10, dict(task="pose", path=waypoints((1, "rpy_deg", None))), "path.waypoints.1",
                 ("orientation none where waypoint 0 has rpy_deg",), id="waypoint-orientation-missing"),
    pytest.param(PA10, dict(task="pose", path={**waypoints(), "orientation": {"rpy_deg": [0, 0, 0]}}),
                 "path.orientation", ("with orientations at the waypoints",), id="held-and-waypoint-orientation"),
    pytest.param(PA10, dict(task="pose", path={"kind": "waypoints", "waypoints": WAY3[:1]}),
                 "path.waypoints", ("1 items", "at least 2"), id="one-waypoint"),
    # the robot's kind
    pytest.param(PA10, dict(task="pose", path=with_path(PA10, orientation={"angle_deg": 30})),
                 "path.orientation", ("angle_deg for the spatial robot pa10", "rpy_deg | quat_xyzw"),
                 id="planar-angle-for-a-spatial-robot"),
    pytest.param(PLANAR, dict(task="pose", path=with_path(PLANAR, orientation={"rpy_deg": [0, 0, 30]})),
                 "path.orientation", ("rpy_deg for the planar robot planar4", "angle_deg"),
                 id="rpy-for-a-planar-robot"),
    pytest.param(PLANAR, dict(task="axis", path=with_path(PLANAR, axis=[1, 0, 0])), "task",
                 ("axis is for spatial robots", "position | pose"), id="axis-task-for-a-planar-robot"),
    pytest.param(PLANAR, dict(tool={"xyz_m": [0.05, 0, 0.01], "rpy_deg": [0, 0, 0]}), "tool",
                 ("leaves the plane", "z = 0"), id="planar-tool-out-of-the-plane"),
]


@pytest.mark.parametrize("base, changes, dotted, contains", BAD)
def test_bad_pose_key(tmp_path, capsys, base, changes, dotted, contains):
    one_line(capsys, scene_file(tmp_path, base, **changes), dotted, *contains)


def test_a_waypoint_orientation_out_of_reach_is_one_line_saying_where(tmp_path, capsys):
    """The start-up path check (amsipd.core.checks, run by check-config after the schema's): the
    PA10 can hold its flange pointing down at the first waypoint but not at the second, 1.25 m
    up (nearly stretched upright); the same positions without the orientation are reachable."""
    way = [{"position_m": [0.3, 0.0, 0.9], "rpy_deg": [180, 0, 0]},
           {"position_m": [0.05, 0.0, 1.25], "rpy_deg": [180, 0, 0]}]
    bad = scene_file(tmp_path, PA10, task="pose",
                     path={"kind": "waypoints", "waypoints": way, "speed_m_s": 0.05})
    line = one_line(capsys, bad, "path", "pa10", "pose task", "the first at t = ", "the last at t = ")
    t_first = float(line.split("the first at t = ")[1].split(" s")[0])
    assert 0.0 < t_first < 8.6  # on the way up to the second waypoint (reached at 8.6 s)
    for w in way:
        del w["rpy_deg"]
    good = scene_file(tmp_path, PA10, path={"kind": "waypoints", "waypoints": way, "speed_m_s": 0.05})
    assert main(["check-config", str(good)]) == 0, capsys.readouterr().err
