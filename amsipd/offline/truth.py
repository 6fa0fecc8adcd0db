"""The arm judged against the ground truth: the scene file's workpiece and its timed obstacles
(the rule that a camera's map is judged against the scene's true object). A run whose workpiece came from a camera (the object map) is judged here, not by the
index it computed on what it saw.

The index of eqs. 9-10 and 19 with the object the union of the workpiece and the obstacles
there at each record's path time: U = sum a(s_ij) over the specified points with s_ij the
smallest signed distance (m) to any of them; E does not depend on the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.bands import band_values, polygon_sdist_points
from ..core.index import clearance, evaluate
from ..core.kinematics import frames, null_projector, specified_points
from ..core.world import World


@dataclass(frozen=True)
class TrueIndex:
    """Per record: E, U, S (eqs. 16-19) and the smallest signed distance (m) to the true object
    (< 0: a collision) of the body's specified points and along the hand link
    (:func:`hand_link_points`)."""

    E: np.ndarray
    U: np.ndarray
    S: np.ndarray
    body_clear_m: np.ndarray
    hand_clear_m: np.ndarray


HAND_SAMPLE_M = 0.0025  # the hand link sampled this densely (m): twice the safety layer's


def hand_link_points(world: World, q, step_m: float = HAND_SAMPLE_M) -> np.ndarray:
    """Points (T, K, m) along the penetration-only (hand) links of configurations q (T, n), from
    the joint to the last specified point, at most ``step_m`` apart: what the safety layer keeps
    out of the object (:func:`amsipd.core.clearance_kernels.clearance_batch`), more densely."""
    arm = world.arm
    o = frames(arm, np.asarray(q, float))
    last = (arm.per_link - 0.5) / arm.per_link
    segs = np.nonzero(arm.seg_pen_only)[0]
    if segs.size == 0:
        return np.zeros((o.shape[0], 0, arm.m))
    a, b = o[:, arm.seg_from[segs], :arm.m], o[:, arm.seg_to[segs], :arm.m]  # (T, L, m)
    longest = float(np.linalg.norm(b - a, axis=-1).max())
    f = np.linspace(0.0, last, max(arm.per_link, int(np.ceil(last * longest / step_m)) + 1))
    pts = a[:, :, None, :] + f[:, None] * (b - a)[:, :, None, :]
    return pts.reshape(o.shape[0], -1, arm.m)


def true_index(world: World, t_s, q) -> TrueIndex:
    """The index of configurations q (T, n) rad at path times ``t_s`` (T,) s against the scene
    file's object and the obstacles there at each time."""
    arm, sc = world.arm, world.scene
    t_s, q = np.asarray(t_s, float), np.asarray(q, float)
    res = evaluate(arm, sc, q)
    if arm.m == 3:  # boxes (a spatial scene has no timed obstacles): the kernels are exact
        body, handc = clearance(arm, sc, q)
        return TrueIndex(res.E, res.U, res.S, body, handc)
    d = _union_sdist(world, t_s, specified_points(arm, q)[..., :2])  # (T, L * per_link)
    pen = np.repeat(arm.seg_pen_only, arm.per_link)
    U = band_values(d, pen, sc.v0, sc.v, sc.dh_m).sum(axis=-1)
    body = np.where(~pen, d, np.inf).min(axis=-1)  # +inf where there are none, as the kernel
    along = hand_link_points(world, q)
    handc = _union_sdist(world, t_s, along).min(axis=-1) if along.shape[1] else np.full(len(q), np.inf)
    return TrueIndex(res.E, U, res.E + U, body, handc)


def _union_sdist(world: World, t_s: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Signed distance (m) of points (T, K, 2) to the union of the workpiece and the obstacles
    there at each record's path time."""
    sc = world.scene
    d = polygon_sdist_points(sc.polygon_m, pts)
    for poly, t0, vel in sc.obstacles:
        there = t_s >= t0
        if not there.any():
            continue
        shifted = pts[there] - (vel[None, :] * (t_s[there] - t0)[:, None])[:, None, :]
        d[there] = np.minimum(d[there], polygon_sdist_points(poly, shifted))
    return d


def obstacle_clearance_m(world: World, k: int, t_s, q) -> np.ndarray:
    """Smallest signed distance (m) of all the specified points of configurations q (T, n) to
    the scene's obstacle ``k`` where it is at path times ``t_s`` (T,) (NaN before it appears)."""
    poly, t0, vel = world.scene.obstacles[k]
    t_s = np.asarray(t_s, float)
    pts = specified_points(world.arm, np.asarray(q, float))[..., :2]
    shift = vel[None, :] * np.maximum(t_s - t0, 0.0)[:, None]
    d = polygon_sdist_points(poly, pts - shift[:, None, :]).min(axis=-1)
    return np.where(t_s >= t0, d, np.nan)


def null_space_speed(world: World, t_s, q) -> np.ndarray:
    """|N(q) qdot| (rad/s) from the configurations' finite differences: how fast the arm changes
    its shape without moving its hand (eq. 3's null space); NaN at the first record."""
    t_s, q = np.asarray(t_s, float), np.asarray(q, float)
    out = np.full(len(t_s), np.nan)
    if len(t_s) < 2:
        return out
    dt = np.maximum(np.diff(t_s), 1e-6)
    qdot = world.arm.joint_diff(q[1:], q[:-1]) / dt[:, None]
    N = null_projector(world.arm, q[1:])
    out[1:] = np.linalg.norm(np.einsum("tij,tj->ti", N, qdot), axis=1)
    return out


def _clear_for_good_after(t_s: np.ndarray, d: np.ndarray, t0: float, tol_m: float) -> float | None:
    """Seconds after ``t0`` from which ``d`` >= -``tol_m`` at every record to the end (None:
    not by the end)."""
    after = t_s >= t0
    bad = np.nonzero(after & ~(d >= -tol_m))[0]
    if not bad.size:
        return float(t_s[after][0] - t0)
    return float(t_s[bad[-1] + 1] - t0) if bad[-1] + 1 < len(t_s) else None


def obstacle_response(world: World, t_s, q, q_d, tolerance_m: float = 0.0) -> list[dict]:
    """For each of the scene's obstacles that appears during the run: when the imaginary arm's
    best shape q_d (the optimizer's, at the preview time) is clear of it for good (against the
    true obstacle; and within ``tolerance_m``, the resolution of the object map the optimizer
    judges on), when the actual arm starts to change its shape (its null-space speed above
    twice the most of the 2 s before the appearance, and at least 0.05 rad/s), and how close
    each arm came. Times in seconds after the appearance; None where it did not happen."""
    t_s = np.asarray(t_s, float)
    out = []
    ns = null_space_speed(world, t_s, q)
    for k, (_, t0, _) in enumerate(world.scene.obstacles):
        after = t_s >= t0
        if not after.any():
            continue
        # the imaginary arm is at t* = t + preview: the obstacle where it will be then
        d_d = obstacle_clearance_m(world, k, np.maximum(t_s + world.scene.preview_s, t0), q_d)
        d_a = obstacle_clearance_m(world, k, t_s, q)
        before = (t_s >= t0 - 2.0) & ~after
        last_before = np.nonzero(~after)[0]
        base = float(np.nanmax(ns[before])) if before.any() else 0.0
        moving = np.nonzero(after & (ns > max(2.0 * base, 0.05)))[0]
        out.append({
            "obstacle": k, "appear_at_s": float(t0),
            "imaginary_hit_before": bool(last_before.size and d_d[last_before[-1]] < 0),
            "imaginary_clear_after_s": _clear_for_good_after(t_s, d_d, t0, 0.0),
            "imaginary_clear_within_tolerance_after_s": _clear_for_good_after(t_s, d_d, t0, tolerance_m),
            "tolerance_m": float(tolerance_m),
            "imaginary_min_clearance_m": float(np.nanmin(d_d[after])),
            "actual_shape_change_after_s": float(t_s[moving[0]] - t0) if moving.size else None,
            "actual_null_speed_before_rad_s": base,
            "actual_min_clearance_m": float(np.nanmin(d_a[after])),
        })
    return out
