"""Compiled frames of a general serial chain (a URDF's): each joint a fixed origin transform,
then a rotation about its axis (docs/robots.md).

The chain comes pre-rotated (:func:`amsipd.core.chain.chain_arrays`) so that every joint turns
about the z axis of its own frame: joint k's transform is ``O_k Rz(q_k + offset_k)``, the tip is
``O_n`` from the last joint's frame. The frames then mean what they mean for a DH chain in
:func:`amsipd.core.kernels.frames_one`: origin ``o[k]`` lies on joint k+1's axis ``z[k]``
(k < n), ``o[n]`` is the hand, so the Jacobians, the index and the safety layer of
:mod:`amsipd.core.kernels` serve both.
"""

from __future__ import annotations

import math

from .jit import NJIT_INLINE
from numba import njit


@njit(**NJIT_INLINE)
def general_frames_one(q, rot, trans, off, o, z):
    """Origins ``o`` (n+1, 3) and joint axes ``z`` (n+1, 3) for one configuration of the chain
    ``rot`` (n+1, 3, 3), ``trans`` (n+1, 3): O_k = (rot[k], trans[k]), row n the tip (the TCP).
    With ``z`` of n+3 rows, rows n+1 and n+2 get frame n's x and y axes."""
    n = q.shape[0]
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    for k in range(n + 1):
        # the origin: p += R t, R = R O
        tx = trans[k, 0]
        ty = trans[k, 1]
        tz = trans[k, 2]
        px += r00 * tx + r01 * ty + r02 * tz
        py += r10 * tx + r11 * ty + r12 * tz
        pz += r20 * tx + r21 * ty + r22 * tz
        R = rot[k]
        n00 = r00 * R[0, 0] + r01 * R[1, 0] + r02 * R[2, 0]
        n01 = r00 * R[0, 1] + r01 * R[1, 1] + r02 * R[2, 1]
        n02 = r00 * R[0, 2] + r01 * R[1, 2] + r02 * R[2, 2]
        n10 = r10 * R[0, 0] + r11 * R[1, 0] + r12 * R[2, 0]
        n11 = r10 * R[0, 1] + r11 * R[1, 1] + r12 * R[2, 1]
        n12 = r10 * R[0, 2] + r11 * R[1, 2] + r12 * R[2, 2]
        n20 = r20 * R[0, 0] + r21 * R[1, 0] + r22 * R[2, 0]
        n21 = r20 * R[0, 1] + r21 * R[1, 1] + r22 * R[2, 1]
        n22 = r20 * R[0, 2] + r21 * R[1, 2] + r22 * R[2, 2]
        o[k, 0] = px
        o[k, 1] = py
        o[k, 2] = pz
        z[k, 0] = n02
        z[k, 1] = n12
        z[k, 2] = n22
        if k == n:
            if z.shape[0] > n + 1:  # the caller wants frame n's whole rotation
                z[n + 1, 0] = n00
                z[n + 1, 1] = n10
                z[n + 1, 2] = n20
                z[n + 2, 0] = n01
                z[n + 2, 1] = n11
                z[n + 2, 2] = n21
            break
        # the joint: R = R Rz(th), Rz = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        th = q[k] + off[k]
        c = math.cos(th)
        s = math.sin(th)
        r00, r01, r02 = n00 * c + n01 * s, n01 * c - n00 * s, n02
        r10, r11, r12 = n10 * c + n11 * s, n11 * c - n10 * s, n12
        r20, r21, r22 = n20 * c + n21 * s, n21 * c - n20 * s, n22
