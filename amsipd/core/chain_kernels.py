"""Compiled frames of a serial chain, one configuration at a time: a DH chain
(:func:`dh_frames_one`) and a general one (a URDF's, :func:`general_frames_one`), and
:func:`frames_one`, which picks the code by the chain's type when a kernel is compiled (a DH arm
runs what it ran).

A chain is a tuple of arrays (``ArmModel.chain``). Standard DH, five arrays (cos alpha, sin
alpha, a, d, offset): ``T_k = Rz(theta_k) Tz(d_k) Tx(a_k) Rx(alpha_k)`` with
``theta_k = q_k + offset_k`` (rad); frame 0 is the base; lengths in metres. A planar chain is the
DH chain with alpha = d = offset = 0, read in x, y. A general chain, three arrays (origin
rotations, origin translations, offset): each joint a fixed origin transform, then a rotation
about its axis (docs/robots.md). It comes pre-rotated (:func:`amsipd.core.chain.chain_arrays`)
so that every joint turns about the z axis of its own frame: joint k's transform is
``O_k Rz(q_k + offset_k)``, the tip is ``O_n`` from the last joint's frame.

Both give frames where origin ``o[k]`` lies on joint k+1's axis ``z[k]`` (k < n) and ``o[n]`` is
the hand, so the Jacobians, the index and the safety layer (:mod:`amsipd.core.kernels` and its
siblings) serve both.
"""

from __future__ import annotations

import math

from numba import njit, types
from numba.extending import overload

from .jit import NJIT_INLINE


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
        _row3(o, k, px, py, pz)
        _row3(z, k, n02, n12, n22)
        if k == n:
            _tcp_axes(z, n, n00, n10, n20, n01, n11, n21)
            break
        # the joint: R = R Rz(th), Rz = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        th = q[k] + off[k]
        c = math.cos(th)
        s = math.sin(th)
        r00, r01, r02 = n00 * c + n01 * s, n01 * c - n00 * s, n02
        r10, r11, r12 = n10 * c + n11 * s, n11 * c - n10 * s, n12
        r20, r21, r22 = n20 * c + n21 * s, n21 * c - n20 * s, n22


def frames_one(q, chain, o, z):
    """Origins ``o`` (n+1, 3) and joint axes ``z`` (n+1, 3) of all frames for one configuration
    of ``chain`` (DH or general); with ``z`` of n+3 rows, rows n+1 and n+2 get frame n's (the
    TCP's) x and y axes too (:func:`amsipd.core.task_kernels.tcp_rotation_one`). Compiled code
    only (the overload below)."""
    raise NotImplementedError("frames_one runs inside compiled kernels only")


@overload(frames_one, inline="always")
def _frames_one(q, chain, o, z):
    if isinstance(chain, types.BaseTuple) and len(chain) == 5:
        def dh(q, chain, o, z):
            dh_frames_one(q, chain[0], chain[1], chain[2], chain[3], chain[4], o, z)
        return dh
    if isinstance(chain, types.BaseTuple) and len(chain) == 3:
        def general(q, chain, o, z):
            general_frames_one(q, chain[0], chain[1], chain[2], o, z)
        return general
    return None


@njit(**NJIT_INLINE)
def dh_frames_one(q, ca, sa, a, d, off, o, z):
    """Origins ``o`` (n+1, 3) and joint axes ``z`` (n+1, 3) of all frames of a DH chain (``z`` of
    n+3 rows: frame n's x and y axes in rows n+1, n+2)."""
    n = q.shape[0]
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    _row3(o, 0, 0.0, 0.0, 0.0)
    _row3(z, 0, 0.0, 0.0, 1.0)
    for k in range(n):
        th = q[k] + off[k]
        ct = math.cos(th)
        st = math.sin(th)
        # translation of T_k in frame k-1: (a ct, a st, d)
        tx = a[k] * ct
        ty = a[k] * st
        tz = d[k]
        px += r00 * tx + r01 * ty + r02 * tz
        py += r10 * tx + r11 * ty + r12 * tz
        pz += r20 * tx + r21 * ty + r22 * tz
        # rotation Rz(th) Rx(alpha) = [[ct, -st ca, st sa], [st, ct ca, -ct sa], [0, sa, ca]]
        l00, l01, l02 = ct, -st * ca[k], st * sa[k]
        l10, l11, l12 = st, ct * ca[k], -ct * sa[k]
        l21, l22 = sa[k], ca[k]
        n00 = r00 * l00 + r01 * l10
        n01 = r00 * l01 + r01 * l11 + r02 * l21
        n02 = r00 * l02 + r01 * l12 + r02 * l22
        n10 = r10 * l00 + r11 * l10
        n11 = r10 * l01 + r11 * l11 + r12 * l21
        n12 = r10 * l02 + r11 * l12 + r12 * l22
        n20 = r20 * l00 + r21 * l10
        n21 = r20 * l01 + r21 * l11 + r22 * l21
        n22 = r20 * l02 + r21 * l12 + r22 * l22
        r00, r01, r02 = n00, n01, n02
        r10, r11, r12 = n10, n11, n12
        r20, r21, r22 = n20, n21, n22
        _row3(o, k + 1, px, py, pz)
        _row3(z, k + 1, r02, r12, r22)
    _tcp_axes(z, n, r00, r10, r20, r01, r11, r21)


@njit(**NJIT_INLINE)
def specified_point(o, fa, fb, t):
    """The point at fraction t from the origin of frame fa to that of frame fb (m)."""
    return (o[fa, 0] + t * (o[fb, 0] - o[fa, 0]), o[fa, 1] + t * (o[fb, 1] - o[fa, 1]),
            o[fa, 2] + t * (o[fb, 2] - o[fa, 2]))


@njit(**NJIT_INLINE)
def _row3(a, i, x, y, zz):
    """a[i] = (x, y, zz) for a (., 3) array."""
    a[i, 0] = x
    a[i, 1] = y
    a[i, 2] = zz


@njit(**NJIT_INLINE)
def _tcp_axes(z, n, xx, xy, xz, yx, yy, yz):
    """Frame n's (the TCP's) x axis (xx, xy, xz) and y axis into rows n+1 and n+2 of ``z`` where
    the caller wants frame n's whole rotation (``z`` of n+3 rows)."""
    if z.shape[0] > n + 1:
        _row3(z, n + 1, xx, xy, xz)
        _row3(z, n + 2, yx, yy, yz)
