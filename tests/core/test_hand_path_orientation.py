"""The hand path's orientation (issue 28): R_d(t) held or slerped between waypoints, its angular
velocity in the base frame, timed waypoints' positions; position-only paths unchanged; and the
rotation helpers of amsipd.core.rotations against independent formulas."""

from __future__ import annotations

import numpy as np
import pytest

from amsipd.core import rotations as rot
from amsipd.core.model import HandPath
from amsipd.schema.loading import load_scene
from amsipd.schema.robot_scene import PathConfig


def path_of(**cfg) -> HandPath:
    return HandPath.from_config(PathConfig.model_validate(cfg))


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def quat_mul(a, b):
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def slerp(q0, q1, u):
    """The textbook quaternion slerp (the shorter arc)."""
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    th = np.arccos(min(d, 1.0))
    return (np.sin((1 - u) * th) * q0 + np.sin(u * th) * q1) / np.sin(th)


WAY = [{"position_m": [0.5, -0.3, 0.6], "rpy_deg": [180, 0, 0], "t_s": 0.0},
       {"position_m": [0.5, 0.0, 0.6], "rpy_deg": [170, 20, 45], "t_s": 4.0},
       {"position_m": [0.4, 0.1, 0.5], "rpy_deg": [-150, -30, 120], "t_s": 5.0}]


# ------------------------------------------------------------------------- rotations


def test_rpy_is_urdfs_fixed_axis_convention():
    rng = np.random.default_rng(0)
    for r, p, y in rng.uniform(-np.pi, np.pi, (20, 3)):
        np.testing.assert_allclose(rot.rpy_matrix([r, p, y]), Rz(y) @ Ry(p) @ Rx(r), atol=1e-14)


def test_quaternion_and_rotation_vector_round_trips():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    R = rot.quat_matrix(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(rot.matrix_quat(R), q, atol=1e-12)
    # so3: exp(log R) = R, also within a hair of pi and at 0
    w = rng.normal(size=(200, 3))
    w *= (rng.uniform(0, np.pi, 200) / np.linalg.norm(w, axis=1))[:, None]
    w[0] = [0, 0, 0]
    w[1] = [np.pi - 1e-9, 0, 0]
    np.testing.assert_allclose(rot.so3_exp(rot.so3_log(rot.so3_exp(w))), rot.so3_exp(w), atol=1e-9)
    np.testing.assert_allclose(rot.so3_log(rot.so3_exp(w[2:])), w[2:], atol=1e-9)
    np.testing.assert_allclose(rot.so3_exp([0, 0, 0.3]), Rz(0.3), atol=1e-15)


def test_align_takes_one_direction_to_the_other_minimally():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = -a[0]  # opposite
    b[1] = 2 * a[1]  # the same direction
    R = rot.align(a, b)
    un = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(np.einsum("kij,kj->ki", R, un(a)), un(b), atol=1e-12)
    angle = np.degrees(np.linalg.norm(rot.so3_log(R), axis=1))
    want = np.degrees(np.arccos(np.clip(np.sum(un(a) * un(b), axis=1), -1, 1)))
    np.testing.assert_allclose(angle, want, atol=1e-6)
    np.testing.assert_allclose(rot.align_z([0.0, 1.0, 0.0])[:, 2], [0, 1, 0], atol=1e-15)


# ------------------------------------------------------------------------- paths


def test_position_only_paths_compute_what_they_did():
    for name in ("paper-planar4", "paper-pa10"):
        cfg = load_scene(name).scene.path
        p = HandPath.from_config(cfg)
        assert p.rotation(1.0) is None and p.times_s is None and not p.has_orientation
        t = np.linspace(-1, p.duration_s + 1, 301)
        np.testing.assert_array_equal(p.position(t), p.at_arclength(t * p.speed_m_s))
        np.testing.assert_array_equal(p.angular_velocity(t), np.zeros((301, 3)))
        np.testing.assert_array_equal(p.time_at_arclength(t), t / p.speed_m_s)


def test_held_orientation_is_constant_and_still():
    p = path_of(kind="line", start_m=[0.5, 0, 0.5], velocity_m_s=[0, 0.05, 0], duration_s=4.0,
                orientation={"rpy_deg": [180, 10, -20]})
    want = Rz(np.radians(-20)) @ Ry(np.radians(10)) @ Rx(np.pi)
    t = np.array([-1.0, 0.0, 1.3, 4.0, 9.0])
    np.testing.assert_allclose(p.rotation(t), np.broadcast_to(want, (5, 3, 3)), atol=1e-15)
    assert p.rotation(1.0).shape == (3, 3)
    np.testing.assert_array_equal(p.angular_velocity(t), 0.0)
    q = path_of(kind="line", start_m=[0.5, 0, 0.5], velocity_m_s=[0, 0.05, 0], duration_s=4.0,
                orientation={"quat_xyzw": list(rot.matrix_quat(want))})
    np.testing.assert_allclose(q.rotation(2.0), want, atol=1e-12)


def test_slerp_meets_the_waypoints_and_the_textbook_midpoints():
    p = path_of(kind="waypoints", waypoints=WAY)
    R = [rot.rpy_matrix(np.radians(w["rpy_deg"])) for w in WAY]
    for w, Rk in zip(WAY, R):
        np.testing.assert_allclose(p.rotation(w["t_s"]), Rk, atol=1e-12)
    np.testing.assert_allclose(p.rotation(-3.0), R[0], atol=1e-12)
    np.testing.assert_allclose(p.rotation(50.0), R[2], atol=1e-12)
    q = [rot.matrix_quat(Rk) for Rk in R]
    for k, (t0, t1) in enumerate([(0.0, 4.0), (4.0, 5.0)]):
        for u in (0.25, 0.5, 0.9):
            want = rot.quat_matrix(slerp(q[k], q[k + 1], u))
            np.testing.assert_allclose(p.rotation(t0 + u * (t1 - t0)), want, atol=1e-12)
        # the midpoint is half way in angle from both ends
        mid = p.rotation(0.5 * (t0 + t1))
        a, b = rot.rotation_angle_deg(mid, R[k]), rot.rotation_angle_deg(R[k + 1], mid)
        assert a == pytest.approx(b, abs=1e-9) and a > 1.0


def test_angular_velocity_is_the_derivative_of_the_rotation():
    p = path_of(kind="waypoints", waypoints=WAY)
    h = 1e-6
    for t in (0.3, 2.0, 3.9, 4.2, 4.8):
        dR = (p.rotation(t + h) - p.rotation(t - h)) / (2 * h)
        W = dR @ p.rotation(t).T  # [omega]x in the base frame
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(p.angular_velocity(t), omega, atol=1e-6)
    assert np.linalg.norm(p.angular_velocity(1.0)) > 0.05
    np.testing.assert_array_equal(p.angular_velocity([-0.1, 5.0, 7.0]), 0.0)
    # constant on a segment
    np.testing.assert_allclose(p.angular_velocity(0.5), p.angular_velocity(3.5), atol=1e-15)


def test_timed_waypoints_are_piecewise_linear_in_time():
    p = path_of(kind="waypoints", waypoints=WAY)
    pos = np.array([w["position_m"] for w in WAY])
    np.testing.assert_allclose(p.position([0.0, 4.0, 5.0, 9.0]), pos[[0, 1, 2, 2]], atol=1e-15)
    np.testing.assert_allclose(p.position(1.0), pos[0] + 0.25 * (pos[1] - pos[0]), atol=1e-15)
    np.testing.assert_allclose(p.position(4.5), 0.5 * (pos[1] + pos[2]), atol=1e-15)
    np.testing.assert_allclose(p.velocity([1.0, 4.5]), [(pos[1] - pos[0]) / 4, pos[2] - pos[1]], atol=1e-15)
    np.testing.assert_array_equal(p.velocity([-1.0, 5.0]), 0.0)
    assert p.duration_s == 5.0
    s = p.cum_s_m[1]
    assert p.time_at_arclength(s) == pytest.approx(4.0)
    np.testing.assert_allclose(p.at_arclength(s), pos[1], atol=1e-15)


def test_waypoints_at_a_speed_reach_each_at_its_arclength():
    w = [{k: v for k, v in x.items() if k != "t_s"} for x in WAY]
    p = path_of(kind="waypoints", waypoints=w, speed_m_s=0.1)
    assert p.times_s is None
    T = p.cum_s_m / 0.1
    np.testing.assert_allclose(p.rotation(T[1]), rot.rpy_matrix(np.radians(WAY[1]["rpy_deg"])), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p.velocity(0.5 * T[1])), 0.1)


def test_axis_waypoints_turn_the_axis_along_the_great_circle():
    a = [[0, 0, -1], [1, 0, -1], [1, 1, 0]]
    w = [{"position_m": x["position_m"], "axis": ax, "t_s": x["t_s"]} for x, ax in zip(WAY, a)]
    p = path_of(kind="waypoints", waypoints=w)
    assert p.axis_only
    un = lambda v: np.asarray(v, float) / np.linalg.norm(v)  # noqa: E731
    for x, ax in zip(WAY, a):
        np.testing.assert_allclose(p.rotation(x["t_s"])[:, 2], un(ax), atol=1e-12)
    for u in (0.2, 0.7):
        z = p.rotation(4.0 * u)[:, 2]
        assert np.degrees(np.arccos(z @ un(a[0]))) == pytest.approx(45.0 * u, abs=1e-9)
        assert abs(np.dot(np.cross(un(a[0]), un(a[1])), z)) < 1e-12  # in the plane of the two
        assert abs(p.angular_velocity(4.0 * u) @ z) < 1e-12  # no roll about the axis
    held = path_of(kind="line", start_m=[0.5, 0, 0.5], velocity_m_s=[0, 0.05, 0], duration_s=4.0,
                   axis=[0, 1, 0])
    np.testing.assert_allclose(held.rotation(1.0)[:, 2], [0, 1, 0], atol=1e-15)


def test_planar_angles_turn_linearly_the_way_given():
    w = [{"position_m": [1.0, 0.5], "angle_deg": 0.0, "t_s": 0.0},
         {"position_m": [1.0, 1.0], "angle_deg": 270.0, "t_s": 3.0}]
    p = path_of(kind="waypoints", waypoints=w)
    np.testing.assert_allclose(p.rotation(1.0), Rz(np.radians(90)), atol=1e-12)
    np.testing.assert_allclose(p.rotation(2.0), Rz(np.radians(180)), atol=1e-12)
    np.testing.assert_allclose(p.angular_velocity(1.5), [0, 0, np.radians(90)], atol=1e-15)
    np.testing.assert_allclose(p.position(1.5), [1.0, 0.75], atol=1e-15)


def test_one_time_gives_what_a_batch_gives():
    """rotation and angular_velocity of one time (the control cycle's scalar path) equal the
    batched computation at every kind of time: before, on and between waypoints, at the end, after."""
    p = path_of(kind="waypoints", waypoints=WAY)
    t = np.array([-1.0, 0.0, 0.3, 3.99, 4.0, 4.5, 5.0, 7.0])
    R, W = p.rotation(t), p.angular_velocity(t)
    for i, ti in enumerate(t):
        np.testing.assert_allclose(p.rotation(float(ti)), R[i], atol=1e-13)
        np.testing.assert_allclose(p.angular_velocity(float(ti)), W[i], atol=1e-15)
    held = path_of(kind="line", start_m=[0.5, 0, 0.5], velocity_m_s=[0, 0.05, 0], duration_s=4.0,
                   orientation={"rpy_deg": [10, 20, 30]})
    np.testing.assert_allclose(held.rotation(t), np.broadcast_to(held.rotation(1.0), (8, 3, 3)), atol=0)
    np.testing.assert_allclose(rot.so3_exp_one(0.3, -0.2, 0.9), rot.so3_exp([0.3, -0.2, 0.9]), atol=1e-15)
