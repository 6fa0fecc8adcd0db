"""Global exploration: the paper's "maximum value" (section 6.4, Fig. 11a), offline only.

For a planar arm, an N x N grid over the free joints (q1, q2) in [-pi, pi]^2 with both elbow
branches (a pose task, one free joint: N^2 values of q1); for a chain, N random starts within
the joint limits projected onto the target. Targets are the task's x_d
(:func:`amsipd.core.task.pack_target`; the position for a position task).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UnreachableError
from .closure import dls_project, planar_close_task, planar_free
from .index import IndexResult, evaluate
from .world import World

# Sizes of a global exploration, by arm kind (an N x N grid over (q1, q2) with both elbow
# branches for a planar arm, N random starts for a chain), each named once:
REFERENCE_GRID = {"planar": 361, "dh": 20000, "urdf": 20000}  # the paper's "maximum value": CLI scan, S_max
START_GRID = {"planar": 181, "dh": 181, "urdf": 181}  # the start shape and the GA's first seed (quick)
PER_FRAME_GRID = {"planar": 121, "dh": 2000, "urdf": 2000}  # simulate --optimizer scan: every frame, near real time
# DLS steps of a chain's random starts, by task: the orientation rows need more from afar
CHAIN_ITERS = {"position": 30, "axis": 60, "pose": 60}


@dataclass(frozen=True)
class ScanResult:
    target: np.ndarray  # (target_w,) x_d: the position (m,) m for a position task
    q: np.ndarray  # (n,) rad, the best configuration
    S_max: float
    E: float
    U: float
    evaluated: int

    def as_dict(self) -> dict:
        return {"target": self.target.tolist(), "S_max": self.S_max, "E": self.E, "U": self.U,
                "q": self.q.tolist()}


def planar_grid(world: World, target, grid: int) -> tuple[np.ndarray, np.ndarray, IndexResult]:
    """The index over the (q1, q2) grid, both branches: q (2, N, N, n), reachable, index (a
    pose task's one free joint: q (2, N^2, n))."""
    arm = world.arm
    free = planar_free(arm)
    if free == 2:
        ax = np.linspace(-np.pi, np.pi, grid)
        q1, q2 = np.meshgrid(ax, ax, indexing="ij")
        head = np.stack([q1, q2], axis=-1)[None]  # (1, N, N, 2)
        branch = np.array([1.0, -1.0])[:, None, None]
    elif free == 1:
        head = np.linspace(-np.pi, np.pi, grid * grid)[None, :, None]  # (1, N^2, 1)
        branch = np.array([1.0, -1.0])[:, None]
    else:
        raise ValueError(f"the planar scan of {arm.name} takes 1 or 2 free joints, not {free}")
    q, ok = planar_close_task(arm, np.asarray(target, float), head, branch)
    return q, ok, evaluate(arm, world.scene, q, reachable=ok)


def chain_starts(world: World, target, starts: int, seed: int = 0):
    """N random starts projected onto the target x_d: q (N, n), reachable, index."""
    arm = world.arm
    q0 = arm.random_q(np.random.default_rng(seed), starts)
    q, ok = dls_project(arm, q0, np.asarray(target, float), iters=CHAIN_ITERS[arm.task_kind])
    return q, ok, evaluate(arm, world.scene, q, reachable=ok)


def _explore(world: World, target: np.ndarray, grid: int, seed: int):
    """q (..., n), reachable, index of the exploration; UnreachableError when none reaches."""
    if world.arm.kind == "planar":
        q, ok, idx = planar_grid(world, target, grid)
    else:
        q, ok, idx = chain_starts(world, target, grid, seed)
    if not ok.any():
        raise UnreachableError(f"the TCP of {world.arm.name} cannot reach {target.tolist()} "
                               f"(task {world.arm.task_kind}; no configuration of the scan reaches "
                               f"it; check the path)")
    return q, ok, idx


def best_configurations(world: World, target, grid: int, seed: int = 0,
                        count: int = 8) -> np.ndarray:
    """The ``count`` best reachable configurations (count, n) rad of the exploration, best S
    first (the first is :func:`scan`'s); fewer where fewer reach. UnreachableError for none."""
    q, ok, idx = _explore(world, np.asarray(target, float), grid, seed)
    S = np.where(ok, idx.S, -np.inf).reshape(-1)
    order = np.argsort(-S, kind="stable")[: min(count, int(ok.sum()))]
    return q.reshape(-1, world.arm.n)[order]


def scan(world: World, target, grid: int | None = None, seed: int = 0) -> ScanResult:
    """The best S over the redundant space with the task met at ``target`` x_d (eq. 20; the
    position (m,) m for a position task); ``grid`` as :data:`REFERENCE_GRID` when None."""
    target = np.asarray(target, float)
    grid = REFERENCE_GRID[world.arm.kind] if grid is None else grid
    q, ok, idx = _explore(world, target, grid, seed)
    S = np.where(ok, idx.S, -np.inf)
    k = np.unravel_index(int(np.argmax(S)), S.shape)
    return ScanResult(target, q[k], float(idx.S[k]), float(idx.E[k]), float(idx.U[k]), int(S.size))
