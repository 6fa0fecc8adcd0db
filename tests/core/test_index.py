import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from amsipd.core.index import evaluate
from amsipd.core.model import ball_volume
from amsipd.offline.reference import reference_index


def test_ball_volumes():
    assert ball_volume(1) == pytest.approx(2.0, rel=1e-15)
    assert ball_volume(2) == pytest.approx(math.pi, rel=1e-15)
    assert ball_volume(3) == pytest.approx(4 * math.pi / 3, rel=1e-15)


def test_structural_ranks(planar, pa10):
    assert planar.arm.ranks.tolist() == [1, 2, 1]
    assert planar.arm.amsi_frames.tolist() == [1, 2, 3]
    assert pa10.arm.ranks.tolist() == [2, 2]


def _close(a, b, rel=1e-9, abs_=1e-12):
    return abs(a - b) <= max(rel * abs(b), abs_)


@pytest.mark.parametrize("world", ["planar", "pa10"])
def test_agrees_with_reference(world, request, rng):
    w = request.getfixturevalue(world)
    q = w.arm.random_q(rng, 150)
    res = evaluate(w.arm, w.scene, q)
    for i in range(len(q)):
        ref = reference_index(w.config.robot, w.config.scene, q[i])
        for key in "EUS":
            assert _close(float(getattr(res, key)[i]), ref[key]), (key, q[i], ref)
        for v, rv in zip(res.V[i], ref["V"]):
            assert _close(float(v), rv)


def test_agrees_with_reference_near_the_object(planar, rng):
    """Configurations with the hand on the path: many specified points sit in the bands and near
    band boundaries, where the band grid falls back to exact distances."""
    from amsipd.core.closure import planar_close

    arm, sc = planar.arm, planar.scene
    targets = sc.path.at_arclength(rng.uniform(0, sc.path.length_m, 200))
    q, ok = planar_close(arm, targets, rng.uniform(-np.pi, np.pi, (200, 2)), rng.choice([-1.0, 1.0], 200))
    q = q[ok]
    res = evaluate(arm, sc, q)
    assert np.count_nonzero((res.U < 0) & (res.U > -10000)) > 10  # the bands are exercised
    for i in range(len(q)):
        ref = reference_index(planar.config.robot, planar.config.scene, q[i])
        assert _close(float(res.U[i]), ref["U"]) and _close(float(res.E[i]), ref["E"])


def test_batched_equals_one_by_one(pa10, rng):
    q = pa10.arm.random_q(rng, 40)
    res = evaluate(pa10.arm, pa10.scene, q)
    for i in range(len(q)):
        one = evaluate(pa10.arm, pa10.scene, q[i])
        assert one.S.shape == ()
        assert float(one.S) == float(res.S[i]) and float(one.E) == float(res.E[i])
    grid = evaluate(pa10.arm, pa10.scene, q.reshape(4, 10, 7))
    np.testing.assert_array_equal(grid.S.reshape(-1), res.S)


@settings(max_examples=60, deadline=None)
@given(q=st.lists(st.floats(-math.pi, math.pi), min_size=4, max_size=4),
       theta=st.floats(-math.pi, math.pi))
def test_amsi_invariant_to_base_rotation(planar, q, theta):
    """Away from singular hands (where pinv itself is discontinuous), E depends only on the
    relative angles."""
    q = np.array(q)
    from amsipd.core.kinematics import jacobian

    assume(np.linalg.svd(jacobian(planar.arm, q, 4), compute_uv=False)[-1] > 1e-3)
    a = evaluate(planar.arm, planar.scene, q)
    b = evaluate(planar.arm, planar.scene, q + np.array([theta, 0, 0, 0]))
    assert float(b.E) == pytest.approx(float(a.E), rel=1e-9, abs=1e-12)


def test_hand_computed_planar_case(planar):
    """Arm folded into a square-ish shape: V_1 = 2 |M_1|, by pinv and SVD written out here."""
    arm = planar.arm
    q = np.array([0.4, 1.1, -0.7, 0.9])
    phi = np.cumsum(q)
    o = np.vstack([[0, 0], np.cumsum(np.c_[np.cos(phi), np.sin(phi)], axis=0)])

    def jac(k):
        J = np.zeros((2, 4))
        for j in range(k):
            d = o[k] - o[j]
            J[:, j] = [-d[1], d[0]]
        return J

    N = np.eye(4) - np.linalg.pinv(jac(4)) @ jac(4)
    V1 = 2 * np.linalg.norm(jac(1) @ N)
    V2 = math.pi * math.sqrt(np.linalg.det(jac(2) @ N @ N.T @ jac(2).T))
    V3 = 2 * np.linalg.norm(jac(3) @ N)
    res = evaluate(arm, planar.scene, q)
    np.testing.assert_allclose(res.V, [V1, V2, V3], rtol=1e-10)
    assert float(res.E) == pytest.approx(V1 + V2 + V3, rel=1e-10)


def test_potential_bands(planar):
    """Straight up: 16 points inside (v0 each), the rest of link 1 in bands 1..3 below y = 1.40.
    Link 1 has points at y = 0.05..0.95 (all beyond the bands); link 2 at 1.05..1.95: 1.05,
    1.15, 1.25, 1.35 in bands 4(out),3,2,1, the rest inside."""
    res = evaluate(planar.arm, planar.scene, np.array([math.pi / 2, 0, 0, 0]))
    assert float(res.U) == -16 * 10000 - 10 - 2 - 1


def test_unreachable_sets_E_to_zero(planar):
    q = np.array([[0.3, 0.5, -0.4, 0.2], [-1, 2, -1, 0.5]])
    res = evaluate(planar.arm, planar.scene, q, reachable=np.array([True, False]))
    assert float(res.E[1]) == 0.0 and float(res.E[0]) > 0
    assert float(res.S[1]) == float(res.U[1])


def test_singular_hand_jacobian_falls_back(planar):
    """Stretched arm: J_n has rank 1, the Gram inverse fails and the SVD path gives the result."""
    res = evaluate(planar.arm, planar.scene, np.zeros(4))
    assert np.isfinite(res.E)
    ref = reference_index(planar.config.robot, planar.config.scene, np.zeros(4))
    assert float(res.E) == pytest.approx(ref["E"], rel=1e-9)
