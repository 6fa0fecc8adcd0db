"""One frame of the method, the same in the offline simulator and in the service: one GA
generation for the imaginary arm at x_d(t*) (section 6.2, eqs. 20-25), then the choice of the
configuration q_d(t*) that the actual arm is pulled towards (eqs. 11-12), a peak the arm can reach
(docs/spec.md sections 2 and 4).

x_d is the task's target (:func:`amsipd.core.task.pack_target`, the path's
:meth:`~amsipd.core.model.HandPath.target`): r_d, the TCP's position, for a position task, with
the TCP's orientation for an axis or a pose task. Which selector follows the peaks:
the planner (:class:`PlannedSelector`) where the self-motion is two free joints of a planar
closure (a planar arm with n - 2 = 2 for a position task, n - 3 = 2 for a pose task), the target
selector elsewhere: a planar 4-link arm with its hand's angle held has one free joint left, whose
checked segments the target selector walks (the planner's grid is two-dimensional).

:class:`FrameOptimizer` is that frame. The simulator calls it in simulated time; the daemon's
optimizer worker calls it in a thread or in its own process, each frame with the newest workpiece.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..core.model import Workpiece
from ..core.scan import PER_FRAME_GRID, START_GRID, best_configurations, scan
from ..core.world import World
from ..errors import OptimizerError, UnreachableError
from ..schema.robot_scene import GAConfig
from .control import PreviewController
from .ga import Best, ImaginaryArm, OneStepGA, Ranked
from .planner import PlannedSelector
from .selector import TargetSelector

# The selector keeps the shape free for the hand's next seconds as well, not only at r_d(t): a
# corner of the path must not close the way the arm is taking.
LOOKAHEAD_S = 2.0
# where q_d came from: 0 held (nothing reachable known), else one of these
SOURCES = {"ga": 1, "local": 2, "plan": 3}
OPTIMIZERS = ("ga", "scan")


START_CANDIDATES = 12  # shapes at the start of the path tried, best S first
FOLLOW_STEP_S = 0.05  # the step of the start shape's path check (s)
FOLLOW_ERROR_M = 0.01  # the hand further than this from the path: the shape cannot follow it
FOLLOW_ERROR_DEG = 1.0  # ... or its orientation further than this (deg) from the path's


def start_configuration(world: World, seed: int = 0) -> np.ndarray:
    """The start shape (rad): the paper starts from the best shape at A. Of the best shapes of a
    quick global exploration at the path's start, the first (best S) from which the hand can
    follow the whole path within the joint limits (:func:`follows_path`): two shapes of a PA10
    with nearly the same S can lie on either side of S1's limit for the path to come. The best
    shape if none can."""
    cands = best_configurations(world, world.scene.path.target(world.arm, 0.0),
                                grid=START_GRID[world.arm.kind], seed=seed, count=START_CANDIDATES)
    for q in cands:
        if follows_path(world, q):
            return q
    return cands[0]


def follows_path(world: World, q0: np.ndarray) -> bool:
    """Whether the TCP can follow the whole path from ``q0`` with the task-tracking law and the
    safety layer's joint-limit guard alone (no pull towards an optimum): every command safe, the
    TCP within FOLLOW_ERROR_M of the path (and, for an oriented task, within FOLLOW_ERROR_DEG
    of its orientation). Continuous joints never block."""
    arm, path = world.arm, world.scene.path
    if arm.continuous.all():
        return True
    ctl = PreviewController(arm, world.scene, world.config.scene.control.model_copy(
        update={"kv_per_s": 0.0}))
    q, dt = np.array(q0, float), FOLLOW_STEP_S
    for t in np.arange(0.0, path.duration_s + dt, dt):
        x, xdot = ctl.desired(path, np.array([t, t + dt]), dt)
        cmd = ctl.command(q, x, xdot, q, dt)
        if not cmd.safe or cmd.error_m > FOLLOW_ERROR_M or cmd.error_deg > FOLLOW_ERROR_DEG:
            return False
        q = arm.integrate(q, cmd.qdot, dt)
    return True


def frame_targets(path, t_s: float, preview_s: float, arm) -> np.ndarray:
    """(3, arm.target_w): the task's target x_d (a position task: where the hand should be, m)
    now, at the preview time t* = t + preview_s, and LOOKAHEAD_S ahead, on ``path``: what one
    frame of the optimizer needs of the path."""
    return path.target(arm, np.array([t_s, t_s + preview_s, t_s + LOOKAHEAD_S]))


@dataclass(frozen=True)
class FramePlan:
    """The result of one frame.

    ``q_target`` (n,) rad: q_d(t*), the configuration the actual arm is pulled towards (the
    actual configuration itself when nothing reachable is known: hold the shape); ``best`` the
    GA's best individual at t* (None while nothing is feasible); ``S_reachable`` S at t* of the
    peak that was chosen (NaN when held or when no selector runs); ``source`` where q_d came from
    (0 held, else :data:`SOURCES`); ``eval_time_s`` the frame's computing time (s).
    """

    q_target: np.ndarray
    best: Best | None
    S_reachable: float
    source: int
    eval_time_s: float

    @property
    def S(self) -> float:
        """S of the imaginary arm at t* (NaN while the GA has none)."""
        return float("nan") if self.best is None else self.best.S


class FrameOptimizer:
    """The imaginary arm's optimizer and the choice of q_d, frame by frame.

    Parameters: ``world`` the arm and the scene (the path, bands and first workpiece);
    ``ga_cfg`` the GA's parameters (default: the scene's ``optimizer`` section); ``seed`` for
    every random choice; ``optimizer`` "ga" (the 1-step GA) or "scan" (a global exploration every
    frame, offline only); ``reachable_only`` follow a peak the actual arm can reach (the
    selectors; our reading of docs/spec.md section 4) rather than the optimum itself (the paper's law as
    written).
    """

    def __init__(self, world: World, ga_cfg: GAConfig | None = None, seed: int = 0,
                 optimizer: str = "ga", reachable_only: bool = True):
        if optimizer not in OPTIMIZERS:
            raise OptimizerError(f"optimizer {optimizer!r} (allowed: {', '.join(OPTIMIZERS)})")
        self.world = world
        self.optimizer = optimizer
        self.seed = seed
        cfg = ga_cfg or world.config.scene.optimizer
        self.fitness = ImaginaryArm(world.arm, world.scene, cfg.dls_iters)
        self.ga = OneStepGA(self.fitness, cfg, seed=seed)
        sc = world.scene
        try:  # start-up: seed the population with the best shapes at the first preview point
            self.ga.seed_with(best_configurations(
                world, sc.path.target(world.arm, sc.preview_s), seed=seed, count=cfg.seed_count,
                grid=cfg.seed_starts or START_GRID[world.arm.kind]))
        except UnreachableError:
            pass  # the first preview point is out of reach: the GA starts from random individuals
        self.selector = None
        if reachable_only:
            planar = self.fitness.planar and self.fitness.n_genes == 3
            self.selector = PlannedSelector(self.fitness) if planar else \
                TargetSelector(self.fitness, seed, min_S=cfg.selector_min_S)

    @property
    def workpiece(self) -> Workpiece:
        return self.world.scene.workpiece

    def use_workpiece(self, workpiece: Workpiece) -> None:
        """Evaluate from now on around ``workpiece`` (a no-op for the version in use)."""
        if workpiece.version == self.workpiece.version:
            return
        scene = self.world.scene.with_workpiece(workpiece)
        self.world = dataclasses.replace(self.world, scene=scene)
        self.fitness.use_scene(scene)

    def retune(self, ga_cfg: GAConfig) -> None:
        """New GA parameters, live: a new population size restarts the GA from its current best;
        otherwise the population carries on under the new rates."""
        if ga_cfg.population != self.ga.config.population:
            last = self.ga.last
            self.ga = OneStepGA(self.fitness, ga_cfg, seed=self.ga.seed + 1)
            if last is not None:
                self.ga.seed_with(last.q)
        else:
            self.ga.config = ga_cfg
        if isinstance(self.selector, TargetSelector):
            self.selector.min_S = ga_cfg.selector_min_S

    def targets(self, t_s: float, path=None) -> np.ndarray:
        """(3, arm.target_w): x_d(t), x_d(t*) and x_d(t + LOOKAHEAD_S) on ``path`` (default the
        scene's)."""
        return frame_targets(path or self.world.scene.path, t_s, self.world.scene.preview_s,
                             self.world.arm)

    def step(self, t_s: float, q_actual: np.ndarray, targets: np.ndarray | None = None) -> FramePlan:
        """One frame at path time ``t_s`` (s) with the actual arm at ``q_actual`` (n,) rad;
        ``targets`` (3, arm.target_w) x_d(t), x_d(t*), x_d(t + LOOKAHEAD_S) (default: on the
        scene's path; the service gives them from the path the camera sees)."""
        t0 = time.perf_counter()
        now, target, soon = self.targets(t_s) if targets is None else np.asarray(targets, float)
        q_actual = np.asarray(q_actual, float)
        best, ranked = self._generation(target, q_actual)
        if self.selector is None:
            q_d = q_actual.copy() if best is None else best.q
            return FramePlan(q_d, best, float("nan"), 0 if best is None else SOURCES["ga"],
                             time.perf_counter() - t0)
        pick = self.selector.choose(ranked, q_actual, target, now, soon)
        if pick is None:  # nothing reachable known: hold the shape (hand tracking only)
            return FramePlan(q_actual.copy(), best, float("nan"), 0, time.perf_counter() - t0)
        return FramePlan(pick[0], best, pick[1], SOURCES[pick[2]], time.perf_counter() - t0)

    def _generation(self, target: np.ndarray, q_actual: np.ndarray) -> tuple[Best | None, Ranked | None]:
        """The best individual at the preview target and the ranked population it came from."""
        if self.optimizer == "scan":
            r = scan(self.world, target, grid=PER_FRAME_GRID[self.world.arm.kind], seed=self.seed)
            g = self.fitness.genes_of(r.q)[None]
            best = Best(0, target, r.q, r.S_max, r.E, r.U, r.S_max, 1, 0.0)
            return best, Ranked(g, np.array([r.S_max]), r.q[None], np.array([r.S_max]))
        immigrants = None
        if self.ga.config.planner_immigrant and isinstance(self.selector, PlannedSelector):
            immigrants = self.selector.peak_for_ga(q_actual, target)  # in a re-planning frame
        try:
            best = self.ga.step(target, actual_q=q_actual, immigrants=immigrants)
        except OptimizerError:  # nothing found yet: hold the shape
            return None, None
        return best, self.ga.ranked
