"""Compiled distances to the object: the chain's clearance for a batch of configurations (the
safety layer's rule: :func:`clearance_batch`, compiled into the control law too), a sampled
distance field read bilinearly (:func:`sdf_sample`: an object map) and the exact polygon's field
on a grid (:func:`polygon_field`). Exact to the polygon or boxes of :mod:`amsipd.core.bands`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bands import boxes_sdist, polygon_sdist  # the one definition
from .chain_kernels import frames_one, specified_point
from .jit import NJIT, NJIT_INLINE


@njit(**NJIT_INLINE)
def sdf_sample(sdf, geom, x, y):
    """The signed distance (m) at (x, y) from a sampled field: bilinear between cell centres
    ``geom`` = (x0, y0, h, far): cell [i, j] is centred at (x0 + (i + 0.5) h, y0 + (j + 0.5) h);
    off the field, ``far`` (the field's clamp: nothing known there)."""
    h = geom[2]
    fx = (x - geom[0]) / h - 0.5
    fy = (y - geom[1]) / h - 0.5
    nx = sdf.shape[0]
    ny = sdf.shape[1]
    if fx < -0.5 or fy < -0.5 or fx > nx - 0.5 or fy > ny - 0.5:
        return geom[3]
    fx = min(max(fx, 0.0), nx - 1.0)
    fy = min(max(fy, 0.0), ny - 1.0)
    i = min(int(fx), nx - 2) if nx > 1 else 0
    j = min(int(fy), ny - 2) if ny > 1 else 0
    tx = fx - i
    ty = fy - j
    i1 = min(i + 1, nx - 1)
    j1 = min(j + 1, ny - 1)
    return ((1 - tx) * ((1 - ty) * sdf[i, j] + ty * sdf[i, j1])
            + tx * ((1 - ty) * sdf[i1, j] + ty * sdf[i1, j1]))


PEN_SAMPLE_M = 0.005  # the hand link's clearance is sampled at most this far apart (m)


@njit(**NJIT_INLINE)
def _object_sdist(x, y, zz, m, poly, boxes, sdf, sdf_geom):
    """Signed distance (m) of a point to the object: boxes, a sampled field or a polygon."""
    if m == 3:
        return boxes_sdist(x, y, zz, boxes)
    if sdf_geom[2] > 0.0:
        return sdf_sample(sdf, sdf_geom, x, y)
    return polygon_sdist(x, y, poly)


@njit(**NJIT)
def clearance_batch(q, chain, m, seg_from, seg_to, seg_pen, per_link, poly, boxes,
                    sdf, sdf_geom, out_body, out_hand):
    """Smallest signed distance (m) to the object for a batch: out_body over the specified
    points of the segments that count bands, out_hand along the penetration-only (hand) link
    (+inf where there are none). Exact to the polygon or boxes; from the sampled field ``sdf``
    (an object map, :func:`sdf_sample`) where ``sdf_geom[2]`` (its cell) is > 0.

    The hand link is judged along its length, not at its specified points only: from its joint
    to its last specified point (the rest touches the surface by design, docs/spec.md section 1)
    every PEN_SAMPLE_M at most, so that an object smaller than the points' spacing (a tenth of
    the link) cannot slip between them. The body's bands (docs/spec.md sections 1-2) keep it many
    spacings away."""
    N, n = q.shape
    o = np.empty((n + 1, 3))
    z = np.empty((n + 1, 3))
    last = (per_link - 0.5) / per_link
    for b in range(N):
        frames_one(q[b], chain, o, z)
        body = np.inf
        hand = np.inf
        for s in range(seg_from.shape[0]):
            fa = seg_from[s]
            fb = seg_to[s]
            if seg_pen[s]:
                length = math.sqrt((o[fb, 0] - o[fa, 0]) ** 2 + (o[fb, 1] - o[fa, 1]) ** 2
                                   + (o[fb, 2] - o[fa, 2]) ** 2)
                ns = max(per_link, int(math.ceil(last * length / PEN_SAMPLE_M)) + 1)
                for jj in range(ns):
                    x, y, zz = specified_point(o, fa, fb, last * jj / (ns - 1))
                    hand = min(hand, _object_sdist(x, y, zz, m, poly, boxes, sdf, sdf_geom))
            else:
                for jj in range(per_link):
                    x, y, zz = specified_point(o, fa, fb, (jj + 0.5) / per_link)
                    body = min(body, _object_sdist(x, y, zz, m, poly, boxes, sdf, sdf_geom))
        out_body[b] = body
        out_hand[b] = hand



@njit(**NJIT)
def polygon_field(poly, x0, y0, h, nx, ny):
    """Exact signed distance sampled on the grid x0 + i h, y0 + j h (i < nx, j < ny)."""
    out = np.empty((nx, ny))
    for i in range(nx):
        for j in range(ny):
            out[i, j] = polygon_sdist(x0 + i * h, y0 + j * h, poly)
    return out
