"""The 1-step GA (section 6.2, eqs. 20-25): one generation per camera frame.

The population survives from frame to frame, which is what lets a single generation per frame
follow a moving peak (eq. 24). Each generation: evaluate, keep the elite, fill the rest by
tournament selection, blend crossover and mutation on angles with wrap-around, and insert
immigrants (the actual arm's configuration, and a few random ones).

The optimizer knows nothing about arms: it evolves gene vectors and asks a ``fitness`` callable
for their values. :class:`ImaginaryArm` is the fitness of eq. 20: the AMSIP S of the imaginary
manipulator with the TCP's task closed onto x_d(t*) (the hand's position for a position task,
its position and orientation for a pose or an axis task).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from ..core.angles import wrap
from ..core.closure import dls_project_evaluate, planar_close_task, planar_free, planar_links
from ..core.index import evaluate
from ..core.model import ArmModel, SceneModel
from ..errors import OptimizerError
from ..schema.robot_scene import GAConfig

INFEASIBLE = -1e12  # fitness of a gene whose hand does not reach the target (E = 0, eq. 18)


@dataclass(frozen=True)
class Evaluation:
    """Fitness of a population: S (P,), the closed configurations q (P, n), reachability (P,),
    and the genes after any repair (projection) the fitness applied (P, g)."""

    fitness: np.ndarray
    S: np.ndarray
    E: np.ndarray
    U: np.ndarray
    q: np.ndarray
    reachable: np.ndarray
    genes: np.ndarray


class Fitness(Protocol):
    n_genes: int
    periodic: np.ndarray  # (g,) bool: angle genes (wrap-around) against discrete ones

    def __call__(self, genes: np.ndarray, target: np.ndarray) -> Evaluation: ...

    def random_genes(self, rng: np.random.Generator, count: int) -> np.ndarray: ...

    def genes_of(self, q: np.ndarray) -> np.ndarray: ...

    def repair(self, genes: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Ranked:
    """The last evaluated generation, best first: genes (P, g), fitness (P,), q (P, n), S (P,)."""

    genes: np.ndarray
    fitness: np.ndarray
    q: np.ndarray
    S: np.ndarray


@dataclass(frozen=True)
class Best:
    """The result of one generation: the best individual at the preview target."""

    generation: int
    target: np.ndarray  # x_d(t*) (arm.target_w,): r_d(t*) (m) for a position task
    q: np.ndarray  # (n,) rad, the imaginary arm's configuration q_d(t*)
    S: float
    E: float
    U: float
    mean_S: float  # mean fitness of the feasible individuals
    feasible: int  # how many individuals reach the target
    eval_time_s: float


class ImaginaryArm:
    """Fitness of the imaginary manipulator at x_d(t*) (eqs. 18-20): the genes are the n - m
    dimensional self-motion that the task (``arm.task_kind``) leaves.

    Planar arms, position task: genes (q1..q_{n-2}, branch) with the 2-link closure (branch < 0
    is elbow -1). Planar arms, pose task (position and the hand's angle): genes (q1..q_{n-3},
    branch), the wrist point from the hand's angle, then the 2-link closure, the last joint from
    the angle. Chains (any task): genes = all n joints, projected onto x_d by a few
    damped-least-squares steps on all the task's rows (the projected genes replace the old ones,
    so the population stays on the task's manifold).
    """

    def __init__(self, arm: ArmModel, scene: SceneModel, dls_iters: int = 4):
        self.arm = arm
        self.scene = scene  # replaced by use_scene() when the workpiece changes
        self.planar = arm.kind == "planar"
        self.pose = arm.task_kind == "pose"
        # the joint genes: the free joints of a planar closure (the 2-link closure closes two
        # joints, the hand's angle one more), every joint of a chain
        self.head = planar_free(arm) if self.planar else arm.n
        # the joint whose sign is a planar closure's elbow branch (the 2-link closure's second
        # angle: for a position task with a tool off link n's line, that joint plus the tool's
        # angle from it)
        self.branch_joint = self.head + 1
        self.branch_offset = 0.0
        if self.planar and not self.pose:
            _, (lx, ly), _ = planar_links(arm)
            self.branch_offset = float(np.arctan2(ly, lx)) if ly != 0.0 else 0.0
        self.n_genes = self.head + 1 if self.planar else arm.n
        self.dls_iters = dls_iters
        self.periodic = np.ones(self.n_genes, bool)
        if self.planar:
            self.periodic[-1] = False  # the branch gene
        self.lo = np.r_[arm.lower_rad[: self.head], -1.0] if self.planar else arm.lower_rad
        self.hi = np.r_[arm.upper_rad[: self.head], 1.0] if self.planar else arm.upper_rad

    def use_scene(self, scene: SceneModel) -> None:
        """Evaluate from now on around ``scene`` (a new workpiece version)."""
        self.scene = scene

    def random_genes(self, rng: np.random.Generator, count: int) -> np.ndarray:
        g = rng.uniform(self.lo, self.hi, size=(count, self.n_genes))
        if self.planar:
            g[:, -1] = np.where(g[:, -1] < 0, -1.0, 1.0)
        return g

    def genes_of(self, q: np.ndarray) -> np.ndarray:
        """Genes that reproduce a configuration q (n,) of the actual arm (an immigrant)."""
        q = np.asarray(q, float)
        if self.planar:
            b = q[self.branch_joint]
            if self.branch_offset:
                b = wrap(b + self.branch_offset)
            return np.r_[q[: self.head], 1.0 if b >= 0 else -1.0]
        return q.copy()

    def repair(self, genes: np.ndarray) -> np.ndarray:
        """Wrap angles / clamp to the joint limits; branch genes to +-1 (a new array)."""
        if not self.planar:
            return np.clip(genes, self.lo, self.hi)
        g = genes.copy()
        g[:, :-1] = wrap(g[:, :-1])
        g[:, -1] = np.where(g[:, -1] < 0, -1.0, 1.0)
        return g

    def __call__(self, genes: np.ndarray, target: np.ndarray) -> Evaluation:
        """The fitness of genes (P, n_genes) with the task closed onto ``target`` x_d(t*)
        (arm.target_w,)."""
        if self.planar:
            q, ok = planar_close_task(self.arm, target, genes[:, :-1], genes[:, -1])
            new_genes = genes
            idx = evaluate(self.arm, self.scene, q, reachable=ok)
        else:
            q, ok, idx = dls_project_evaluate(self.arm, self.scene, genes, target,
                                              iters=self.dls_iters)
            new_genes = q
        S = idx.S
        fit = np.where(ok & np.isfinite(S), S, INFEASIBLE)
        return Evaluation(fit, S, idx.E, idx.U, q, ok, new_genes)


@dataclass
class OneStepGA:
    """A population that evolves by exactly one generation per call of :meth:`step` (eq. 23)."""

    fitness: Fitness
    config: GAConfig
    seed: int = 0
    rng: np.random.Generator = field(init=False)
    genes: np.ndarray = field(init=False)
    generation: int = field(init=False, default=0)
    last: Best | None = field(init=False, default=None)
    ranked: "Ranked | None" = field(init=False, default=None)

    def __post_init__(self):
        if self.config.population < 2:
            raise OptimizerError("optimizer.population must be >= 2 (allowed: 2..100000)")
        self.rng = np.random.default_rng(self.seed)
        self.genes = self.fitness.random_genes(self.rng, self.config.population)

    def seed_with(self, q: np.ndarray) -> None:
        """Put known configurations (n,) or (k, n) rad (e.g. the start shape, or the best shapes
        of an exploration, best first) into the first slots of the population."""
        q = np.atleast_2d(np.asarray(q, float))[: self.genes.shape[0]]
        for i, qi in enumerate(q):
            self.genes[i] = self.fitness.genes_of(qi)

    def step(self, target: np.ndarray, actual_q: np.ndarray | None = None,
             clock: Callable[[], float] | None = None,
             immigrants: np.ndarray | None = None) -> Best:
        """One generation at the preview target r_d(t*) (m). Returns the best individual; if no
        individual is feasible or the fitness fails, the last best is held (and re-raised only
        when there is none). ``immigrants`` (k, g) genes join this generation (the planner's
        grid peak), ahead of the random ones."""
        clock = clock or time.perf_counter
        t0 = clock()
        cfg = self.config
        P = self.genes.shape[0]
        if P == 0:
            return self._hold("empty population")
        # immigrants replace the worst slots of the previous generation: the actual arm's shape,
        # the random ones, then the given ones
        k = 0
        if actual_q is not None and cfg.actual_immigrant:
            self.genes[-1] = self.fitness.genes_of(actual_q)
            k = 1
        if cfg.random_immigrants:
            r = min(cfg.random_immigrants, P - k - 1)
            if r > 0:
                self.genes[P - k - r: P - k] = self.fitness.random_genes(self.rng, r)
                k += r
        if immigrants is not None and len(immigrants):
            m = min(len(immigrants), P - k - 1)
            if m > 0:
                self.genes[P - k - m: P - k] = self.fitness.repair(np.asarray(immigrants, float)[:m])
        try:
            ev = self.fitness(self.genes, np.asarray(target, float))
        except Exception as e:  # a fitness that fails must not take the controller down
            return self._hold(f"fitness raised {type(e).__name__}: {e}")
        fit = np.where(np.isfinite(ev.fitness), ev.fitness, INFEASIBLE)
        order = np.argsort(-fit, kind="stable")
        genes = ev.genes[order]
        fit = fit[order]
        feasible = fit > INFEASIBLE
        b = int(order[0])
        self.ranked = Ranked(genes, fit, ev.q[order], ev.S[order])
        self.generation += 1
        if feasible[0]:
            best = Best(self.generation, np.asarray(target, float), ev.q[b].copy(), float(ev.S[b]),
                        float(ev.E[b]), float(ev.U[b]), float(np.mean(fit[feasible])),
                        int(feasible.sum()), clock() - t0)
            self.last = best
        else:
            best = self._hold("no individual reaches the target")
        self.genes = self._offspring(genes, fit)
        return best

    def _hold(self, why: str) -> Best:
        if self.last is None:
            raise OptimizerError(f"the GA has no result yet: {why}")
        return self.last

    def _offspring(self, genes: np.ndarray, fit: np.ndarray) -> np.ndarray:
        """The next generation from a population sorted best first."""
        cfg, rng = self.config, self.rng
        P, g = genes.shape
        n_elite = min(cfg.elite, P)
        n_child = P - n_elite
        # tournament selection of two parents per child
        draws = rng.integers(0, P, size=(2, n_child, cfg.tournament))  # sorted: lower is fitter
        idx = draws[..., 0]
        for k in range(1, cfg.tournament):  # the min over the last axis, a few times faster
            idx = np.minimum(idx, draws[..., k])
        a, b = genes[idx[0]], genes[idx[1]]
        # blend crossover (BLX-alpha) along the shorter arc of each periodic gene
        per = self.fitness.periodic
        angles = per.all()  # a chain's genes: no discrete gene to take or flip
        diff = wrap(b - a) if angles else np.where(per, wrap(b - a), b - a)
        u = rng.uniform(-cfg.blend_alpha, 1 + cfg.blend_alpha, size=(n_child, g))
        cross = rng.random(n_child) < cfg.crossover_rate
        child = np.where(cross[:, None], a + u * diff, a)
        if not angles:  # discrete genes (the elbow branch) come from either parent
            pick = rng.random((n_child, g)) < 0.5
            child[:, ~per] = np.where(pick, a, b)[:, ~per]
        # mutation: most genes small steps (local refinement), some large (exploration)
        mut = rng.random((n_child, g)) < cfg.mutation_rate
        big = rng.random((n_child, g)) < cfg.large_mutation_fraction
        sigma = np.where(big, cfg.mutation_sigma_large_rad, cfg.mutation_sigma_rad)
        step = rng.normal(size=(n_child, g)) * sigma
        if angles:
            child = np.where(mut, child + step, child)
        else:
            child = np.where(mut & per, child + step, child)
            child = np.where(mut & ~per & big, -child, child)
        nxt = np.concatenate([genes[:n_elite], child])
        if cfg.niches > 1:
            # clearing: the best of each further peak carried unchanged after the elite, and one
            # small-step climber of it (a (1+1) local search per peak), in place of children
            lead = niche_leaders(genes, fit, self.fitness.periodic, cfg.niches, cfg.niche_radius_rad)
            lead = lead[lead >= n_elite][: max(0, (P - n_elite - 1) // 2)]
            m = lead.size
            if m:
                nxt[n_elite: n_elite + m] = genes[lead]
                step = rng.normal(size=(m, g)) * cfg.mutation_sigma_rad
                nxt[n_elite + m: n_elite + 2 * m] = genes[lead] + np.where(per, step, 0.0)
        return self.fitness.repair(nxt)


def niche_leaders(genes: np.ndarray, fit: np.ndarray, periodic: np.ndarray, count: int,
                  radius_rad: float) -> np.ndarray:
    """Indices of the best individuals of up to ``count`` separate peaks of a population sorted
    best first (clearing): a feasible individual leads a new peak when it lies further than
    ``radius_rad`` (Euclidean over the angle genes, each along the shorter arc) from every leader
    before it; individuals that differ in a discrete gene (a planar arm's elbow branch) are
    always on separate peaks. The first feasible individual leads the first."""
    feasible = np.flatnonzero(fit > INFEASIBLE)
    if feasible.size == 0:
        return feasible
    per = np.asarray(periodic, bool)
    lead = [int(feasible[0])]
    for i in feasible[1:]:
        c = genes[lead]
        d = np.sqrt((wrap(genes[i, per] - c[:, per]) ** 2).sum(axis=1))
        same = np.all(genes[i, ~per] == c[:, ~per], axis=1)
        if np.all(~same | (d > radius_rad)):
            lead.append(int(i))
            if len(lead) >= count:
                break
    return np.array(lead, int)
