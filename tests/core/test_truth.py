"""The ground truth a run is judged against (amsipd.offline.truth), and the hand link judged
along its length: an object thinner than the spacing of the specified points cannot slip
between them, neither in the safety layer nor in the report."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from amsipd.core.bands import polygon_sdist_points
from amsipd.core.index import clearance, evaluate
from amsipd.core.kinematics import frames, specified_points
from amsipd.core.model import Workpiece
from amsipd.offline.truth import obstacle_clearance_m, obstacle_response, true_index
from amsipd.preview.control import PreviewController
from amsipd.schema.robot_scene import ControlConfig


def test_without_obstacles_the_truth_is_the_index(planar, rng):
    q = planar.arm.random_q(rng, 4000)
    truth = true_index(planar, np.zeros(len(q)), q)
    idx = evaluate(planar.arm, planar.scene, q)
    body, _ = clearance(planar.arm, planar.scene, q)
    np.testing.assert_allclose(truth.U, idx.U, atol=1e-12)
    np.testing.assert_allclose(truth.S, idx.S, atol=1e-12)
    np.testing.assert_allclose(truth.body_clear_m, body, atol=1e-12)
    assert (truth.U <= -10000).any()  # some random shapes enter the object: the check can fail


def _thin_obstacle_across_the_hand_link(world, q):
    """A 12 mm square centred on the hand link halfway between two specified points."""
    o = frames(world.arm, q)[:, :2]
    a, b = o[-2], o[-1]
    c = a + 0.5 * (b - a)  # the specified points sit at 0.45 and 0.55 of the link
    h = 0.006
    return np.array([[c[0] - h, c[1] - h], [c[0] + h, c[1] - h], [c[0] + h, c[1] + h], [c[0] - h, c[1] + h]])


def test_a_thin_obstacle_between_the_specified_points_is_a_collision(planar):
    q = np.array([0.3, 0.8, -0.6, 0.4])
    square = _thin_obstacle_across_the_hand_link(planar, q)
    pts = specified_points(planar.arm, q[None])[0, :, :2]
    assert polygon_sdist_points(square, pts).min() > 0.02  # the points see nothing ...
    scene = planar.scene.with_workpiece(Workpiece.of_polygon(square, planar.scene.dh_m, len(planar.scene.v), 0.0))
    _, hand = clearance(planar.arm, scene, q)
    assert hand < 0  # ... the safety layer's clearance does
    world = dataclasses.replace(planar, scene=dataclasses.replace(planar.scene, obstacles=((square, 0.0, np.zeros(2)),)))
    assert true_index(world, [1.0], q[None]).hand_clear_m[0] < 0  # and so does the report
    assert obstacle_clearance_m(world, 0, [1.0], q[None])[0] > 0.02  # the specified points only


def test_the_safety_layer_keeps_the_hand_link_out_of_a_thin_obstacle(planar):
    """The null space pulls the hand link across a 12 mm square that lies between its specified
    points: the command is refused before the link reaches it (and the control thread, as the
    daemon's, holds the arm still when the safety layer finds no safe command)."""
    arm = planar.arm
    q0 = np.array([0.3, 0.8, -0.6, 0.4])
    o = frames(arm, q0)[:, :2]
    a, b = o[-2], o[-1]
    normal = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    centre = a + 0.5 * (b - a) + 0.03 * normal  # 3 cm beside the link's middle
    h = 0.006
    square = centre + np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    scene = planar.scene.with_workpiece(Workpiece.of_polygon(square, planar.scene.dh_m, len(planar.scene.v), 0.0))
    ctl = PreviewController(arm, scene, ControlConfig(clearance_m=0.0, clearance_margin_m=0.0))
    r = frames(arm, q0)[-1, :2]
    # a target shape that swings the hand link through the square (the hand stays)
    q_t = q0 + np.array([0.0, 0.0, 0.6, -0.6])
    worst = np.inf
    q = q0.copy()
    refused = 0  # commands the safety layer cut, turned into an escape, or refused
    for _ in range(200):
        cmd = ctl.command(q, r, np.zeros(2), q_t, 0.01)
        refused += (not cmd.safe) or cmd.repulsing or cmd.null_scale < 1.0
        q = q + (cmd.qdot if cmd.safe else 0.0) * 0.01
        worst = min(worst, float(clearance(arm, scene, q[None])[1][0]))
    free = PreviewController(arm, scene, ControlConfig(), safety=False)
    qf, crossed = q0.copy(), np.inf
    for _ in range(200):
        qf = qf + free.command(qf, r, np.zeros(2), q_t, 0.01).qdot * 0.01
        crossed = min(crossed, float(clearance(arm, scene, qf[None])[1][0]))
    assert crossed < 0  # without the safety layer the link goes through the square
    assert worst >= 0 and refused > 0


def test_obstacle_response_times_the_imaginary_and_the_actual_arm(planar):
    """A synthetic record: the imaginary arm's shape lies across the obstacle until 0.5 s after
    it appears, the actual arm starts to move its shape 0.2 s after."""
    q_clear = np.array([0.3, 0.8, -0.6, 0.4])
    square = _thin_obstacle_across_the_hand_link(planar, q_clear)
    pts = specified_points(planar.arm, q_clear[None])[0, -3, :2]  # on the hand link
    square = pts + np.array([[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]])
    world = dataclasses.replace(planar, scene=dataclasses.replace(planar.scene, obstacles=((square, 5.0, np.zeros(2)),), preview_s=0.0))
    t = np.arange(0, 8, 1 / 33)
    q_away = q_clear + np.array([0.0, 0.0, 0.3, -0.3])
    q_d = np.where((t < 5.5)[:, None], q_clear, q_away)
    q = np.tile(q_clear, (len(t), 1))
    moving = t >= 5.2
    q[moving] += np.outer(t[moving] - 5.2, [0.0, 0.0, 0.2, -0.2])
    (r,) = obstacle_response(world, t, q, q_d)
    assert r["imaginary_hit_before"] is True
    assert r["imaginary_clear_after_s"] == pytest.approx(0.5, abs=1 / 33 + 1e-9)
    assert r["actual_shape_change_after_s"] == pytest.approx(0.2, abs=2 / 33 + 1e-9)
    assert r["actual_min_clearance_m"] < 0  # this actual arm went through it
