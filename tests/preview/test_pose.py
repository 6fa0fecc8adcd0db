"""The preview pipeline with an oriented task (issue 28 item 4): the GA's genes over the
self-motion the task leaves, the closure onto x_d, the feed-forward of the path's angular
velocity, and a pose scene simulated end to end."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from amsipd.core.task import orientation_error_deg, pack_target, task_error
from amsipd.core.world import World, build_arm, load_world
from amsipd.offline.simulate import run
from amsipd.preview.control import PreviewController, desired, task_gains
from amsipd.preview.ga import ImaginaryArm
from amsipd.schema.robot_scene import ControlConfig

ROOT = Path(__file__).resolve().parents[2] / "config"


def pose_scene(tmp_path: Path, angle_deg: float = 80.0, end=(0.85, 1.40), speed=0.075,
               preview_s: float = 2.0) -> Path:
    """A piece of paper-planar4's path (from A towards B) with the hand's angle held at
    ``angle_deg`` (the last link points up into the workpiece's underside, tilted back so the
    wrist stays clear of it): a planar pose task, 3 rows, one free joint left."""
    data = yaml.safe_load((ROOT / "scenes" / "paper-planar4.yaml").read_text())
    data["name"] = "planar4-pose-quick"
    data["robot"] = str(ROOT / "robots" / "planar4.yaml")
    data["task"] = "pose"
    data["path"] = {"kind": "polyline", "points_m": [[0.10, 1.40], list(end)],
                    "speed_m_s": speed, "orientation": {"angle_deg": angle_deg}}
    data["preview_s"] = preview_s
    f = tmp_path / "planar4-pose-quick.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


@pytest.fixture(scope="module")
def planar_pose(tmp_path_factory):
    return load_world(str(pose_scene(tmp_path_factory.mktemp("scene"))))


def test_planar_pose_genes_are_the_free_joints_and_the_branch(planar_pose):
    """Planar pose: n - 3 joint genes and the branch; every closed shape holds the hand's
    position and angle at x_d, and genes_of gives back the genes of a closed shape."""
    arm = planar_pose.arm
    fit = ImaginaryArm(arm, planar_pose.scene)
    assert (fit.n_genes, fit.head, fit.branch_joint) == (2, 1, 2)
    x_d = planar_pose.scene.path.target(arm, 1.0)
    rng = np.random.default_rng(3)
    genes = fit.random_genes(rng, 400)
    ev = fit(genes, x_d)
    assert ev.reachable.sum() > 50
    q = ev.q[ev.reachable]
    np.testing.assert_allclose(task_error(arm, q, x_d), 0.0, atol=1e-9)
    np.testing.assert_array_equal(np.array([fit.genes_of(qi) for qi in q]), genes[ev.reachable])


def test_chain_pose_genes_are_projected_onto_the_pose(pa10):
    """A chain's genes are all n joints, projected by DLS onto x_d's every row: the projected
    shapes that count as reachable hold the position and the orientation."""
    arm = build_arm(pa10.config.robot, task="pose")
    w = World(pa10.config, arm, pa10.scene)
    fit = ImaginaryArm(arm, w.scene, dls_iters=30)
    rng = np.random.default_rng(5)
    q0 = arm.random_q(rng, 1)[0]
    from amsipd.core.task import tcp_pose

    p, R = tcp_pose(arm, q0)
    x_d = pack_target(arm, p, R)
    genes = q0 + rng.normal(0, 0.2, (64, arm.n))
    ev = fit(genes, x_d)
    assert ev.reachable.sum() > 32
    ok = ev.q[ev.reachable]
    assert np.max(np.linalg.norm(task_error(arm, ok, x_d)[:, :3], axis=-1)) < 1e-4
    assert np.max(orientation_error_deg(arm, ok, x_d)) < 0.01


def test_orientation_gain_acts_on_the_orientation_rows_only(planar_pose):
    arm = planar_pose.arm
    k = task_gains(arm, ControlConfig(kp_per_s=30.0, kp_rot_per_s=7.0))
    assert k.tolist() == [30.0, 30.0, 7.0]


def test_feed_forward_carries_the_paths_turn(tmp_path):
    """desired(): a waypoint path that turns the hand's angle gives the secant angular
    velocity on the angle row, and the law tracks it with no lag in the orientation (held within
    a small fraction of a degree while the angle sweeps 20 degrees)."""
    data = yaml.safe_load(pose_scene(tmp_path).read_text())
    data["path"] = {"kind": "waypoints", "speed_m_s": 0.075, "waypoints": [
        {"position_m": [0.10, 1.40], "angle_deg": 80.0},
        {"position_m": [0.40, 1.40], "angle_deg": 100.0}]}
    f = tmp_path / "turn.yaml"
    f.write_text(yaml.safe_dump(data))
    w = load_world(str(f))
    arm, path = w.arm, w.scene.path
    dt = 1 / 33
    x0, xdot = desired(arm, path, np.array([1.0, 1.0 + dt]), dt)
    turn_rad_s = np.radians(20.0) / path.duration_s
    assert xdot[2] == pytest.approx(turn_rad_s, rel=1e-9)
    assert x0[2] == pytest.approx(np.radians(80.0) + turn_rad_s * 1.0, rel=1e-9)
    # track the path with the law alone (no pull to a shape): orientation within 0.01 degree
    from amsipd.preview.pipeline import start_configuration

    q = start_configuration(w, 0)
    ctl = PreviewController(arm, w.scene, w.config.scene.control.model_copy(update={"kv_per_s": 0.0}))
    worst = 0.0
    for k in range(int(path.duration_s / dt)):
        t = k * dt
        x, xd = desired(arm, path, np.array([t, t + dt]), dt)
        cmd = ctl.command(q, x, xd, q, dt)
        worst = max(worst, cmd.error_deg)
        q = arm.integrate(q, cmd.qdot, dt)
    assert worst < 0.01


def test_planar_pose_scene_runs_end_to_end(planar_pose):
    """amsipd simulate's loop on a quick planar pose scene: the TCP within 0.5 mm of the path,
    the hand's angle within 0.1 degree, S of the actual arm > 0 throughout, no collision, and
    the GA at the maximum of the one-dimensional self-motion (the global scan every 33 frames)."""
    tr = run(planar_pose, "ga", scan_every=33, seed=1)
    arm, path = planar_pose.arm, planar_pose.scene.path
    pos = np.linalg.norm(tr.x - tr.xd, axis=1)
    rot = orientation_error_deg(arm, tr.q, path.target(arm, tr.t))
    assert pos.max() <= 5e-4, pos.max()
    assert rot.max() <= 0.1, rot.max()
    assert tr.S.min() > 0.0, tr.S.min()
    assert np.all(tr.body_clear_m > 0) and np.all(tr.hand_clear_m >= 0)
    frames = np.flatnonzero(np.isfinite(tr.S_max) & (tr.S_max > 0))
    assert frames.size >= 5
    ratio = tr.S_ga[frames] / tr.S_max[frames]
    assert np.quantile(ratio, 0.05) >= 0.99, ratio


def test_held_orientation_is_packed_once_and_gives_what_desired_gives(planar_pose, pa10):
    """PreviewController.desired (the control thread's): on a path that holds its orientation,
    the same x_d and feed-forward as desired()'s general secant; on a path that turns, desired
    itself."""
    arm = build_arm(pa10.config.robot, task="axis")
    from amsipd.core.model import HandPath
    from amsipd.schema.robot_scene import PathConfig

    line = pa10.config.scene.path.model_dump(exclude_none=True)
    held = HandPath.from_config(PathConfig(**line, axis=[0.3, 0.0, -1.0]))
    for a, path in ((planar_pose.arm, planar_pose.scene.path), (arm, held)):
        ctl = PreviewController(a, planar_pose.scene if a.m == 2 else pa10.scene, ControlConfig())
        for t in (0.0, 1.3, 7.9):
            ts = np.array([t, t + 0.002])
            x0, v0 = desired(a, path, ts, 0.002)
            x1, v1 = ctl.desired(path, ts, 0.002)
            np.testing.assert_allclose(x1, x0, rtol=0, atol=1e-15)
            np.testing.assert_allclose(v1, v0, rtol=0, atol=1e-9)
        assert ctl._held[0] is path and ctl._held[1] is not None


# paper-planar4-pose on A-B, 2.1 s before corner B: the free joint q1 and the elbow's branch
# (the sign of q3) of the shape the daemon's run held there (its log at t = 7.6 s)
PLANAR_POSE_T_S, PLANAR_POSE_Q1, PLANAR_POSE_BRANCH = 7.6, 2.937, -1


def _planar_pose_near_b():
    from amsipd.core.closure import planar_pose_close

    w = load_world("paper-planar4-pose")
    arm, sc = w.arm, w.scene
    q, ok = planar_pose_close(arm, sc.path.target(arm, PLANAR_POSE_T_S),
                              np.array([PLANAR_POSE_Q1]), PLANAR_POSE_BRANCH)
    assert ok
    return w, np.asarray(q, float)


def test_the_task_bringing_a_body_point_nearer_does_not_hold_the_arm():
    """paper-planar4-pose towards corner B: the hand's pose fixes the wrist, and link 3's last
    specified points come nearer the block's corner with the path, within clearance_m + margin
    (0.305 m), whichever way the free joint turns. The daemon holds the arm on an unsafe command
    (and the path clock then waits for it), so such a command must count as safe while the
    task's own motion, not the null space, brings the point nearer and it keeps out of the
    nearest band. Before, `amsipd run --config config/planar4_pose_sim.yaml` stopped with exit 8
    at path time 8.17 s, the hand held still on the path 20 mm behind r_d (x = 0.693 m)."""
    from amsipd.core.index import clearance
    from amsipd.core.kinematics import hand

    w, q = _planar_pose_near_b()
    arm, sc = w.arm, w.scene
    ctl = PreviewController(arm, sc, w.config.scene.control)
    t, dt = PLANAR_POSE_T_S, 0.01
    closest, worst_m = np.inf, 0.0
    for _ in range(200):  # to t = 9.6 s, 10 mm before B
        x_d, xdot = ctl.desired(sc.path, np.array([t, t + dt]), dt)
        cmd = ctl.command(q, x_d, xdot, q, dt)
        assert cmd.safe, f"held at t = {t:.2f} s, the hand at x = {hand(arm, q)[0]:.4f} m"
        q = arm.integrate(q, cmd.qdot, dt)
        t += dt
        worst_m = max(worst_m, cmd.error_m)
        closest = min(closest, float(clearance(arm, sc, q)[0]))
    assert hand(arm, q)[0] > 0.80  # past the x = 0.693 m where the daemon's hand stood
    assert worst_m < 5e-4  # the run's acceptance: 0.5 mm
    assert closest < ctl.min_clear_m  # the path really brought a body point within it ...
    assert closest > sc.dh_m  # ... and no further than the scene's geometry does (0.299 m)


@pytest.mark.parametrize("gap_m,safe", [(0.0003, False), (0.0103, True)])
def test_the_task_may_not_carry_a_body_point_into_the_nearest_band(gap_m, safe):
    """The other side of the rule above: a square gap_m + dh to the right of link 3's last
    specified point, the TCP sent right at 0.3 m/s (3 mm a step, more than the free joint can
    take the point away): with 10 mm to spare the command is safe, with 0.3 mm (it would enter
    the nearest band) it is not, and the daemon holds the arm."""
    from amsipd.core.index import clearance
    from amsipd.core.kinematics import specified_points
    from amsipd.core.model import Workpiece

    w, q = _planar_pose_near_b()
    arm, sc = w.arm, w.scene
    pts = specified_points(arm, q[None])[0, :, :2]
    body = pts[: 3 * arm.per_link]  # links 1-3 (the hand link only counts penetration)
    near = body[np.argmax(body[:, 0])]  # link 3's last point, the body's rightmost
    x0 = near[0] + sc.dh_m + gap_m
    square = np.array([[x0, near[1] - 0.05], [x0 + 0.2, near[1] - 0.05],
                       [x0 + 0.2, near[1] + 0.05], [x0, near[1] + 0.05]])
    scene = sc.with_workpiece(Workpiece.of_polygon(square, sc.dh_m, len(sc.v), 0.0))
    assert float(clearance(arm, scene, q)[0]) == pytest.approx(sc.dh_m + gap_m, abs=1e-9)
    ctl = PreviewController(arm, scene, w.config.scene.control)
    x_d = sc.path.target(arm, PLANAR_POSE_T_S)
    cmd = ctl.command(q, x_d, np.array([0.3, 0.0, 0.0]), q, 0.01)
    assert cmd.null_scale == 0.0  # the null space could not keep the clearance
    assert cmd.safe is safe
    assert cmd.safe == ctl.command_numpy(q, x_d, np.array([0.3, 0.0, 0.0]), q, 0.01).safe
