"""Checks of a scene that need the numeric core (check-config and the daemon's start-up run them
after the schema's): can the TCP meet its task (the position, and the orientation of an axis or a
pose task) at every point of its path?"""

from __future__ import annotations

import numpy as np

from .closure import dls_project, planar_close_from, planar_free, planar_heads
from .world import World

PATH_STEP_M = 0.01  # the path is checked every centimetre (and at every vertex)
PLANAR_GRID = 61  # (q1, q2) grid per point, both elbow branches
PLANAR_CHUNK = 8  # path points closed at once (8 x 7442 configurations)
PLANAR_SPARSE = 29  # every 29th configuration first: 257 of the 7442, both branches, spread over the
#                     61 x 61 grid (29 and 61 share no factor)
CHAIN_STARTS = 64  # random starts projected onto each point
CHAIN_TOL_M = 1e-4
CHAIN_ITERS = {"position": 40, "axis": 80, "pose": 80}  # DLS steps from a random start, by task


def path_samples(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Path times (s) every PATH_STEP_M and at each vertex, and the task's targets x_d there
    (the points (m) for a position task)."""
    path = world.scene.path
    s = np.union1d(np.arange(0.0, path.length_m, PATH_STEP_M), path.cum_s_m)
    if world.arm.task_kind == "position":
        return s / path.speed_m_s, path.at_arclength(s)
    t = path.time_at_arclength(s)
    return t, path.target(world.arm, t)


def unreachable_path_points(world: World, seed: int = 0) -> list[tuple[float, np.ndarray]]:
    """(path time s, target x_d) of every sample of the path where the TCP cannot meet its task
    within the joint limits; [] when the whole path is in the workspace."""
    arm = world.arm
    t, pts = path_samples(world)
    if arm.kind == "planar":
        head = _free_joint_samples(arm, seed)
        head = np.concatenate([head, head])
        branch = np.r_[np.ones(len(head) // 2), -np.ones(len(head) // 2)]
        # a point one configuration of a sparse subset reaches is reachable (the whole set is
        # only closed onto the points the subset missed): the same answer, a fraction of the work
        sparse = np.arange(0, len(head), PLANAR_SPARSE)
        ok = _planar_reached(arm, head[sparse], branch[sparse], pts)
        if not ok.all():
            missed = np.flatnonzero(~ok)
            ok[missed] = _planar_reached(arm, head, branch, pts[missed])
    else:
        q0 = arm.random_q(np.random.default_rng(seed), CHAIN_STARTS)
        iters = CHAIN_ITERS[arm.task_kind]
        ok = np.array([dls_project(arm, q0, p, iters=iters, tol_m=CHAIN_TOL_M)[1].any() for p in pts])
    return [(float(t[i]), pts[i]) for i in np.flatnonzero(~ok)]


def _planar_reached(arm, head, branch, pts) -> np.ndarray:
    """Whether some of the free-joint configurations ``head`` (k, free) with their elbow
    ``branch`` (k,) closes onto each target of ``pts`` (p, target_w) within the joint limits."""
    heads = planar_heads(arm, head)  # the free joints' part once, then PLANAR_CHUNK points at a time
    return np.concatenate([planar_close_from(arm, heads, pts[i:i + PLANAR_CHUNK, None, :], branch)[1].any(axis=-1)
                           for i in range(0, len(pts), PLANAR_CHUNK)] or [np.zeros(0, bool)])


def _free_joint_samples(arm, seed: int) -> np.ndarray:
    """Configurations of a planar arm's free joints (n-2, a pose task n-3): a grid for up to
    two (one: as many values as two's grid), random beyond."""
    free = planar_free(arm)
    lo, hi = arm.lower_rad[:free], arm.upper_rad[:free]
    if free == 1:
        return np.linspace(lo[0], hi[0], PLANAR_GRID ** 2)[:, None]
    if free == 2:
        axes = [np.linspace(lo[j], hi[j], PLANAR_GRID) for j in range(free)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, free)
    return np.random.default_rng(seed).uniform(lo, hi, size=(PLANAR_GRID ** 2, free))


def path_problems(world: World, source: str) -> list[str]:
    """One line per stretch of the path out of reach, ``SOURCE: path: ...``."""
    bad = unreachable_path_points(world)
    if not bad:
        return []
    first_t, first_p = bad[0]
    last_t = bad[-1][0]
    arm = world.arm
    where = ", ".join(f"{x:.3f}" for x in first_p[: arm.m])
    what = "reach" if arm.task_kind == "position" else f"meet its {arm.task_kind} task (with the orientation) at"
    return [f"{source}: path: the hand of {arm.name} cannot {what} {len(bad)} of the checked "
            f"path points, the first at t = {first_t:.2f} s ({where}) m, the last at t = "
            f"{last_t:.2f} s (allowed: a path inside the arm's workspace and joint limits)"]
