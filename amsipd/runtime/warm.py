"""``amsipd warm-up``: numba's cache filled for a daemon configuration (a set-up step), so that
the first start loads its kernels instead of compiling them before READY.

Every kernel the daemon's processes call for the configuration, with the array types they call
it with (numba compiles a read-only array apart from a writable one, a float32 array apart from a
float64 one): the warm-up calls what those processes call, on arrays of the same types, and no
other signature (each compile of a large kernel costs 2-20 s of CPU).

In two parts that can compile at once (numba compiles in the calling thread: one core each;
:mod:`amsipd.core.jit` makes their saves into the one cache one after another), each led by
one of the two largest kernels (the control step 30 s of CPU with the clearance it calls, the
index 20 s; then the world's own, which both parts load first: the task's rows for the
structural ranks, 11 s, compiled in both on an empty cache):

- ``control``: the control law (the control process's step, which the start shape's path check
  runs too) and the clearance of one configuration;
- ``optimizer``: the frame optimizer's process (the GA's population: the index, the task's
  projection), the start shape's exploration (the daemon's first step), and the rest of what the
  daemon's own process calls on one configuration (the index, the hand, the TCP's pose), the
  path, the band codes and distances (the object map, the viewer) and the shared-memory slots'
  copies.
"""

from __future__ import annotations

import time

import numpy as np

from ..core import bands
from ..core.index import clearance, evaluate
from ..core.kinematics import hand
from ..core.scan import START_GRID, best_configurations
from ..core.world import World, load_world
from ..preview.control import PreviewController, desired
from ..preview.pipeline import START_CANDIDATES, FrameOptimizer
from ..schema.daemon import DaemonConfig
from . import shm
from .payloads import pose_state
from .worker import warm_up

PARTS = ("control", "optimizer")


def arm_samples(cfg: DaemonConfig, world: World) -> list[np.ndarray]:
    """Configurations (n,) rad of the types the daemon's own process passes to the index, the
    clearance, the hand and the TCP pose (the start-up's warm-up and the frame loop: the
    control side's armed shape and samples). A control process hands them over as copies out
    of its shared-memory record (writable); a control thread as the driver's samples (hal's
    ArmState arrays are read-only)."""
    arm = world.arm
    q = np.ascontiguousarray((arm.lower_rad + arm.upper_rad) / 2.0)
    if cfg.loop.control_isolation == "thread":
        q.setflags(write=False)
    return [q]


def warm_control(cfg: DaemonConfig, world: World) -> None:
    arm, path = world.arm, world.scene.path
    ctl = PreviewController(arm, world.scene, cfg.control or world.config.scene.control)
    for q in arm_samples(cfg, world):
        ctl.command(q, *desired(arm, path, np.zeros(2), 0.01), q, 0.01)
        clearance(arm, world.scene, q)


def warm_optimizer(cfg: DaemonConfig, world: World) -> None:
    arm, path = world.arm, world.scene.path
    best_configurations(world, path.target(arm, 0.0), grid=START_GRID[arm.kind], seed=0,
                        count=START_CANDIDATES)  # the start shape's exploration
    warm_up(FrameOptimizer(world, cfg.optimizer.ga))
    for q in arm_samples(cfg, world):
        evaluate(arm, world.scene, q)
        hand(arm, q)
        pose_state(arm, path, q, 0.0)  # the telemetry's TCP orientation and its error
    path.position(np.zeros(2))
    bands.warm()  # the object map's grid, the viewer process's points
    # the run report's band values of a batch of shapes' points (a copied mask: writable)
    bands.band_values(np.zeros((2, 2)), np.zeros(2, bool), -1.0, np.array([-1.0]), 0.1)
    slots = shm.Slots({"x": shm.record_dtype(("v", "f8", (4,)))})
    region = shm.SharedRegion(slots.size)
    slot = slots.slot(region, "x")
    slot.write(np.zeros(1, slot.dtype))
    slot.read()
    del slot
    region.close()


WARM = {"optimizer": warm_optimizer, "control": warm_control}


def warm_kernels(cfg: DaemonConfig, parts: tuple[str, ...] = PARTS) -> float:
    """Load (and on an empty cache compile) the kernels of ``parts`` (:data:`PARTS`) for
    ``cfg``; the seconds it took."""
    t0 = time.perf_counter()
    world = load_world(cfg.scene)
    for part in parts:
        WARM[part](cfg, world)
    return time.perf_counter() - t0
