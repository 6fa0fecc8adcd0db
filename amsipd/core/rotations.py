"""Rotations of the tool frame (numpy, batched): URDF's roll-pitch-yaw, unit quaternions (x, y,
z, w), the rotation vector (so(3)'s exponential and logarithm) and the minimal rotation onto an
axis. Every function takes (..., 3), (..., 4) or (..., 3, 3) arrays and keeps the leading shape.
Angles in rad unless a name says ``_deg``.
"""

from __future__ import annotations

import math

import numpy as np

_SMALL = 1e-12


def rpy_matrix(rpy_rad) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) of (..., 3) [roll, pitch, yaw] rad: URDF's ``rpy``
    (fixed axes x, y, z, in that order): (..., 3, 3)."""
    r = np.asarray(rpy_rad, float)
    cr, sr = np.cos(r[..., 0]), np.sin(r[..., 0])
    cp, sp = np.cos(r[..., 1]), np.sin(r[..., 1])
    cy, sy = np.cos(r[..., 2]), np.sin(r[..., 2])
    R = np.empty(r.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sp, cp * sr, cp * cr
    return R


def rot_z(angle_rad) -> np.ndarray:
    """The rotation by ``angle_rad`` (...) about z (a planar hand's angle): (..., 3, 3)."""
    a = np.asarray(angle_rad, float)
    return rpy_matrix(np.stack([np.zeros_like(a), np.zeros_like(a), a], axis=-1))


def quat_matrix(q_xyzw) -> np.ndarray:
    """The rotation of unit quaternions (..., 4) [x, y, z, w] (normalised here): (..., 3, 3)."""
    q = np.asarray(q_xyzw, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return R


def matrix_quat(R) -> np.ndarray:
    """Unit quaternions (..., 4) [x, y, z, w], w >= 0, of rotations (..., 3, 3) (Shepperd's
    method: the largest of the four squared components first, so no division by a small one)."""
    R = np.asarray(R, float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    # 4 x the squares of w, x, y, z
    c = np.stack([1 + tr, 1 + 2 * R[..., 0, 0] - tr, 1 + 2 * R[..., 1, 1] - tr,
                  1 + 2 * R[..., 2, 2] - tr], axis=-1)
    k = np.argmax(c, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(c, k[..., None], -1)[..., 0], _SMALL))
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s01, s02, s12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    cand = np.stack([
        np.stack([d21 / s, d02 / s, d10 / s, s / 4], -1),      # w largest
        np.stack([s / 4, s01 / s, s02 / s, d21 / s], -1),      # x largest
        np.stack([s01 / s, s / 4, s12 / s, d02 / s], -1),      # y largest
        np.stack([s02 / s, s12 / s, s / 4, d10 / s], -1),      # z largest
    ], axis=-2)
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def skew(w) -> np.ndarray:
    """[w]x, the cross-product matrix of (..., 3): (..., 3, 3)."""
    w = np.asarray(w, float)
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return S


def so3_exp(w_rad) -> np.ndarray:
    """exp([w]x): the rotation by |w| rad about w/|w| (Rodrigues), (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w_rad, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    small = th < 1e-8
    th_safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(th_safe) / th_safe)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(th_safe)) / th_safe ** 2)
    S = skew(w)
    return np.eye(3) + a * S + b * (S @ S)


def so3_exp_one(wx: float, wy: float, wz: float) -> np.ndarray:
    """exp([w]x) (3, 3) of one rotation vector, in scalar arithmetic (a control cycle's call:
    :func:`so3_exp`'s array operations cost some 20 times more for one vector)."""
    th = math.sqrt(wx * wx + wy * wy + wz * wz)
    if th < 1e-12:
        return np.eye(3)
    kx, ky, kz = wx / th, wy / th, wz / th
    c, s = math.cos(th), math.sin(th)
    v = 1.0 - c
    return np.array([[c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
                     [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
                     [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v]])


def so3_log(R) -> np.ndarray:
    """The rotation vector w (..., 3), |w| <= pi, with exp([w]x) = R (..., 3, 3). Through the
    quaternion, so it holds near pi as well: w = 2 atan2(|v|, qw) v/|v|."""
    q = matrix_quat(R)
    v, qw = q[..., :3], q[..., 3]
    nv = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(nv, qw)
    scale = np.where(nv < 1e-12, 2.0 / np.maximum(qw, _SMALL), ang / np.maximum(nv, _SMALL))
    return v * scale[..., None]


def rotation_angle_deg(Ra, Rb) -> np.ndarray:
    """The angle (deg) of the rotation taking Rb to Ra (of Ra Rb^T): (...)."""
    return np.degrees(np.linalg.norm(so3_log(np.asarray(Ra) @ np.swapaxes(np.asarray(Rb), -1, -2)), axis=-1))


def align(a, b) -> np.ndarray:
    """The minimal rotation taking direction a (..., 3) to direction b (..., 3) (about a x b; by
    pi about an axis normal to a when they are opposite): (..., 3, 3)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    c = np.cross(a, b)
    s = np.linalg.norm(c, axis=-1)
    ang = np.arctan2(s, np.sum(a * b, axis=-1))
    # opposite (or equal) directions: any axis normal to a; the one from a x e_k, e_k a's least
    # component's axis
    e = np.eye(3)[np.argmin(np.abs(a), axis=-1)]
    n = np.cross(a, e)
    axis = np.where((s > 1e-12)[..., None], c, n)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return so3_exp(axis * ang[..., None])


def align_z(axis) -> np.ndarray:
    """The minimal rotation taking the z axis to ``axis`` (..., 3): its z column is the axis."""
    a = np.asarray(axis, float)
    return align(np.broadcast_to([0.0, 0.0, 1.0], a.shape), a)
