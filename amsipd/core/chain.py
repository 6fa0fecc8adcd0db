"""A URDF's chain (:class:`amsipd.schema.urdf.UrdfChain`) as the arrays of a general chain for
the kernels (:mod:`amsipd.core.chain_kernels`).

Each joint of the URDF is ``O_k Rot(u_k, q_k)``: its origin, then a turn about its axis u_k.
With Q_k a rotation that takes z to u_k, ``Rot(u_k, q) = Q_k Rz(q) Q_k^T``; carrying Q_k^T into
the next origin gives ``O'_k = Q_{k-1}^T O_k Q_k`` (rotation) and ``Q_{k-1}^T t_k``
(translation), and every joint turns about its own z. The frames' origins are those of the
URDF's links; only the links' orientations differ by Q_k, which no position sees.
"""

from __future__ import annotations

import numpy as np


def axis_frame(u: np.ndarray) -> np.ndarray:
    """A rotation Q (3, 3) with Q e_z = u (unit), exact (of 0s and 1s) for an axis along x, y or z."""
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = a - np.dot(a, u) * u
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    return np.column_stack([e1, e2, u])


def chain_arrays(chain) -> tuple[np.ndarray, np.ndarray]:
    """(rot (n+1, 3, 3), trans (n+1, 3)) of a UrdfChain: each joint turning about its own z."""
    n = chain.n
    rot = np.empty((n + 1, 3, 3))
    trans = np.empty((n + 1, 3))
    q_prev = np.eye(3)
    for k, j in enumerate(chain.joints):
        qk = axis_frame(j.axis)
        rot[k] = q_prev.T @ j.origin[:3, :3] @ qk
        trans[k] = q_prev.T @ j.origin[:3, 3]
        q_prev = qk
    rot[n] = q_prev.T @ chain.tip[:3, :3]
    trans[n] = q_prev.T @ chain.tip[:3, 3]
    for a in (rot, trans):
        a[np.abs(a) < 1e-15] = 0.0  # cos(pi/2) is 6e-17 in floating point: make it exact
    return rot, trans


def named_frames(chain) -> tuple[tuple[str, int], ...]:
    """(link, frame index) of each link of the chain at a frame, base first."""
    return tuple((link, chain.link_frames[link]) for link in chain.links if link in chain.link_frames)
