"""``amsipd warm-up``: numba's cache filled for a daemon configuration (a set-up step), so that
the first start loads its kernels instead of compiling them before READY.

Every kernel the daemon's processes call for the configuration, with the array types they call
it with (numba compiles a read-only array apart from a writable one, a float32 array apart from a
float64 one): the warm-up calls what those processes call, on arrays of the same types, and no
other signature (each compile of a large kernel costs 2-20 s of CPU).

In two parts that can compile at once (numba compiles in the calling thread: one core each;
:mod:`amsipd.core.jit` makes their saves into the one cache one after another), each led by
one of the two largest kernels (the control step 28 s of CPU with the clearance it calls, the
index 20 s). Both load the world first, whose own kernels (the task's rows and the Jacobians of
its structural ranks, 11 s) ``amsipd warm-up`` compiles before it starts the second process:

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
from types import SimpleNamespace

import numpy as np

from ..core import bands
from ..core.index import clearance, evaluate
from ..core.kinematics import hand
from ..core.task import jacobian6, pack_target, pack_velocity, tcp_pose
from ..core.task_kernels import task_code, task_shape
from ..core.scan import START_GRID, best_configurations
from ..core.world import World, load_world
from ..preview.control import PreviewController, desired
from ..preview.pipeline import START_CANDIDATES, FrameOptimizer
from ..perception import extract
from ..schema.daemon import DaemonConfig
from . import shm
from .payloads import pose_state
from .worker import warm_up

PARTS = ("control", "optimizer")


def arm_sample(world: World) -> np.ndarray:
    """A configuration (n,) rad (mid-range) for the calls on one configuration: the daemon's own
    process passes writable copies (a control process's record) or read-only driver samples (a
    control thread), which core.angles.as_batch copies: the kernels meet writable arrays."""
    arm = world.arm
    return np.ascontiguousarray((arm.lower_rad + arm.upper_rad) / 2.0)


def warm_control(cfg: DaemonConfig, world: World) -> None:
    arm, path = world.arm, world.scene.path
    ctl = PreviewController(arm, world.scene, cfg.control or world.config.scene.control)
    q = arm_sample(world)
    ctl.command(q, *desired(arm, path, np.zeros(2), 0.01), q, 0.01)
    clearance(arm, world.scene, q)


def warm_optimizer(cfg: DaemonConfig, world: World) -> None:
    arm, path = world.arm, world.scene.path
    best_configurations(world, path.target(arm, 0.0), grid=START_GRID[arm.kind], seed=0,
                        count=START_CANDIDATES)  # the start shape's exploration
    warm_up(FrameOptimizer(world, cfg.optimizer.ga))
    q = arm_sample(world)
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


def warm_tools(cfg: DaemonConfig, world: World) -> None:
    """What no daemon process calls (``amsipd warm-up --tools``; the test suite's set-up): the
    TCP's pose and Jacobian (``amsipd kinematics``), the oriented tasks' packing of targets and
    velocities (their kernels' types are the same for every arm) and the camera's surface
    extraction."""
    arm = world.arm
    q = arm_sample(world)
    tcp_pose(arm, q)
    jacobian6(arm, q)
    for kind in ("pose", "axis"):
        m, w = 3, task_shape(kind, 3)[1]
        task = SimpleNamespace(name=f"{kind} task", m=m, task_kind=kind, task_code=task_code(kind, m),
                               target_w=w, task_m=task_shape(kind, m)[0])
        x_d = pack_target(task, np.zeros(m), np.eye(3))
        pack_velocity(task, np.zeros(m), np.zeros(3), x_d)
    extract.warm_up()


WARM = {"optimizer": warm_optimizer, "control": warm_control, "tools": warm_tools}


def warm_kernels(cfg: DaemonConfig, parts: tuple[str, ...] = PARTS,
                 world: World | None = None) -> float:
    """Load (and on an empty cache compile) the kernels of ``parts`` (:data:`PARTS`) for
    ``cfg`` (``world``: its scene, loaded); the seconds it took."""
    t0 = time.perf_counter()
    world = load_world(cfg.scene) if world is None else world
    for part in parts:
        WARM[part](cfg, world)
    return time.perf_counter() - t0
