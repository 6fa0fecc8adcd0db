"""A new path for the optimizer (a job's approach, or its path, followed from path time 0): its
population was bred for where the previous path was, so it is seeded again at the new preview
target, as at the start-up (the best shapes of a global exploration there), and the planner
forgets its way to the old peak (its next frame plans afresh)."""

from __future__ import annotations

import logging

import numpy as np

from ..core.scan import best_configurations
from ..errors import UnreachableError

log = logging.getLogger("amsipd.optimizer")

# the exploration's grid at a new path: coarser than the start-up's (181 per free joint), so that
# the frame that re-seeds stays a frame (planar4: 16 ms against 70 ms; the GA refines the seeds)
RESEED_GRID = {"planar": 61, "dh": 181, "urdf": 181}


def reseed(opt, target_star) -> None:
    """Seed the GA of ``opt`` (a :class:`amsipd.preview.pipeline.FrameOptimizer`) with the best
    shapes at ``target_star`` (x_d at t*, (target_w,)), and reset its planner's way. A target
    out of reach leaves the population as it is (the random immigrants look on)."""
    cfg = opt.ga.config
    world = opt.world
    try:
        q = best_configurations(world, np.asarray(target_star, float), seed=opt.seed,
                                count=max(cfg.seed_count, 1),
                                grid=RESEED_GRID[world.arm.kind])
        opt.ga.seed_with(q)
    except UnreachableError:
        log.info("optimizer: the new path's first preview target is out of reach: the "
                 "population carries on")
    sel = opt.selector
    if sel is not None and hasattr(sel, "way"):
        sel.way, sel.frame = None, 0
