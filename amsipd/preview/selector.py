"""The target selector for chains (any arm without a planner): which configuration q_d the
actual arm is pulled towards, moving the target only continuously along checked segments
(docs/spec.md sections 2 and 4: "the GA should follow a peak the arm can reach")."""

from __future__ import annotations

import numpy as np

from ..core.angles import unwrap_towards, wrap
from .ga import INFEASIBLE, ImaginaryArm, Ranked


class TargetSelector:
    """Chooses the configuration q_d that the actual arm is pulled towards (eqs. 11-12,
    docs/spec.md sections 2 and 4: "the GA should follow a peak the arm can reach").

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
      the preview target x_d(t*) and onto the current target x_d(t) (the task's: the TCP's
      position, and its orientation for an oriented task), must keep S > ``min_S`` at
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
        # genes of continuous joints have no limit to respect on the way (planar: the closure's
        # free joints, q1..q_{n-2} for a position task, q1..q_{n-3} for a pose task)
        cont = arm.continuous
        self.free_genes = np.r_[cont[: fitness.head], False] if fitness.planar else cont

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
        return unwrap_towards(q, q_actual)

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
