"""The URDF arms' kinematics against Pinocchio, the field's reference (issue 18, acceptance 1):
the hand position and its position Jacobian at 1000 random shapes within the joint limits, and
every named point; the PA10's URDF against its DH model."""

from __future__ import annotations

import numpy as np
import pytest

from amsipd.core.kinematics import frames, jacobian
from amsipd.core.world import build_arm
from amsipd.schema.loading import load_robot
from helpers.urdf import ROBOTS, URDF_ARMS, PinArm, pa10_urdf_yaml

TOL = 1e-9
SHAPES = 1000


@pytest.fixture(scope="module", params=URDF_ARMS)
def shipped(request):
    robot = load_robot(ROBOTS / f"{request.param}.yaml")
    return robot, build_arm(robot)


def test_hand_and_jacobian_match_pinocchio(shipped):
    robot, arm = shipped
    q = arm.random_q(np.random.default_rng(18), SHAPES)
    ref = PinArm(robot.urdf_chain.file)
    hand = frames(arm, q)[:, -1]
    J = jacobian(arm, q, arm.n)
    dh = np.abs(hand - ref.position(robot.tip_link, q)).max()
    dj = np.abs(J - ref.jacobian(robot.tip_link, q)).max()
    print(f"{arm.name}: {SHAPES} shapes, hand max |diff| {dh:.2e} m, Jacobian {dj:.2e} m/rad")
    assert dh <= TOL and dj <= TOL


def test_every_named_point_and_its_jacobian_match_pinocchio(shipped):
    robot, arm = shipped
    q = arm.random_q(np.random.default_rng(19), 200)
    ref = PinArm(robot.urdf_chain.file)
    o = frames(arm, q)
    assert len(arm.named_frames) >= arm.n
    for link, k in arm.named_frames:
        assert np.abs(o[:, k] - ref.position(link, q)).max() <= TOL, link
        assert np.abs(jacobian(arm, q, k) - ref.jacobian(link, q)).max() <= TOL, link


def test_the_limits_are_the_urdfs(shipped):
    robot, arm = shipped
    m = PinArm(robot.urdf_chain.file).model
    np.testing.assert_array_equal(arm.lower_rad, m.lowerPositionLimit[: arm.n])
    np.testing.assert_array_equal(arm.upper_rad, m.upperPositionLimit[: arm.n])
    np.testing.assert_array_equal(arm.vmax_rad_s, m.velocityLimit[: arm.n])


def test_pa10_urdf_is_the_dh_model(tmp_path, pa10):
    dh = pa10.arm
    robot = load_robot(pa10_urdf_yaml(tmp_path))
    arm = build_arm(robot)
    q = dh.random_q(np.random.default_rng(26), SHAPES)
    d_frames = np.abs(frames(arm, q) - frames(dh, q)).max()
    d_jac = max(np.abs(jacobian(arm, q, k) - jacobian(dh, q, k)).max() for k in range(dh.n + 1))
    print(f"pa10.urdf vs DH: frames {d_frames:.2e} m, Jacobians {d_jac:.2e} m/rad")
    assert d_frames <= TOL and d_jac <= TOL
    np.testing.assert_allclose(arm.lower_rad, dh.lower_rad, rtol=0, atol=1e-15)
    np.testing.assert_allclose(arm.upper_rad, dh.upper_rad, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(arm.vmax_rad_s, dh.vmax_rad_s)
    # the same points of the index: frames, ranks, segments
    np.testing.assert_array_equal(arm.amsi_frames, dh.amsi_frames)
    np.testing.assert_array_equal(arm.ranks, dh.ranks)
    np.testing.assert_array_equal(arm.seg_from, dh.seg_from)
    np.testing.assert_array_equal(arm.seg_to, dh.seg_to)
    # and Pinocchio reads the same URDF as the DH model
    ref = PinArm(robot.urdf_chain.file)
    assert np.abs(ref.position("hand", q[:200]) - frames(dh, q[:200])[:, -1]).max() <= TOL


def test_pa10_urdf_gives_the_dh_index_and_clearance(tmp_path, pa10):
    """The whole index (E, U, S, V_i) and the safety layer's clearance run the general chain's
    code for the URDF and the DH code for the table: the same numbers on the PA10's scene."""
    from amsipd.core.index import clearance, evaluate

    dh = pa10.arm
    arm = build_arm(load_robot(pa10_urdf_yaml(tmp_path)))
    q = dh.random_q(np.random.default_rng(27), 2000)
    a, b = evaluate(arm, pa10.scene, q), evaluate(dh, pa10.scene, q)
    for name in ("E", "U", "S"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-12,
                                   err_msg=name)
    assert np.any(b.U < 0) and np.any(b.U == 0)  # shapes in the bands and out of them
    for x, y in zip(clearance(arm, pa10.scene, q), clearance(dh, pa10.scene, q)):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
