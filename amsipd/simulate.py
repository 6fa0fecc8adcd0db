"""Offline simulation of a whole scene in simulated time (kinematic arm: q += qdot dt, dt = 1/33 s):
the imaginary arm at the preview point, one GA generation per frame, the preview control law with
the safety layer, and the global exploration every K-th frame as the reference (Fig. 11a)."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .control import PreviewController
from .errors import AmsipError, OptimizerError, UnreachableError
from .ga import ImaginaryArm, OneStepGA, Ranked, TargetSelector
from .index import clearance, evaluate
from .kinematics import hand
from .model import World
from .planner import PlannedSelector
from .scan import scan

FRAME_RATE_HZ = 33.0
LOOKAHEAD_S = 2.0  # the planner keeps the shape free for the hand's next seconds as well
# --optimizer scan explores every frame: a coarser grid than the reference keeps it near real time
SCAN_OPTIMIZER_GRID = {"planar": 121, "dh": 2000}
SOURCES = {"ga": 1, "local": 2, "plan": 3}  # where q_d came from (0: held)


@dataclass
class Trace:
    """Per-frame arrays of one run."""

    t: np.ndarray
    q: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    E: np.ndarray
    U: np.ndarray
    S: np.ndarray
    S_ga: np.ndarray
    S_max: np.ndarray
    q_ga: np.ndarray
    body_clear_m: np.ndarray
    hand_clear_m: np.ndarray
    null_scale: np.ndarray
    repulsing: np.ndarray
    chosen_rank: np.ndarray | None = None  # source of q_d: 0 held, else SOURCES


class Progress:
    """A one-line progress bar on stderr (only where stderr is a terminal or when forced)."""

    def __init__(self, total: int, label: str, enabled: bool):
        self.total, self.label, self.enabled = total, label, enabled
        self.t0 = time.perf_counter()
        self.last = -1

    def update(self, k: int, extra: str = "") -> None:
        pct = int(100 * k / max(1, self.total))
        if not self.enabled or pct == self.last:
            return
        self.last = pct
        bar = "#" * (pct // 4) + "." * (25 - pct // 4)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"\r{self.label} [{bar}] {pct:3d}% {el:5.1f}s {extra}")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def start_configuration(world: World, seed: int) -> np.ndarray:
    """The global-exploration optimum with the hand at the start of the path (the paper starts
    from the best shape at A)."""
    return scan(world, world.scene.path.position(0.0), seed=seed).q


def run(world: World, optimizer: str = "ga", scan_every: int = 0, seed: int = 0,
        safety: bool = True, progress: bool = False, scan_grid: int | None = None,
        reachable_only: bool | None = None) -> Trace:
    """Simulate the scene's whole path. ``optimizer`` is "ga" (the 1-step GA) or "scan" (global
    exploration every frame, the paper's maximum value used directly)."""
    arm, sc = world.arm, world.scene
    cfg = world.config.scene
    if reachable_only is None:
        reachable_only = safety  # the paper's law as written pulls towards the global best
    dt = 1.0 / FRAME_RATE_HZ
    frames = int(math.floor(sc.path.duration_s * FRAME_RATE_HZ)) + 1
    grid = scan_grid or (361 if arm.kind == "planar" else 20000)
    q = start_configuration(world, seed)
    ga = OneStepGA(ImaginaryArm(arm, sc, cfg.optimizer.dls_iters), cfg.optimizer, seed=seed)
    # start-up: seed the population with the global optimum at the first preview point
    try:
        ga.seed_with(scan(world, sc.path.position(sc.preview_s), seed=seed).q)
    except UnreachableError:
        pass  # the first preview point is out of reach: the GA starts from random individuals
    ctl = PreviewController(arm, sc, cfg.control, safety=safety)
    n = arm.n
    tr = Trace(*(np.full(s, np.nan) for s in [
        frames, (frames, n), (frames, arm.m), (frames, arm.m), frames, frames, frames, frames,
        frames, (frames, n), frames, frames, frames, frames]))
    tr.chosen_rank = np.full(frames, np.nan)
    selector = None
    if reachable_only:
        selector = (PlannedSelector(ga.fitness) if ga.fitness.planar and ga.fitness.n_genes == 3
                    else TargetSelector(ga.fitness, seed))
    bar = Progress(frames, f"simulate {sc.name}", progress)
    for f in range(frames):
        t = f * dt
        t_star = t + sc.preview_s
        target = sc.path.position(t_star)
        if optimizer == "ga":
            try:
                best = ga.step(target, actual_q=q)
                q_d, S_ga, ranked = best.q, best.S, ga.ranked
            except OptimizerError:  # nothing found yet: hold the shape (hand tracking only)
                q_d, S_ga, ranked = q, float("nan"), None
        elif optimizer == "scan":
            r = scan(world, target, grid=SCAN_OPTIMIZER_GRID[arm.kind], seed=seed)
            q_d, S_ga = r.q, r.S_max
            g = ga.fitness.genes_of(r.q)[None]
            ranked = Ranked(g, np.array([r.S_max]), r.q[None], np.array([r.S_max]))
        else:
            raise AmsipError(f"optimizer {optimizer!r} (allowed: ga, scan)")
        if selector is not None:
            pick = selector.choose(ranked, q, target, sc.path.position(t),
                                   sc.path.position(t + LOOKAHEAD_S))
            tr.chosen_rank[f] = 0 if pick is None else SOURCES[pick[2]]
            # nothing reachable known: hold the shape (hand tracking only)
            q_d = q if pick is None else pick[0]
        if scan_every and f % scan_every == 0:
            tr.S_max[f] = scan(world, target, grid=grid, seed=seed).S_max
        idx = evaluate(arm, sc, q)
        tr.t[f], tr.q[f], tr.x[f], tr.xd[f] = t, q, hand(arm, q), sc.path.position(t)
        tr.E[f], tr.U[f], tr.S[f], tr.S_ga[f], tr.q_ga[f] = idx.E, idx.U, idx.S, S_ga, q_d
        tr.body_clear_m[f], tr.hand_clear_m[f] = clearance(arm, sc, q)
        # secant feed-forward: the hand lands on r_d(t + dt), not on a tangent past a corner
        rdot = (sc.path.position(t + dt) - sc.path.position(t)) / dt
        cmd = ctl.command(q, sc.path.position(t), rdot, q_d, dt)
        tr.null_scale[f], tr.repulsing[f] = cmd.null_scale, cmd.repulsing
        q = arm.integrate(q, cmd.qdot, dt)
        bar.update(f + 1, f"S={float(idx.S):7.3f}")
    bar.done()
    return tr


def summarize(tr: Trace, seed: int, wall_time_s: float) -> dict:
    err = np.linalg.norm(tr.x - tr.xd, axis=1)
    has = np.isfinite(tr.S_max) & (tr.S_max > 0)
    ratio = tr.S_ga[has] / tr.S_max[has]
    collide = (tr.body_clear_m < 0) | (tr.hand_clear_m < 0)
    return {
        "frames": int(len(tr.t)),
        "tracking_error_rms_m": float(np.sqrt(np.mean(err ** 2))),
        "tracking_error_max_m": float(np.max(err)),
        "S_actual_min": float(np.min(tr.S)),
        "S_actual_mean": float(np.mean(tr.S)),
        "collisions": int(np.count_nonzero(collide)),
        "ga_over_max_mean": float(np.mean(ratio)) if ratio.size else None,
        "ga_over_max_p05": float(np.percentile(ratio, 5)) if ratio.size else None,
        "ga_over_max_frames": int(ratio.size),
        "min_body_clearance_m": float(np.min(tr.body_clear_m)),
        "safety_frames_null_reduced": int(np.count_nonzero(tr.null_scale < 1)),
        "safety_frames_repulsing": int(np.count_nonzero(tr.repulsing > 0)),
        "wall_time_s": wall_time_s,
        "seed": seed,
    }


def write_log(tr: Trace, path: Path, m: int) -> None:
    n = tr.q.shape[1]
    axes = "xyz"[:m]
    header = (["t"] + [f"q{i + 1}" for i in range(n)] + list(axes) + [a + "d" for a in axes]
              + ["E", "U", "S", "S_ga", "S_max"])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for f in range(len(tr.t)):
            smax = "" if not np.isfinite(tr.S_max[f]) else repr(float(tr.S_max[f]))
            w.writerow([f"{tr.t[f]:.6f}", *(repr(float(v)) for v in tr.q[f]),
                        *(repr(float(v)) for v in tr.x[f]), *(repr(float(v)) for v in tr.xd[f]),
                        repr(float(tr.E[f])), repr(float(tr.U[f])), repr(float(tr.S[f])),
                        repr(float(tr.S_ga[f])), smax])


def simulate_to(world: World, out: Path, optimizer: str = "ga", scan_every: int = 0,
                seed: int = 0, safety: bool = True, progress: bool = False,
                figures: bool = True) -> dict:
    """Run, then write DIR/log.csv, DIR/summary.json and the figures; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tr = run(world, optimizer, scan_every, seed, safety, progress)
    wall = time.perf_counter() - t0
    summary = summarize(tr, seed, wall)
    summary.update({"scene": world.scene.name, "optimizer": optimizer, "safety": safety,
                    "scan_every": scan_every})
    write_log(tr, out / "log.csv", world.arm.m)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figures:
        from . import figures as figs

        figs.all_figures(world, tr, out)
    return summary
