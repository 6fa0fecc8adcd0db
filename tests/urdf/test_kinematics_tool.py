"""``amsipd kinematics --robot NAME --q ... [--json]`` (issue 18, item 4): the hand, its 3 x n
position Jacobian and every named link, what a user holds against the robot's own software; and
the rest of the core on a URDF arm (projection onto a target, the index)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from amsipd.cli import main
from amsipd.core.closure import dls_project
from amsipd.core.world import build_arm
from amsipd.schema.loading import load_robot
from helpers.urdf import ROBOTS, URDF_ARMS, PinArm


def run(capsys, *argv):
    rc = main(["kinematics", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("name", URDF_ARMS)
def test_json_rows_match_pinocchio(capsys, name):
    robot = load_robot(ROBOTS / f"{name}.yaml")
    arm = build_arm(robot)
    q = arm.random_q(np.random.default_rng(4), 3)
    rc, out, err = run(capsys, "--robot", name, *sum((["--q", ",".join(repr(float(x)) for x in qi)] for qi in q), []),
                       "--json")
    assert rc == 0, err
    rows = json.loads(out)
    ref = PinArm(robot.urdf_chain.file)
    assert [list(r) for r in rows] == [["q", "hand", "jacobian", "frames", "tcp", "rotation",
                                        "jacobian6"]] * 3
    for r, qi in zip(rows, q):
        np.testing.assert_array_equal(r["q"], qi)
        np.testing.assert_allclose(r["hand"], ref.position(robot.tip_link, [qi])[0], atol=1e-12)
        assert np.shape(r["jacobian"]) == (3, 7)
        np.testing.assert_allclose(r["jacobian"], ref.jacobian(robot.tip_link, [qi])[0], atol=1e-12)
        assert set(r["frames"]) == set(dict(arm.named_frames))
        for link, p in r["frames"].items():
            np.testing.assert_allclose(p, ref.position(link, [qi])[0], atol=1e-12)


@pytest.mark.parametrize("name", [*URDF_ARMS, "pa10"])
def test_the_tcp_rows_with_a_tool(capsys, name):
    """--tool X,Y,Z,ROLL,PITCH,YAW: tcp, rotation (row-major) and jacobian6 are the TCP's (the
    core's, which tests/urdf/test_tool_pinocchio.py holds against Pinocchio); the tip's rows
    stay the tip's."""
    from amsipd.core.task import jacobian6, tcp_pose

    robot = load_robot(ROBOTS / f"{name}.yaml")
    tool = ((0.01, -0.02, 0.1), (30.0, 0.0, -45.0))
    arm, tcp_arm = build_arm(robot), build_arm(robot, tool)
    q = arm.random_q(np.random.default_rng(5), 2)
    qs = sum((["--q", ",".join(repr(float(x)) for x in qi)] for qi in q), [])
    rc, out, err = run(capsys, "--robot", name, *qs, "--tool", "0.01,-0.02,0.1,30,0,-45", "--json")
    assert rc == 0, err
    rows = json.loads(out)
    p, R = tcp_pose(tcp_arm, q)
    J6 = jacobian6(tcp_arm, q)
    for r, i in zip(rows, range(2)):
        np.testing.assert_array_equal(r["tcp"], p[i])
        np.testing.assert_array_equal(r["rotation"], R[i])
        np.testing.assert_array_equal(r["jacobian6"], J6[i])
        assert np.shape(r["jacobian6"]) == (6, 7)
        np.testing.assert_array_equal(r["hand"], tcp_pose(arm, q[i])[0])  # the tip, no tool
        assert np.linalg.norm(np.subtract(r["tcp"], r["hand"])) == pytest.approx(np.linalg.norm(tool[0]))
    rc, out, err = run(capsys, "--robot", name, *qs[:2], "--tool", "0,0,0.1,0,0,0")
    assert rc == 0 and "tcp  (" in out and "J6[wz]" in out and "R[2]" in out


def test_a_tool_of_the_wrong_length(capsys):
    rc, out, err = run(capsys, "--robot", "panda", "--q", "0,0,0,0,0,0,0", "--tool", "0,0,0.1")
    assert rc == 2 and out == ""
    assert err.strip() == ("--tool 0.0,0.0,0.1: 3 values (allowed: 6, X,Y,Z in m and "
                           "ROLL,PITCH,YAW in deg)")


def test_the_table_names_the_joints_and_links(capsys):
    rc, out, err = run(capsys, "--robot", "iiwa14", "--q", "0,0,0,0,0,0,0")
    assert rc == 0, err
    assert "joint_a1, joint_a2" in out and "hand (+0.000000, +0.000000, +1.306000) m" in out
    assert "tool0" in out and "link_4" in out


def test_a_dh_robot_too(capsys):
    rc, out, err = run(capsys, "--robot", "pa10", "--q", "0,0,0,0,0,0,0", "--json")
    assert rc == 0, err
    (row,) = json.loads(out)
    np.testing.assert_allclose(row["hand"], [0, 0, 1.317], atol=1e-12)
    assert list(row["frames"]) == [f"frame {k}" for k in range(8)]


def test_the_wrong_number_of_angles(capsys):
    rc, out, err = run(capsys, "--robot", "panda", "--q", "0,0,0")
    assert rc == 2 and out == ""
    assert err.strip() == ("--q 0.0,0.0,0.0: 3 values for the 7 joints of panda (allowed: 7 angles "
                           "in rad, in the order panda_joint1, panda_joint2, panda_joint3, "
                           "panda_joint4, panda_joint5, panda_joint6, panda_joint7)")


def test_an_unknown_robot(capsys):
    rc, out, err = run(capsys, "--robot", "kinova-gen3", "--q", "0,0,0,0,0,0,0")
    assert rc == 2 and "kinova-gen3: no such robot" in err


@pytest.mark.parametrize("name", URDF_ARMS)
def test_projection_reaches_targets_in_the_workspace(name):
    arm = build_arm(load_robot(ROBOTS / f"{name}.yaml"))
    rng = np.random.default_rng(11)
    target = np.array([0.45, 0.1, 0.5])
    q, ok = dls_project(arm, arm.random_q(rng, 300), target, iters=30)
    assert ok.mean() > 0.3, ok.mean()
    ref = PinArm(load_robot(ROBOTS / f"{name}.yaml").urdf_chain.file)
    tip = "panda_link8" if name == "panda" else "tool0"
    np.testing.assert_allclose(ref.position(tip, q[ok][:20]), np.tile(target, (min(20, ok.sum()), 1)),
                               atol=1e-4)  # dls_project: reached within tol_m
