"""A reachable-peak planner for planar arms: where in the redundant space can the actual arm go?

The 1-step GA finds the best shape for the imaginary arm at r_d(t*), but that peak may lie in a
part of the redundant space the actual arm cannot reach without its links passing through the
object (docs/spec.md section 4). With the hand at r_d(t), the planner grids the redundant coordinates
(q1, q2) on the actual arm's elbow branch, marks the cells with S > floor (collision-free and out
of the worst bands), takes the connected region that holds the actual arm's shape (on the torus
where the joints are continuous), and picks in it the cell with the best S at r_d(t*): the peak
the arm can reach. A breadth-first search through the region gives the way there, which the
selector then follows a step at a time.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..core.angles import unwrap_towards, wrap
from ..schema.robot_scene import PLANNER_PEAKS  # the planner's peaks that join the GA


class ReachablePeakPlanner:
    """Grid planner over the two free joints of a planar arm (genes (q1, q2, branch))."""

    def __init__(self, fitness, grid: int = 121):
        self.fitness = fitness
        self.arm = fitness.arm
        if not fitness.planar or fitness.n_genes != 3:
            raise ValueError("the reachable-peak planner needs a planar arm with two free joints")
        self.n = grid
        # the last S_star grid, its (target, branch) and the scene it was evaluated around
        self._star_key, self._star, self._star_scene = None, None, None
        self.axis = np.linspace(-np.pi, np.pi, grid, endpoint=False)
        self.h = 2 * np.pi / grid
        q1, q2 = np.meshgrid(self.axis, self.axis, indexing="ij")
        self.heads = np.stack([q1, q2], axis=-1).reshape(-1, 2)
        self.periodic = self.arm.continuous[:2]  # torus where the joints are continuous
        # scipy.ndimage (0.3 s of import) when a planner is built, at start-up, not in a frame:
        # the processes that never plan (the daemon's main with the optimizer in its own) skip it
        from scipy.ndimage import label, maximum_filter
        self._label, self._maximum_filter = label, maximum_filter
        # the refining sub-grid of grid_peaks: 9 x 9 points a quarter cell apart over +-1 cell
        # (scaled by a quarter for its second pass)
        step = np.arange(-4, 5) * self.h / 4
        self._sub = np.stack(np.meshgrid(step, step, indexing="ij"), axis=-1).reshape(-1, 2)

    def _S(self, target, branch: float) -> np.ndarray:
        genes = np.c_[self.heads, np.full(len(self.heads), branch)]
        return self.fitness(genes, target).fitness.reshape(self.n, self.n)

    def _S_star(self, target_star, branch: float) -> np.ndarray:
        """The grid's S at r_d(t*) on ``branch``, computed once per target and branch (the GA's
        planner immigrant asks for it before the plan of the same frame)."""
        key = (np.asarray(target_star, float).tobytes(), branch)
        if self._star_key != key or self._star_scene is not self.fitness.scene:
            self._star, self._star_key = self._S(target_star, branch), key
            self._star_scene = self.fitness.scene  # a new workpiece: a new grid
        return self._star

    def grid_peaks(self, target_star, branch: float, count: int = PLANNER_PEAKS) -> np.ndarray:
        """Genes (k, 3), best first, of the grid's ``count`` best local maxima at r_d(t*) on
        ``branch`` with S > 0 (reachable or not), each refined on two sub-grids, a cell
        around it in quarter cells, then a quarter cell in sixteenths: a peak of S often lies
        on the edge of a band or of the object, sharper than the grid (0.15 of S over a cell)."""
        S_star = self._S_star(target_star, branch)
        mode = ["wrap" if p else "nearest" for p in self.periodic]
        local = (S_star == self._maximum_filter(S_star, size=3, mode=mode)) & (S_star > 0.0)
        cells = np.flatnonzero(local)
        cells = cells[np.argsort(-S_star.ravel()[cells], kind="stable")][:count]
        if cells.size == 0:
            return np.zeros((0, 3))
        k = len(cells)
        best = self.heads[cells]  # (k, 2)
        for scale in (1.0, 0.25):  # a cell around each at quarter cells, then a quarter cell
            genes = (best[:, None, :] + scale * self._sub[None]).reshape(-1, 2)
            genes = np.where(self.periodic, wrap(genes), genes)
            genes = np.c_[genes, np.full(len(genes), branch)]
            S = self.fitness(genes, target_star).fitness.reshape(k, -1)
            pick = genes.reshape(k, -1, 3)[np.arange(k), np.argmax(S, axis=1)]
            best = pick[:, :2]
        return pick[np.argsort(-S.max(axis=1), kind="stable")]

    def _cell(self, g2) -> tuple[int, int]:
        i = np.floor((np.asarray(g2) + np.pi) / self.h + 0.5).astype(int) % self.n
        return int(i[0]), int(i[1])

    def plan(self, start_genes: np.ndarray, targets_now, target_star, floor: float = 0.0,
             proposals: np.ndarray | None = None):
        """Waypoint genes (k, 3) from the actual arm's genes to the best reachable peak at t*,
        or None when the actual shape is not in a free cell. A cell is free when S > floor with
        the hand at every one of ``targets_now`` (the current target and a short look-ahead, so
        a corner of the path does not close the way just taken). ``proposals`` (k, 3), best
        first (the GA's individuals), are preferred goals where they lie in the chosen region:
        the way then ends exactly on the GA's peak rather than on a grid cell."""
        branch = float(start_genes[-1])
        goal_genes = None
        free = np.ones((self.n, self.n), bool)
        for tg in np.atleast_2d(targets_now):
            free &= self._S(tg, branch) > floor
        S_star = self._S_star(target_star, branch)
        c0 = self._cell(start_genes[:2])
        if not free[c0]:
            # the actual shape sits on a cell boundary: start from the nearest free neighbour
            nb = [c for c in self._neighbours(c0) if free[c]]
            if not nb:
                return None
            c0 = nb[0]
        parent = {c0: None}
        queue = deque([c0])
        while queue:
            c = queue.popleft()
            for nb in self._neighbours(c):
                if nb not in parent and free[nb]:
                    parent[nb] = c
                    queue.append(nb)
        # the goal: in the largest free region at t* that the arm can reach (the most room to
        # dodge; a small region is a peak about to vanish), its best cell
        reach = np.zeros((self.n, self.n), bool)
        reach[tuple(np.array(list(parent)).T)] = True
        labels = self._regions(S_star > floor)
        ok = reach & (labels > 0)
        if not ok.any():
            best = max(parent, key=lambda c: S_star[c])
        else:
            size = np.bincount(labels.ravel())
            size[0] = 0
            region = np.unique(labels[ok])
            region = region[np.argmax(size[region])]
            pick = np.where(ok & (labels == region), S_star, -np.inf)
            best = tuple(int(x) for x in np.unravel_index(np.argmax(pick), pick.shape))
            for g in proposals if proposals is not None else ():
                c = self._cell(g[:2])
                if g[-1] == branch and ok[c] and labels[c] == region:
                    best, goal_genes = c, g
                    break
        best_s = S_star[best]
        cells = []
        c = best
        while c is not None:
            cells.append(c)
            c = parent[c]
        cells.reverse()
        g = np.array([[self.axis[i], self.axis[j]] for i, j in cells])
        # unwrap the way so consecutive waypoints are neighbours, starting at the actual shape
        steps = np.diff(g, axis=0)
        steps = np.where(self.periodic, wrap(steps), steps)
        start = start_genes[:2] + wrap(g[0] - start_genes[:2]) * self.periodic
        way = np.vstack([start, start + np.cumsum(steps, axis=0)]) if len(g) > 1 else start[None]
        if goal_genes is not None:  # end on the GA's peak itself, unwrapped next to the last cell
            last = way[-1] + wrap(goal_genes[:2] - way[-1]) * self.periodic
            way = np.vstack([way, last])
        return np.c_[way, np.full(len(way), branch)], float(best_s)

    def _regions(self, mask: np.ndarray) -> np.ndarray:
        """Connected regions of a grid mask (8-neighbourhood), joined across the edges of the
        continuous joints: labels (n, n), 0 outside the mask."""
        labels, count = self._label(mask, structure=np.ones((3, 3), int))
        root = np.arange(count + 1)

        def find(a):
            while root[a] != a:
                a = root[a]
            return a

        edges = []
        if self.periodic[0]:
            edges.append((labels[0, :], labels[-1, :]))
        if self.periodic[1]:
            edges.append((labels[:, 0], labels[:, -1]))
        for a_row, b_row in edges:
            for a, b in zip(a_row, b_row):
                if a and b:
                    root[find(a)] = find(b)
        return np.array([find(k) for k in range(count + 1)])[labels]

    def _neighbours(self, c):
        i, j = c
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            a, b = i + di, j + dj
            if self.periodic[0]:
                a %= self.n
            if self.periodic[1]:
                b %= self.n
            if 0 <= a < self.n and 0 <= b < self.n:
                yield (a, b)



class PlannedSelector:
    """Chooses q_d for a planar arm by following the planner's way to the best reachable peak:
    re-planned every ``every`` frames, followed at most ``reach_rad`` ahead of the actual shape,
    with the hand closed onto r_d(t) so the pull is a pure change of shape (docs/spec.md section 2)."""

    def __init__(self, fitness, grid: int = 91, every: int = 10, reach_rad: float = 0.3,
                 floor: float = 0.0):
        self.fitness = fitness
        self.planner = ReachablePeakPlanner(fitness, grid)
        self.every, self.reach_rad, self.floor = every, reach_rad, floor
        self.frame = 0
        self.way: np.ndarray | None = None
        self.S_peak = float("nan")

    def _replans(self, start: np.ndarray) -> bool:
        return self.way is None or self.frame % self.every == 0 or self.way[0, -1] != start[-1]

    def peak_for_ga(self, q_actual: np.ndarray, target_star) -> np.ndarray | None:
        """Genes (k, 3) of the grid's best peaks at r_d(t*) on the actual arm's branch in a frame
        where :meth:`choose` will re-plan (the grid it then evaluates anyway, computed first so
        that the GA's planner immigrant joins the same frame's generation; none where no cell has
        S > 0); None in a frame that does not re-plan."""
        start = self.fitness.genes_of(q_actual)
        if not self._replans(start):
            return None
        return self.planner.grid_peaks(target_star, float(start[-1]))

    def choose(self, ranked, q_actual, target_star, target_now, target_soon=None):
        """(q_d (n,) rad, S of the reachable peak at t*, "plan") or None (hold the shape)."""
        fit = self.fitness
        start = fit.genes_of(q_actual)
        if self._replans(start):
            targets = [target_now] if target_soon is None else [target_now, target_soon]
            # in trouble (S <= floor now): the free region is what is no worse than now
            S_now = float(fit(start[None], target_now).fitness[0])
            floor = min(self.floor, S_now - 0.5)
            ga = ranked.genes[ranked.fitness > floor] if ranked is not None else None
            planned = self.planner.plan(start, targets, target_star, floor, ga)
            if planned is None and len(targets) > 1:
                # the actual shape is not free for the look-ahead: plan from where it is now
                planned = self.planner.plan(start, targets[:1], target_star, floor, ga)
            self.way, self.S_peak = planned if planned is not None else (None, float("nan"))
        self.frame += 1
        if self.way is None:
            return None
        periodic = self.planner.periodic
        d = self.way[:, :2] - start[:2]
        d = np.where(periodic, wrap(d), d)
        dist = np.max(np.abs(d), axis=1)
        k0 = int(np.argmin(dist))
        ahead = np.flatnonzero(dist[k0:] <= self.reach_rad)
        k = k0 + (int(ahead.max()) if ahead.size else 0)
        goal = np.r_[start[:2] + d[k], start[-1]]
        ev = fit(goal[None], target_now)
        if not ev.reachable[0]:
            return None
        q_d = unwrap_towards(ev.q[0], q_actual)
        return q_d, self.S_peak, "plan"
