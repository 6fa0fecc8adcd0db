"""The task kinds (issue 28, amsipd.core.task): the rows' Jacobian against finite differences of
the error for each kind (with and without a tool), the feed-forward against the target's own
motion, the closures landing on their targets, the index in the task's null space against its
SVD definition, m >= n refused, and the position task left as it was."""

from __future__ import annotations

import numpy as np
import pytest

from amsipd.core import task as T
from amsipd.core.closure import (dls_project, dls_project_evaluate, planar_close, planar_close_task,
                                 planar_pose_close)
from amsipd.core.index import _amsi_svd, evaluate
from amsipd.core.rotations import so3_exp
from amsipd.core.world import build_arm, load_world
from amsipd.schema.loading import load_robot, resolve

SPATIAL_TOOL = ((0.02, -0.03, 0.12), (10.0, 20.0, 30.0))
PLANAR_TOOL = ((0.15, 0.05, 0.0), (0.0, 0.0, 25.0))
CASES = [(r, k, t) for r in ("pa10", "panda", "iiwa14") for k in ("position", "axis", "pose")
         for t in (None, SPATIAL_TOOL)] + \
        [("planar4", k, t) for k in ("position", "pose") for t in (None, PLANAR_TOOL)]


def arm_of(robot, kind, tool):
    return build_arm(load_robot(resolve(robot, "robot")), tool, kind)


def ids(case):
    return f"{case[0]}-{case[1]}-{'tool' if case[2] else 'tip'}"


@pytest.fixture(scope="module", params=CASES, ids=ids)
def arm(request):
    return arm_of(*request.param)


def on_target(arm, q):
    """x_d of the TCP's own pose at q."""
    p, R = T.tcp_pose(arm, q)
    return T.pack_target(arm, p[..., : arm.m], R)


def test_jacobian_is_minus_the_errors_derivative(arm):
    q = arm.random_q(np.random.default_rng(7), 40)
    x_d = on_target(arm, q)
    assert np.abs(T.task_error(arm, q, x_d)).max() < 1e-12
    J = T.task_jacobian(arm, q, x_d)
    h = 1e-6
    fd = np.empty_like(J)
    for j in range(arm.n):
        dq = np.zeros(arm.n)
        dq[j] = h
        fd[..., j] = -(T.task_error(arm, q + dq, x_d) - T.task_error(arm, q - dq, x_d)) / (2 * h)
    assert J.shape == q.shape[:1] + (arm.task_m, arm.n)
    assert np.abs(fd - J).max() < 1e-7
    # the index's rows (no target: the TCP's own axis) span the same rows where the task is met
    Jo = T.task_jacobian(arm, q)
    assert np.abs(Jo - J).max() < 1e-12


def test_errors_are_the_rotation_and_the_position(arm):
    """A target moved by a known rotation and translation gives that error (pose: exactly the
    rotation vector; axis: the angle between the axes; planar: the angle)."""
    rng = np.random.default_rng(8)
    q = arm.random_q(rng, 20)
    p, R = T.tcp_pose(arm, q)
    dp = rng.normal(size=(20, arm.m)) * 0.01
    if arm.m == 3:
        w = rng.normal(size=(20, 3)) * 0.2
    else:
        w = np.zeros((20, 3))
        w[:, 2] = rng.uniform(-1, 1, 20)
    x_d = T.pack_target(arm, p[:, : arm.m] + dp, so3_exp(w) @ R)
    e = T.task_error(arm, q, x_d)
    pos, rot = T.task_errors(arm, q, x_d)
    np.testing.assert_allclose(e[:, : arm.m], dp, atol=1e-12)
    np.testing.assert_allclose(pos, np.linalg.norm(dp, axis=1), atol=1e-12)
    if arm.task_kind == "pose" and arm.m == 3:
        np.testing.assert_allclose(e[:, 3:], w, atol=1e-10)
    elif arm.task_kind == "pose":
        np.testing.assert_allclose(e[:, 2], w[:, 2], atol=1e-12)
    elif arm.task_kind == "axis":
        a, a_d = R[:, :, 2], (so3_exp(w) @ R)[:, :, 2]
        angle = np.arccos(np.clip(np.sum(a * a_d, axis=1), -1, 1))
        np.testing.assert_allclose(rot, angle, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(e[:, 3:], axis=1), angle, atol=1e-9)
    else:
        assert np.all(rot == 0)
    if arm.task_kind != "position":
        np.testing.assert_allclose(T.orientation_error_deg(arm, q, x_d), np.degrees(rot))


def test_feed_forward_is_the_targets_rate(arm):
    """d e_t/dt with q held and the target moving at (v, omega) is pack_velocity's xdot_d."""
    rng = np.random.default_rng(9)
    q = arm.random_q(rng, 10)
    p, R = T.tcp_pose(arm, q)
    p = p[:, : arm.m]
    v = rng.normal(size=(10, arm.m))
    w = rng.normal(size=(10, 3)) if arm.m == 3 else np.c_[np.zeros((10, 2)), rng.normal(size=10)]
    h = 1e-6

    def x_at(t):
        return T.pack_target(arm, p + v * t, so3_exp(w * t) @ R)

    rate = (T.task_error(arm, q, x_at(h)) - T.task_error(arm, q, x_at(-h))) / (2 * h)
    ff = T.pack_velocity(arm, v, w, x_at(0.0))
    assert ff.shape == (10, arm.task_m)
    np.testing.assert_allclose(ff, rate, atol=1e-7)


def test_dls_lands_on_the_target(arm):
    """The DLS closure on all the task's rows from near a shape reaches that shape's pose; what
    it calls reachable meets the tolerances."""
    rng = np.random.default_rng(10)
    q_true = arm.random_q(rng, 200)
    x_d = on_target(arm, q_true)
    q0 = np.clip(q_true + rng.normal(scale=0.2, size=q_true.shape), arm.lower_rad, arm.upper_rad)
    q, ok = dls_project(arm, q0, x_d, iters=60)
    pos, rot = T.task_errors(arm, q, x_d)
    assert ok.mean() > 0.9
    assert pos[ok].max() < 1e-4 and rot[ok].max() < 1e-4
    assert np.all((q >= arm.lower_rad - 1e-12) & (q <= arm.upper_rad + 1e-12))
    far = T.pack_target(arm, np.full((1, arm.m), 10.0), T.tcp_pose(arm, q_true[:1])[1])
    assert not dls_project(arm, q0[:1], far, iters=20)[1].any()


def test_the_one_pass_projection_and_index_are_the_two_calls(arm):
    """dls_project_evaluate (the GA's fitness of a chain: one compiled pass, the index from the
    projection's last frames) gives the numbers of dls_project then evaluate, to the bit: the
    shapes that reach the target and those that do not (E = V = 0), and a non-finite shape
    (the two calls, NaN)."""
    scene = load_world("paper-planar4" if arm.m == 2 else "paper-pa10").scene
    rng = np.random.default_rng(14)
    q_true = arm.random_q(rng, 1)
    x_d = on_target(arm, q_true)[0]
    q0 = np.clip(q_true + rng.normal(scale=0.3, size=(300, arm.n)), arm.lower_rad, arm.upper_rad)
    reached = []
    for genes in (q0, np.r_[q0[:5], np.full((1, arm.n), np.nan)]):
        q, ok, idx = dls_project_evaluate(arm, scene, genes, x_d, iters=4)
        q2, ok2 = dls_project(arm, genes, x_d, iters=4)
        idx2 = evaluate(arm, scene, q2, reachable=ok2)
        np.testing.assert_array_equal(q, q2)
        np.testing.assert_array_equal(ok, ok2)
        for a, b in ((idx.E, idx2.E), (idx.U, idx2.U), (idx.S, idx2.S), (idx.V, idx2.V)):
            np.testing.assert_array_equal(a, b)
        reached.append(ok.mean())
    assert 0.0 < reached[0] < 1.0  # both kinds of shape were there


@pytest.mark.parametrize("tool", [None, PLANAR_TOOL], ids=["tip", "tool"])
def test_planar_pose_closure_lands_on_the_pose_both_branches(tool):
    arm = arm_of("planar4", "pose", tool)
    rng = np.random.default_rng(11)
    q_true = arm.random_q(rng, 500)
    x_d = on_target(arm, q_true)
    q, ok = planar_pose_close(arm, x_d, q_true[:, :1], np.sign(q_true[:, 2]))
    assert ok.all()
    np.testing.assert_allclose(np.cos(q - q_true), 1.0, atol=1e-10)  # the same shape
    other, ok2 = planar_pose_close(arm, x_d, q_true[:, :1], -np.sign(q_true[:, 2]))
    pos, rot = T.task_errors(arm, other[ok2], x_d[ok2])
    assert ok2.mean() > 0.5 and pos.max() < 1e-9 and rot.max() < 1e-9  # the other elbow lands too
    assert np.array_equal(planar_close_task(arm, x_d, q_true[:, :1], 1.0)[0],
                          planar_pose_close(arm, x_d, q_true[:, :1], 1.0)[0])
    far = planar_pose_close(arm, np.array([5.0, 0.0, 0.0]), q_true[:1, :1], 1.0)[1]
    assert not far.any()


def test_planar_position_closure_with_a_tool_lands_on_the_tcp():
    arm = arm_of("planar4", "position", PLANAR_TOOL)
    rng = np.random.default_rng(12)
    q_true = arm.random_q(rng, 500)
    p = T.tcp_pose(arm, q_true)[0][:, :2]
    for branch in (1.0, -1.0):
        q, ok = planar_close(arm, p, q_true[:, :2], branch)
        assert ok.mean() > 0.3
        np.testing.assert_allclose(T.tcp_pose(arm, q[ok])[0][:, :2], p[ok], atol=1e-10)


def test_index_is_its_definition_in_the_tasks_null_space(arm):
    """E of the compiled kernel (Gram matrices, the 6 x 6 Cholesky for pose) equals the SVD of
    M_i = J_i (I - J_t^+ J_t) (eqs. 6, 13-17)."""
    scene = load_world("paper-planar4" if arm.m == 2 else "paper-pa10").scene
    q = arm.random_q(np.random.default_rng(13), 300)
    idx = evaluate(arm, scene, q)
    E, V = _amsi_svd(arm, q)
    np.testing.assert_allclose(idx.E, E, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(idx.V, V, rtol=1e-7, atol=1e-12)


def test_pose_ranks_are_the_self_motions():
    """With the whole pose held, the PA10's and the iiwa's wrist centres cannot move (p = 0,
    dropped) and the elbow keeps one direction (p = 1); position: (2, 2) as before."""
    for name in ("pa10", "iiwa14"):
        assert arm_of(name, "position", None).ranks.tolist() == [2, 2]
        pose = arm_of(name, "pose", None)
        assert pose.ranks.tolist() == [1] and pose.amsi_frames.tolist() == [3]
    assert arm_of("planar4", "pose", None).ranks.tolist() == [1, 1]


def test_a_task_without_redundancy_is_refused(tmp_path):
    (tmp_path / "planar3.yaml").write_text(
        "name: planar3\nkind: planar\nlinks_m: [1.0, 1.0, 1.0]\njoints:\n"
        + "".join(f"  - {{name: q{k}, position_limits_deg: [-180, 180], velocity_limit_rad_s: 1.0}}\n"
                  for k in (1, 2, 3))
        + "amsi_points: [1, 2]\nspecified_points:\n  per_link: 10\n  links:\n"
          "    - {from_frame: 0, to_frame: 1}\n    - {from_frame: 1, to_frame: 2}\n"
          "    - {from_frame: 2, to_frame: 3, penetration_only: true}\n")
    robot = load_robot(tmp_path / "planar3.yaml")
    assert build_arm(robot).task_m == 2
    with pytest.raises(ValueError, match=r"m = 3 task rows for n = 3 joints"):
        build_arm(robot, task="pose")
    with pytest.raises(ValueError, match="axis needs a spatial arm"):
        build_arm(load_robot(resolve("planar4", "robot")), task="axis")
    with pytest.raises(ValueError, match="roll = pitch = 0"):
        build_arm(load_robot(resolve("planar4", "robot")), ((0.1, 0, 0), (5, 0, 0)))


@pytest.mark.parametrize("robot", ["planar4", "pa10", "panda"])
def test_the_position_task_is_todays_arm(robot):
    """No tool, or a zero one, and the position task: the arrays the arm had before issue 28
    (a DH arm stays DH), so every position-only figure stays to the digit."""
    r = load_robot(resolve(robot, "robot"))
    today = build_arm(r)
    for arm in (build_arm(r, None, "position"), build_arm(r, ((0, 0, 0), (0, 0, 0)))):
        assert arm.task_kind == "position" and arm.task_m == arm.m == arm.target_w
        assert arm.tool is None and (arm.origin_rot is None) == (robot != "panda")
        for a, b in zip(arm.chain, today.chain):
            assert np.array_equal(a, b)
        assert np.array_equal(arm.ranks, today.ranks)
    q = today.random_q(np.random.default_rng(14), 50)
    x = T.tcp_pose(today, q)[0][:, : today.m]
    np.testing.assert_array_equal(T.pack_target(today, x), x)
    np.testing.assert_array_equal(T.task_error(today, q, x), 0.0)


def pose_world(scene: str):
    import dataclasses

    w = load_world(scene)
    return dataclasses.replace(w, arm=build_arm(w.config.robot, None, "pose"))


def test_the_path_check_and_the_scan_take_pose_targets(monkeypatch):
    """A planar pose the position alone would allow but the hand's angle does not (the wrist
    beyond the first three links' reach) is named; the one beside it is not; the scan's best
    shape meets its pose."""
    from amsipd.core import checks
    from amsipd.core.scan import scan

    world = pose_world("paper-planar4")
    ok_pose = np.array([3.5, 0.0, 0.0])  # the hand pointing away from the base: wrist at 2.5 m
    bad_pose = np.array([3.5, 0.0, np.pi])  # pointing back at the base: wrist at 4.5 m
    monkeypatch.setattr(checks, "path_samples",
                        lambda w: (np.array([0.0, 1.0]), np.stack([ok_pose, bad_pose])))
    assert [t for t, _ in checks.unreachable_path_points(world)] == [1.0]
    line = checks.path_problems(world, "scene.yaml")[0]
    assert "meet its pose task" in line and "t = 1.00 s (3.500, 0.000) m" in line
    res = scan(world, [1.2, 1.0, 0.3], grid=61)
    pos, rot = T.task_errors(world.arm, res.q, [1.2, 1.0, 0.3])
    assert pos < 1e-9 and rot < 1e-9 and np.isfinite(res.S_max)


def test_the_chain_scan_meets_the_pose():
    from amsipd.core.scan import scan

    world = pose_world("paper-pa10")
    q_true = np.array([0.3, 0.5, -0.2, 1.2, 0.4, -0.6, 0.2])
    x_d = on_target(world.arm, q_true)
    res = scan(world, x_d, grid=300, seed=2)
    pos, rot = T.task_errors(world.arm, res.q, x_d)
    assert pos < 1e-4 and rot < 1e-4
