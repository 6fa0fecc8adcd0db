"""Offline simulation of a whole scene in simulated time (kinematic arm: q += qdot dt, dt = 1/33 s):
the imaginary arm at the preview point, one GA generation per frame (:class:`FrameOptimizer`, the
same frame as the service's), the preview control law with the safety layer, and the global
exploration every K-th frame as the reference (Fig. 11a). The task is the scene's:
the TCP's position, with its orientation for an axis or a pose task."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..core.index import clearance, evaluate
from ..core.kinematics import hand
from ..core.scan import REFERENCE_GRID, scan
from ..core.world import World
from ..preview.control import PreviewController
from ..preview.pipeline import FrameOptimizer, start_configuration
from .runlog import Trace, summarize, with_pose, write_log, write_summary

FRAME_RATE_HZ = 33.0  # the camera's video rate: one GA generation per frame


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


def run(world: World, optimizer: str = "ga", scan_every: int = 0, seed: int = 0,
        safety: bool = True, progress: bool = False, scan_grid: int | None = None,
        reachable_only: bool | None = None, frames: int | None = None,
        reference: Mapping[int, float] | None = None) -> Trace:
    """Simulate the scene's whole path (its first ``frames`` frames when given). ``optimizer`` is
    "ga" (the 1-step GA) or "scan" (global exploration every frame, the paper's maximum value
    used directly). ``reference`` gives S_max of the scan frames (frame index -> S_max, as
    :func:`reference_S_max` computes it, e.g. from ``amsipd tune``'s cache) instead of scanning."""
    arm, sc = world.arm, world.scene
    cfg = world.config.scene
    if reachable_only is None:
        reachable_only = safety  # the paper's law as written pulls towards the global best
    dt = 1.0 / FRAME_RATE_HZ
    whole = int(math.floor(sc.path.duration_s * FRAME_RATE_HZ)) + 1
    frames = whole if frames is None else max(1, min(int(frames), whole))
    grid = scan_grid or REFERENCE_GRID[arm.kind]
    q = start_configuration(world, seed)
    opt = FrameOptimizer(world, cfg.optimizer, seed, optimizer, reachable_only)
    ctl = PreviewController(arm, sc, cfg.control, safety=safety)
    n = arm.n
    tr = Trace(*(np.full(s, np.nan) for s in [
        frames, (frames, n), (frames, arm.m), (frames, arm.m), frames, frames, frames, frames,
        frames, (frames, n), frames, frames, frames, frames]))
    tr.chosen_rank = np.full(frames, np.nan)
    bar = Progress(frames, f"simulate {sc.name}", progress)
    for f in range(frames):
        t = f * dt
        plan = opt.step(t, q)
        q_d = plan.q_target
        if opt.selector is not None:
            tr.chosen_rank[f] = plan.source
        if scan_every and f % scan_every == 0:
            tr.S_max[f] = reference_S_max(world, f, grid, seed) if reference is None else reference[f]
        idx = evaluate(arm, sc, q)
        tr.t[f], tr.q[f], tr.x[f], tr.xd[f] = t, q, hand(arm, q), sc.path.position(t)
        tr.E[f], tr.U[f], tr.S[f], tr.S_ga[f], tr.q_ga[f] = idx.E, idx.U, idx.S, plan.S, q_d
        tr.body_clear_m[f], tr.hand_clear_m[f] = clearance(arm, sc, q)
        # secant feed-forward: the TCP lands on x_d(t + dt), not on a tangent past a corner
        x_d, xdot_d = ctl.desired(sc.path, np.array([t, t + dt]), dt)
        cmd = ctl.command(q, x_d, xdot_d, q_d, dt)
        tr.null_scale[f], tr.repulsing[f] = cmd.null_scale, cmd.repulsing
        q = arm.integrate(q, cmd.qdot, dt)
        bar.update(f + 1, f"S={float(idx.S):7.3f}")
    bar.done()
    return tr


def reference_S_max(world: World, frame: int, grid: int | None = None, seed: int = 0) -> float:
    """The reference of frame ``frame`` (Fig. 11a): the global exploration's S_max at the
    frame's preview point x_d(t + preview_s), t = frame / FRAME_RATE_HZ (over the self-motion
    the scene's task leaves)."""
    sc = world.scene
    t = frame * (1.0 / FRAME_RATE_HZ)
    grid = grid or REFERENCE_GRID[world.arm.kind]
    return scan(world, sc.path.target(world.arm, t + sc.preview_s), grid=grid, seed=seed).S_max


def simulate_to(world: World, out: Path, optimizer: str = "ga", scan_every: int = 0,
                seed: int = 0, safety: bool = True, progress: bool = False,
                figures: bool = True) -> dict:
    """Run, then write DIR/log.csv, DIR/summary.json and the figures; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tr = with_pose(world, run(world, optimizer, scan_every, seed, safety, progress))
    wall = time.perf_counter() - t0
    summary = summarize(tr, seed, wall)
    summary.update({"scene": world.scene.name, "optimizer": optimizer, "safety": safety,
                    "scan_every": scan_every})
    write_log(tr, out / "log.csv", world.arm.m)
    write_summary(summary, out / "summary.json")
    if figures:
        from . import figures as figs

        figs.all_figures(world, tr, out)
    return summary
