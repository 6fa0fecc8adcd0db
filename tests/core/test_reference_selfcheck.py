"""Self-checks of the reference AMSIP implementation (amsipd.reference) against hand-computed cases.

The reference is the oracle for the fast implementation, so it is checked here only against
things worked out by hand or by an independent route (QR instead of pinv, finite differences).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from amsipd.schema.loading import load_scene
from amsipd.schema.robot_scene import Joint, Robot, SceneObject, SpecifiedPoints
from amsipd.offline import reference as ref


@pytest.fixture(scope="module")
def planar():
    return load_scene("paper-planar4")


@pytest.fixture(scope="module")
def pa10():
    return load_scene("paper-pa10")


# --------------------------------------------------------------------------- kinematics


def test_planar4_fk_straight_and_bent(planar):
    r = ref.reference_fk(planar.robot, [0.0, 0.0, 0.0, 0.0])
    assert r.shape == (5, 2)
    np.testing.assert_allclose(r, [[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]], atol=1e-15)
    r = ref.reference_fk(planar.robot, [math.pi / 2, -math.pi / 2, 0.0, math.pi / 2])
    np.testing.assert_allclose(r, [[0, 0], [0, 1], [1, 1], [2, 1], [2, 2]], atol=1e-15)


def test_pa10_fk_upright_and_shoulder_pitched(pa10):
    r = ref.reference_fk(pa10.robot, np.zeros(7))
    assert r.shape == (8, 3)
    z = [0.0, 0.317, 0.317, 0.767, 0.767, 1.247, 1.247, 1.317]
    np.testing.assert_allclose(r, [[0, 0, zk] for zk in z], atol=1e-15)
    # S2 = +90 deg turns about z_1 = +y: the upright arm falls to +x at shoulder height.
    r = ref.reference_fk(pa10.robot, [0, math.pi / 2, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(r[3], [0.45, 0, 0.317], atol=1e-15)
    np.testing.assert_allclose(r[5], [0.93, 0, 0.317], atol=1e-15)
    np.testing.assert_allclose(r[7], [1.00, 0, 0.317], atol=1e-15)


@pytest.mark.parametrize("which", ["planar", "pa10"])
def test_jacobians_match_finite_differences(which, planar, pa10):
    robot = (planar if which == "planar" else pa10).robot
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(3):
        q = rng.uniform(-2.5, 2.5, robot.n)
        for frame in range(robot.n + 1):
            jac = ref.reference_jacobian(robot, q, frame)
            assert jac.shape == (robot.m, robot.n)
            fd = np.zeros_like(jac)
            for j in range(robot.n):
                dq = np.zeros(robot.n)
                dq[j] = h
                fd[:, j] = (ref.reference_fk(robot, q + dq)[frame] - ref.reference_fk(robot, q - dq)[frame]) / (2 * h)
            np.testing.assert_allclose(jac, fd, atol=1e-8)
            assert np.all(jac[:, frame:] == 0.0)  # joints beyond the frame do not move it


# --------------------------------------------------------------------------- constants and ranks


def test_unit_ball_volumes():
    assert ref.unit_ball_volume(0) == pytest.approx(1.0, rel=1e-15)
    assert ref.unit_ball_volume(1) == pytest.approx(2.0, rel=1e-15)
    assert ref.unit_ball_volume(2) == pytest.approx(math.pi, rel=1e-15)
    assert ref.unit_ball_volume(3) == pytest.approx(4 * math.pi / 3, rel=1e-15)


def test_structural_ranks(planar, pa10):
    assert ref.structural_ranks(planar.robot) == (1, 2, 1)
    assert ref.structural_ranks(pa10.robot) == (2, 2)
    assert ref.structural_ranks(planar.robot) is ref.structural_ranks(planar.robot)  # cached


def test_rank_zero_point_is_dropped(planar):
    # A 2-link planar arm has no redundancy: N = 0, so M_1 = 0 and V_1 = 0. (A configuration
    # refuses such an arm; the oracle is checked on it directly, built without that check.)
    joint = {"position_limits_deg": [-180, 180], "velocity_limit_rad_s": 1.0}
    robot = Robot.model_construct(
        name="planar2-selfcheck", kind="planar", links_m=[1.0, 1.0], dh=None,
        joints=[Joint.model_validate({"name": f"q{i}", **joint}) for i in (1, 2)],
        amsi_points=[1],
        specified_points=SpecifiedPoints.model_validate(
            {"per_link": 2, "links": [{"from_frame": 0, "to_frame": 1}]}))
    assert ref.structural_ranks(robot) == (0,)
    out = ref.reference_index(robot, planar.scene, [0.3, 0.7])
    assert out["V"] == [0.0] and out["E"] == 0.0


# --------------------------------------------------------------------------- the AMSI by hand


def _planar_jacobian_by_hand(lengths, q, frame):
    """d r_frame / d q for a planar chain: column j = sum_{l=j..frame} L_l (-sin phi_l, cos phi_l)."""
    phi = np.cumsum(q)
    jac = np.zeros((2, len(q)))
    for j in range(frame):
        for l in range(j, frame):
            jac[:, j] += lengths[l] * np.array([-math.sin(phi[l]), math.cos(phi[l])])
    return jac


def test_planar4_volumes_by_hand(planar):
    q = np.array([0.4, 0.9, -0.7, 1.1])
    lengths = planar.robot.links_m
    j_n = _planar_jacobian_by_hand(lengths, q, 4)
    # N from a QR of J_n^T (not from a pseudo-inverse): N = I - Q Q^T.
    qmat, _ = np.linalg.qr(j_n.T)
    n_proj = np.eye(4) - qmat @ qmat.T
    # Point 1: M_1 = L_1 (-sin q1, cos q1) e_1^T N, so ||M_1|| = L_1 sqrt(N_11) and V_1 = 2 ||M_1||.
    v1 = 2.0 * lengths[0] * math.sqrt(n_proj[0, 0])
    # Point 2: full rank 2, V_2 = pi sqrt(det(M_2 M_2^T)).
    m2 = _planar_jacobian_by_hand(lengths, q, 2) @ n_proj
    v2 = math.pi * math.sqrt(np.linalg.det(m2 @ m2.T))
    # Point 3: rank 1, V_3 = 2 ||M_3||_F.
    m3 = _planar_jacobian_by_hand(lengths, q, 3) @ n_proj
    v3 = 2.0 * np.linalg.norm(m3)
    out = ref.reference_index(planar.robot, planar.scene, q)
    np.testing.assert_allclose(out["V"], [v1, v2, v3], rtol=1e-12)
    assert out["E"] == pytest.approx(v1 + v2 + v3, rel=1e-12)
    assert out["S"] == out["E"] + out["U"]


# --------------------------------------------------------------------------- potential


def test_polygon_distance_and_bands(planar):
    obj, pot = planar.scene.object, planar.scene.potential

    def a(x, penetration_only=False):
        d, inside = ref.distance_to_object(obj, x)
        return ref.point_potential(pot, d, inside, penetration_only)

    assert ref.distance_to_object(obj, [0.0, 2.0]) == (0.0, True)
    assert a([0.0, 2.0]) == -10000  # inside: v0
    assert a([0.0, 2.0], penetration_only=True) == -10000
    d, inside = ref.distance_to_object(obj, [0.0, 1.25])  # 0.15 m below the underside
    assert d == pytest.approx(0.15, abs=1e-12) and not inside
    assert a([0.0, 1.25]) == -2  # band u_2
    assert a([0.0, 1.25], penetration_only=True) == 0.0
    assert a([1.2, 0.50]) == -2  # 0.15 m below the hanging block (C-D)
    assert a([0.6, 1.0]) == -1  # 0.25 m from the block's side B-C (x = 0.85)
    assert a([0.0, 1.35]) == -10  # band u_1
    d, _ = ref.distance_to_object(obj, [0.5, 0.5])  # nearest to the corner C (0.85, 0.65)
    assert d == pytest.approx(math.hypot(0.35, 0.15), abs=1e-12)
    assert a([0.0, 0.0]) == 0.0  # far away
    # On the boundary: not strictly inside, distance 0, band u_1.
    assert ref.distance_to_object(obj, [0.0, 1.4]) == (0.0, False)
    assert a([0.0, 1.4]) == -10


def test_box_distance_and_bands(pa10):
    obj, pot = pa10.scene.object, pa10.scene.potential

    def a(x):
        d, inside = ref.distance_to_object(obj, x)
        return ref.point_potential(pot, d, inside)

    assert ref.distance_to_object(obj, [-0.7, 0.0, 0.1]) == (0.0, True)
    assert a([-0.7, 0.0, 0.1]) == -10000
    d, inside = ref.distance_to_object(obj, [-0.7, 0.0, 0.45])  # 0.15 m above the top
    assert d == pytest.approx(0.15, abs=1e-12) and not inside
    assert a([-0.7, 0.0, 0.45]) == -2
    d, _ = ref.distance_to_object(obj, [-0.3, 0.8, 0.4])  # off the corner (-0.45, 0.70, 0.30)
    assert d == pytest.approx(math.sqrt(0.15**2 + 0.1**2 + 0.1**2), abs=1e-12)
    assert ref.distance_to_object(obj, [-0.7, 0.0, 0.3]) == (0.0, False)  # on the top face
    assert a([-0.7, 0.0, 0.3]) == -10
    # A union of two boxes: outside, the distance is the nearer box's.
    two = SceneObject.model_validate(
        {"boxes": [{"min_m": [0, 0, 0], "max_m": [1, 1, 1]}, {"min_m": [2, 0, 0], "max_m": [3, 1, 1]}]}
    )
    d, inside = ref.distance_to_object(two, [1.7, 0.5, 0.5])
    assert d == pytest.approx(0.3, abs=1e-12) and not inside
    assert ref.distance_to_object(two, [2.5, 0.5, 0.5]) == (0.0, True)


def test_planar4_potential_upright_arm(planar):
    # Arm straight up along x = 0: link 2 has y = 1.05..1.95, link 3 y = 2.05..2.95, the underside
    # is at y = 1.40 and the top at 3.00. Inside: 5 points of link 2 (1.45..1.95) + 10 of link 3;
    # below: 1.35 (d 0.05, v1), 1.25 (0.15, v2), 1.15 (0.25, v3), 1.05 (0.35, 0); link 1 is
    # 0.45 m or more away; link 4 (penetration only) is above the object.
    out = ref.reference_index(planar.robot, planar.scene, [math.pi / 2, 0, 0, 0])
    assert out["U"] == 16 * -10000 + (-10) + (-2) + (-1)
    assert out["S"] == out["E"] + out["U"]


def test_pa10_potential_arm_over_box(pa10):
    # S1 = 180 deg, S2 = 90 deg: the arm lies along -x at z = 0.317, 0.017 m above the box top
    # (x in [-0.95, -0.45]). Forearm (x -0.474..-0.906): 10 points at d = 0.017 -> v1 each.
    # Upper arm points x = -0.45 f, f = 0.05..0.95: d = hypot(0.45 (1 - f), 0.017) =
    # 0.028, 0.070 (v1), 0.114, 0.158 (v2), 0.203, 0.248, 0.293 (v3), then >= 0.3 (0).
    # Hand link (penetration only) is outside -> 0.
    out = ref.reference_index(pa10.robot, pa10.scene, [math.pi, math.pi / 2, 0, 0, 0, 0, 0])
    assert out["U"] == 10 * -10 + (2 * -10 + 2 * -2 + 3 * -1)


def test_specified_point_fractions(planar):
    pts = ref.specified_points(planar.robot, [0.0, 0.0, 0.0, 0.0])
    assert len(pts) == 40
    np.testing.assert_allclose([p[0][0] for p in pts[:10]], [(j - 0.5) / 10 for j in range(1, 11)], atol=1e-15)
    assert [p[1] for p in pts] == [False] * 30 + [True] * 10


def test_many_is_the_loop(planar, pa10):
    rng = np.random.default_rng(3)
    for loaded in (planar, pa10):
        qs = rng.uniform(-1.5, 1.5, (4, loaded.robot.n))
        many = ref.reference_index_many(loaded.robot, loaded.scene, qs)
        assert many == [ref.reference_index(loaded.robot, loaded.scene, q) for q in qs]
        for out in many:
            assert set(out) == {"E", "U", "S", "V"}
            assert len(out["V"]) == len(loaded.robot.amsi_points)
            assert out["S"] == out["E"] + out["U"]
            assert all(v >= 0 for v in out["V"])
