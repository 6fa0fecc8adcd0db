import numpy as np
import pytest

from amsipd.core.closure import dls_project, planar_close
from amsipd.core.kinematics import frames, hand, jacobian, null_projector, specified_points


@pytest.mark.parametrize("world", ["planar", "pa10"])
def test_jacobians_match_finite_differences(world, request, rng):
    w = request.getfixturevalue(world)
    arm = w.arm
    q = arm.random_q(rng, 20)
    eps = 1e-6
    for frame in list(arm.amsi_frames) + [arm.n]:
        J = jacobian(arm, q, int(frame))
        num = np.empty_like(J)
        for j in range(arm.n):
            dq = np.zeros(arm.n)
            dq[j] = eps
            num[..., j] = (frames(arm, q + dq)[..., frame, :] - frames(arm, q - dq)[..., frame, :]) / (2 * eps)
        np.testing.assert_allclose(J, num, atol=1e-8)


def test_planar_fk_straight_and_bent(planar):
    arm = planar.arm
    np.testing.assert_allclose(hand(arm, np.zeros(4)), [4.0, 0.0], atol=1e-15)
    o = frames(arm, np.array([np.pi / 2, -np.pi / 2, 0.0, np.pi / 2]))
    np.testing.assert_allclose(o, [[0, 0], [0, 1], [1, 1], [2, 1], [2, 2]], atol=1e-12)


def test_pa10_upright_at_zero(pa10):
    o = frames(pa10.arm, np.zeros(7))
    np.testing.assert_allclose(o[:, 2], [0, 0.317, 0.317, 0.767, 0.767, 1.247, 1.247, 1.317], atol=1e-12)
    np.testing.assert_allclose(o[:, :2], 0.0, atol=1e-12)


def test_batched_shapes(pa10, rng):
    q = pa10.arm.random_q(rng, 6).reshape(2, 3, 7)
    assert frames(pa10.arm, q).shape == (2, 3, 8, 3)
    assert jacobian(pa10.arm, q, 7).shape == (2, 3, 3, 7)
    assert specified_points(pa10.arm, q).shape == (2, 3, 30, 3)
    with pytest.raises(ValueError, match=r"needs \(\.\.\., 7\)"):
        frames(pa10.arm, np.zeros(4))


def test_null_projector_does_not_move_hand(pa10, rng):
    q = pa10.arm.random_q(rng, 50)
    JN = jacobian(pa10.arm, q, 7) @ null_projector(pa10.arm, q)
    assert np.abs(JN).max() < 1e-12


def test_planar_closure_puts_hand_on_target_both_branches(planar, rng):
    arm = planar.arm
    head = rng.uniform(-np.pi, np.pi, (500, 2))
    target = np.array([0.85, 0.65])
    for branch in (1.0, -1.0):
        q, ok = planar_close(arm, target, head, branch)
        assert ok.mean() > 0.2
        np.testing.assert_allclose(hand(arm, q[ok]), np.broadcast_to(target, (ok.sum(), 2)), atol=1e-12)
        assert np.all(np.sign(q[ok, 3]) == branch)
    far = planar_close(arm, np.array([10.0, 0.0]), head, 1.0)[1]
    assert not far.any()


def test_dls_projection_reaches(pa10, rng):
    arm = pa10.arm
    target = np.array([-0.7, 0.0, 0.7])
    q, ok = dls_project(arm, arm.random_q(rng, 300), target, iters=30)
    assert ok.mean() > 0.5
    assert np.abs(hand(arm, q[ok]) - target).max() < 1e-4
    assert np.all((q >= arm.lower_rad) & (q <= arm.upper_rad))
    q, ok = dls_project(arm, arm.random_q(rng, 20), np.array([3.0, 0.0, 0.7]))
    assert not ok.any()
