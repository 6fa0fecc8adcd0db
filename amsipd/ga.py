"""The 1-step GA (section 6.2, eqs. 20-25): one generation per camera frame.

The population survives from frame to frame, which is what lets a single generation per frame
follow a moving peak (eq. 24). Each generation: evaluate, keep the elite, fill the rest by
tournament selection, blend crossover and mutation on angles with wrap-around, and insert
immigrants (the actual arm's configuration, and a few random ones).

The optimizer knows nothing about arms: it evolves gene vectors and asks a ``fitness`` callable
for their values. :class:`ImaginaryArm` is the fitness of eq. 20: the AMSIP S of the imaginary
manipulator with the hand closed onto r_d(t*).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .closure import dls_project, planar_close, wrap
from .config import GAConfig
from .errors import OptimizerError
from .index import evaluate
from .model import ArmModel, SceneModel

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
    target: np.ndarray  # r_d(t*) (m)
    q: np.ndarray  # (n,) rad, the imaginary arm's configuration q_d(t*)
    S: float
    E: float
    U: float
    mean_S: float  # mean fitness of the feasible individuals
    feasible: int  # how many individuals reach the target
    eval_time_s: float


class ImaginaryArm:
    """Fitness of the imaginary manipulator at r_d(t*) (eqs. 18-20).

    Planar arms: genes (q1..q_{n-2}, branch) with the 2-link closure (branch < 0 is elbow -1).
    Chains: genes = all n joints, projected onto the target by a few damped-least-squares steps
    (the projected genes replace the old ones, so the population stays on the target manifold).
    """

    def __init__(self, arm: ArmModel, scene: SceneModel, dls_iters: int = 4):
        self.arm = arm
        self.scene = scene
        self.planar = arm.kind == "planar"
        self.n_genes = arm.n - 1 if self.planar else arm.n
        self.dls_iters = dls_iters
        self.periodic = np.ones(self.n_genes, bool)
        if self.planar:
            self.periodic[-1] = False  # the branch gene
        self.lo = np.r_[arm.lower_rad[: arm.n - 2], -1.0] if self.planar else arm.lower_rad
        self.hi = np.r_[arm.upper_rad[: arm.n - 2], 1.0] if self.planar else arm.upper_rad

    def random_genes(self, rng: np.random.Generator, count: int) -> np.ndarray:
        g = rng.uniform(self.lo, self.hi, size=(count, self.n_genes))
        if self.planar:
            g[:, -1] = np.where(g[:, -1] < 0, -1.0, 1.0)
        return g

    def genes_of(self, q: np.ndarray) -> np.ndarray:
        """Genes that reproduce a configuration q (n,) of the actual arm (an immigrant)."""
        q = np.asarray(q, float)
        if self.planar:
            return np.r_[q[: self.arm.n - 2], 1.0 if q[-1] >= 0 else -1.0]
        return q.copy()

    def repair(self, genes: np.ndarray) -> np.ndarray:
        """Wrap angles / clamp to the joint limits; branch genes to +-1."""
        g = genes.copy()
        if self.planar:
            g[:, :-1] = wrap(g[:, :-1])
            g[:, -1] = np.where(g[:, -1] < 0, -1.0, 1.0)
        else:
            g = np.clip(g, self.lo, self.hi)
        return g

    def __call__(self, genes: np.ndarray, target: np.ndarray) -> Evaluation:
        if self.planar:
            q, ok = planar_close(self.arm, target, genes[:, :-1], genes[:, -1])
            new_genes = genes
        else:
            q, ok = dls_project(self.arm, genes, target, iters=self.dls_iters)
            new_genes = q
        idx = evaluate(self.arm, self.scene, q, reachable=ok)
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
        """Put a known configuration (e.g. the start shape) into the population."""
        self.genes[0] = self.fitness.genes_of(q)

    def step(self, target: np.ndarray, actual_q: np.ndarray | None = None,
             clock: Callable[[], float] | None = None) -> Best:
        """One generation at the preview target r_d(t*) (m). Returns the best individual; if no
        individual is feasible or the fitness fails, the last best is held (and re-raised only
        when there is none)."""
        import time

        clock = clock or time.perf_counter
        t0 = clock()
        cfg = self.config
        P = self.genes.shape[0]
        if P == 0:
            return self._hold("empty population")
        # immigrants replace the worst slots of the previous generation
        k = 0
        if actual_q is not None and cfg.actual_immigrant:
            self.genes[-1] = self.fitness.genes_of(actual_q)
            k = 1
        if cfg.random_immigrants:
            r = min(cfg.random_immigrants, P - k - 1)
            if r > 0:
                self.genes[P - k - r: P - k] = self.fitness.random_genes(self.rng, r)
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
        idx = rng.integers(0, P, size=(2, n_child, cfg.tournament)).min(axis=-1)  # sorted: lower is fitter
        a, b = genes[idx[0]], genes[idx[1]]
        # blend crossover (BLX-alpha) along the shorter arc of each periodic gene
        per = self.fitness.periodic
        diff = np.where(per, wrap(b - a), b - a)
        u = rng.uniform(-cfg.blend_alpha, 1 + cfg.blend_alpha, size=(n_child, g))
        cross = rng.random(n_child) < cfg.crossover_rate
        child = np.where(cross[:, None], a + u * diff, a)
        if not per.all():  # discrete genes (the elbow branch) come from either parent
            pick = rng.random((n_child, g)) < 0.5
            child[:, ~per] = np.where(pick, a, b)[:, ~per]
        # mutation: most genes small steps (local refinement), some large (exploration)
        mut = rng.random((n_child, g)) < cfg.mutation_rate
        big = rng.random((n_child, g)) < cfg.large_mutation_fraction
        sigma = np.where(big, cfg.mutation_sigma_large_rad, cfg.mutation_sigma_rad)
        step = rng.normal(size=(n_child, g)) * sigma
        child = np.where(mut & per, child + step, child)
        flip = mut & ~per & big
        child = np.where(flip, -child, child)
        nxt = np.concatenate([genes[:n_elite], child])
        return self.fitness.repair(nxt)



class TargetSelector:
    """Chooses the configuration q_d that the actual arm is pulled towards (eqs. 11-12, SPEC
    sections 2 and 4: "the GA should follow a peak the arm can reach").

    The GA's best may sit on a peak the actual arm cannot reach without crossing the object or a
    joint limit (the optimum jumps between peaks). The selector therefore only ever moves the
    target continuously:

    * pool: the actual arm's own genes, the previous choice, the GA's best individuals, and small
      random steps around the previous choice and around the actual shape;
    * every candidate is expressed on the actual arm's side of each joint (angles are never
      wrapped across a limit: a real joint cannot cross +-pi) and is discarded if it lies outside
      the joint limits there;
    * reach: the returned target is a step of at most ``reach_rad`` towards the chosen peak;
    * the straight joint-space segment from the ACTUAL arm's genes to the candidate, closed onto
      the preview target r_d(t*) and onto the current target r_d(t), must keep S > ``min_S`` at
      every sample, and the closed joints must stay continuous and inside their limits along it;
    * of those, the one with the largest S at r_d(t*) wins (the preview: the shape is chosen for
      where the hand will be).

    The returned q_d is the chosen genes closed onto the CURRENT target r_d(t) when
    ``pull_now`` is set (our deviation from eq. 11, safety mode only): the null-space pull
    N K_v (q_d - q) is then a pure change of shape along the segment that was checked, instead of
    also carrying the closed joints' difference between r_d(t) and r_d(t*).
    """

    def __init__(self, fitness: ImaginaryArm, seed: int = 0, from_ga: int = 12, local: int = 24,
                 sigma_rad: float = 0.05, samples: int = 9, min_S: float = 0.0,
                 reach_rad: float = 0.3,
                 pull_now: bool = True, jump_rad: float = 1.0, res_rad: float = 0.05,
                 max_samples: int = 64, margin_rad: float = 0.15):
        self.fitness = fitness
        self.rng = np.random.default_rng(seed + 7919)
        self.from_ga, self.local, self.sigma = from_ga, local, sigma_rad
        self.samples, self.min_S = samples, min_S
        self.reach_rad, self.pull_now = reach_rad, pull_now
        self.res_rad, self.max_samples = res_rad, max_samples  # sampling of a segment
        self.margin_rad = margin_rad  # kept from the joint limits (the task needs room too)
        self.jump_rad = jump_rad  # a closed joint changing more than this between samples wrapped
        self.prev: np.ndarray | None = None
        arm = fitness.arm
        self.q_lo, self.q_hi = arm.lower_rad, arm.upper_rad
        # genes of continuous joints have no limit to respect on the way (planar: q1..q_{n-2})
        cont = arm.continuous
        self.free_genes = np.r_[cont[: arm.n - 2], False] if fitness.planar else cont

    def choose(self, ranked: Ranked | None, q_actual: np.ndarray, target_star: np.ndarray,
               target_now: np.ndarray, target_soon=None) -> tuple[np.ndarray, float, str] | None:
        """(q_d (n,) rad, S of the chosen peak at t*, source "ga" / "local") or None when no
        reachable shape is known (the caller then holds the shape: hand tracking only)."""
        fit = self.fitness
        q_actual = np.asarray(q_actual, float)
        start = fit.genes_of(q_actual)
        pool = [start[None]]
        if self.prev is not None:
            pool.append(self.prev[None])
        n_ga = 0
        if ranked is not None and ranked.genes.shape[0]:
            top = ranked.genes[: self.from_ga]
            n_ga = top.shape[0]
            pool.append(top)
        for centre in (self.prev, start):
            if centre is not None:
                step = self.rng.normal(size=(self.local // 2, start.size)) * self.sigma
                step[:, ~fit.periodic] = 0.0
                pool.append(centre + step)
        cand = np.concatenate(pool)
        source = np.full(cand.shape[0], "local", dtype=object)
        first_ga = 1 + (self.prev is not None)
        source[first_ga: first_ga + n_ga] = "ga"
        keep = self._near(start, cand)
        cand, source = cand[keep], source[keep]
        if cand.shape[0] == 0:
            return None
        ev = fit(cand, target_star)
        # the preview ranks the peaks: S at r_d(t*); an infeasible one ranks last
        score = np.where(np.isfinite(ev.fitness), ev.fitness, INFEASIBLE)
        order = np.argsort(-score, kind="stable")[: 2 * self.from_ga]
        peaks = ev.genes[order]
        now0 = fit(start[None], target_now)
        floor = min(self.min_S, float(now0.fitness[0]))  # in trouble: at least get no worse
        ok = self._segments_clear(q_actual, start, peaks, target_now, floor)
        hit = np.flatnonzero(ok)
        if hit.size == 0:
            return None
        k = int(order[hit[0]])
        peak = ev.genes[k]
        self.prev = peak.copy()
        # trust region: pull towards the peak along the checked segment, at most reach_rad away
        d = peak - start
        span = float(np.max(np.abs(d[fit.periodic]))) if fit.periodic.any() else 0.0
        goal = start + (min(1.0, self.reach_rad / span) if span > 0 else 1.0) * d
        if self.pull_now:
            q_d = self._actual_side(q_actual, fit(goal[None], target_now).q)[0]
        else:
            q_d = self._actual_side(q_actual, fit(goal[None], target_star).q)[0]
        return q_d.copy(), float(ev.S[k]), str(source[k])

    def _near(self, start: np.ndarray, genes: np.ndarray) -> np.ndarray:
        """Mask of the genes that, unwrapped to the actual arm's side of every periodic joint (no
        crossing of +-pi), lie within the joint limits; planar arms keep their elbow branch. The
        genes are unwrapped in place."""
        fit = self.fitness
        per = fit.periodic
        genes[:, per] = start[per] + wrap(genes[:, per] - start[per])
        free = self.free_genes
        ok = np.all((genes[:, per] >= fit.lo[per]) & (genes[:, per] <= fit.hi[per]) | free[per], axis=1)
        if fit.planar:
            ok &= genes[:, -1] == start[-1]
        return ok

    def _actual_side(self, q_actual: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Closed configurations (P, n) unwrapped to the actual arm's side of every joint."""
        return q_actual + wrap(q - q_actual)

    def _inside(self, q: np.ndarray, q_actual: np.ndarray) -> np.ndarray:
        """Per configuration: every joint ``margin_rad`` inside its limits, or no further out
        than the actual arm's joint."""
        lo, hi = self.q_lo + self.margin_rad, self.q_hi - self.margin_rad
        ok = ((q >= lo) | (q >= q_actual)) & ((q <= hi) | (q <= q_actual))
        return np.all(ok | self.fitness.arm.continuous, axis=-1)

    def _segments_clear(self, q_actual: np.ndarray, start: np.ndarray, ends: np.ndarray,
                        target: np.ndarray, floor: float) -> np.ndarray:
        """Per end (P,): the straight gene segment from the actual arm keeps S > ``floor`` at
        every sample (at most ``res_rad`` apart), and the closed configurations along it stay
        continuous (no jump across +-pi) and inside the joint limits."""
        span = float(np.max(np.abs(ends - start))) if ends.size else 0.0
        k = int(min(self.max_samples, max(self.samples, np.ceil(span / self.res_rad) + 1)))
        u = np.linspace(0.0, 1.0, k)
        path = start + u[None, :, None] * (ends - start)[:, None, :]
        P, _, g = path.shape
        ev = self.fitness(path.reshape(-1, g), target)
        ok = (ev.fitness.reshape(P, k) > floor).all(axis=1)
        q = ev.q.reshape(P, k, -1)
        prev = np.broadcast_to(q_actual, (P, q.shape[-1]))
        for j in range(k):
            d = q[:, j] - prev
            ok &= np.all(np.abs(wrap(d)) <= self.jump_rad, axis=1)
            prev = prev + wrap(d)
            ok &= self._inside(prev, q_actual)
        return ok
