"""A submitted job checked whole against the daemon's robot before it is accepted, one line per
problem ``job: field: what (allowed: ...)``:

- the job against the scene's task and robot (dimensions, the orientation the task needs): the
  scene file's own rules (:func:`amsipd.schema.loading.task_problems`);
- every point of the path within reach, with its orientation where the task has one (the
  start-up path check, :func:`amsipd.core.checks.path_problems`);
- the path outside the workpiece (the job's own, or the scene's), and at every sample some
  shape of the arm that meets the task there with S > 0 (eq. 19): a point the hand reaches only
  with the arm's body through the object (a narrow gap, a wall between it and the base) is
  refused before anything moves;
- the approach from where the hand will be (now, or where the job before it ends) to the path's
  start: outside the workpiece, and at every sample some shape of the arm that reaches it with
  S > 0 (eq. 19).

It runs in the daemon's job thread, never in a loop (:mod:`amsipd.runtime.jobs`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core.bands import boxes_sdist_points, polygon_sdist_points
from ..core.checks import path_problems
from ..core.closure import dls_project, planar_close_from, planar_free, planar_heads
from ..core.index import evaluate
from ..core.model import HandPath, Workpiece
from ..core.world import World
from ..schema.fields import FieldProblem
from ..schema.job import WHERE, Job
from ..schema.loading import task_problems
from .codec import BOXES_CAPACITY, CELLS_CAPACITY, POLYGON_CAPACITY
from .job_paths import straight

STEP_M = 0.005  # the path and the approach are checked against the workpiece every 5 mm
S_STEP_M = 0.02  # ... and for a shape with S > 0 every 2 cm along the path and the approach
INSIDE_TOL_M = 1e-4  # a point more than this inside the object (m) is through it (a path may
#                      run on its surface, as the paper's does)
PLANAR_GRID = 41  # free-joint values per joint tried for a shape with S > 0 (planar arms)
PLANAR_SPARSE = 29  # every 29th of them first (116 of the 3362, both branches: 29, 41 coprime)
CHAIN_STARTS = 64  # random starts projected onto each point (chains)
CHAIN_ITERS = {"position": 40, "axis": 80, "pose": 80}
GRID_H_M = 0.004  # the band grid's cell of a job's object, as a scene's (SceneModel.from_config)


@dataclasses.dataclass(frozen=True)
class Checked:
    """An accepted job's models: its world (the scene with the job's path and workpiece), the
    path at the job's speed, and the workpiece it brings (None: the scene's)."""

    world: World
    path: HandPath
    workpiece: Workpiece | None


def _fit(world: World, job: Job) -> list[str]:
    """The job against the scene's task and robot, as a scene file is checked."""
    cfg = world.config
    robot, scene = cfg.robot, cfg.scene
    out = []
    if job.path.dim != robot.m:
        out.append(f"{WHERE}: path: {job.path.dim}D points for the {robot.m}D robot {robot.name} "
                   f"(allowed: {robot.m} coordinates)")
    if job.object is not None and job.object.dim != robot.m:
        out.append(f"{WHERE}: object: a {job.object.dim}D object for the {robot.m}D robot "
                   f"{robot.name} (allowed: polygon_m for planar robots, boxes for spatial ones)")
    if out:
        return out
    copy = scene.model_copy(update={"path": job.path})
    try:
        copy._task_has_its_orientation()
    except FieldProblem as e:
        out.append(f"{WHERE}: {e.field}: {e}")
    except ValueError as e:
        out.append(f"{WHERE}: path: {e}")
    return out + task_problems(copy, robot, WHERE)


def _object_problems(world: World, job: Job) -> list[str]:
    """A job's object within what the control process's shared memory holds (its outline's
    vertices, its boxes, the cells of its band grid), checked before the grid is built."""
    o = job.object
    if o is None:
        return []
    if o.boxes is not None:
        if len(o.boxes) > BOXES_CAPACITY:
            return [f"{WHERE}: object.boxes: {len(o.boxes)} items (allowed: at most "
                    f"{BOXES_CAPACITY} items)"]
        return []
    if len(o.polygon_m) > POLYGON_CAPACITY:
        return [f"{WHERE}: object.polygon_m: {len(o.polygon_m)} items (allowed: at most "
                f"{POLYGON_CAPACITY} items)"]
    sc = world.scene
    p = np.asarray(o.polygon_m, float)
    margin = sc.dh_m * len(sc.v) + 2 * GRID_H_M
    nx, ny = np.ceil((np.ptp(p, axis=0) + 2 * margin) / GRID_H_M)
    if nx * ny > CELLS_CAPACITY:
        return [f"{WHERE}: object.polygon_m: spans {np.ptp(p, axis=0).round(2).tolist()} m, a "
                f"band grid of {int(nx * ny)} cells (allowed: at most {CELLS_CAPACITY} cells of "
                f"{GRID_H_M * 1e3:g} mm)"]
    return []


def job_world(world: World, job: Job, workpiece: Workpiece) -> Checked:
    """The job's world: the scene with the job's path (at its speed) and its workpiece (the
    job's object, else ``workpiece``, the one in use)."""
    path = HandPath.from_config(job.scaled_path())
    sc = world.scene
    own = None
    if job.object is not None:
        o = job.object
        own = Workpiece.of_polygon(o.polygon_m, sc.dh_m, len(sc.v), GRID_H_M) \
            if o.polygon_m is not None \
            else Workpiece.of_boxes([[b.min_m, b.max_m] for b in o.boxes])
    scene = dataclasses.replace(sc, path=path, workpiece=own or workpiece)
    config = dataclasses.replace(world.config, scene=world.config.scene.model_copy(
        update={"path": job.path}))
    return Checked(World(config, world.arm, scene), path, own)


def _inside(world: World, pts: np.ndarray) -> np.ndarray:
    """Signed distance (m) of points (k, m) to the world's workpiece (< 0 inside)."""
    wp = world.scene.workpiece
    if world.arm.m == 2:
        return polygon_sdist_points(wp.polygon_m, pts)
    return boxes_sdist_points(wp.boxes_m, pts)


def _samples(path: HandPath, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Path times (s) every ``step_m`` and at each vertex, with the points there (m)."""
    s = np.union1d(np.arange(0.0, path.length_m, step_m), path.cum_s_m)
    return path.time_at_arclength(s), path.at_arclength(s)


def _through(world: World, path: HandPath, what: str) -> list[str]:
    t, pts = _samples(path, STEP_M)
    d = _inside(world, pts)
    bad = np.flatnonzero(d < -INSIDE_TOL_M)
    if not bad.size:
        return []
    i = int(bad[0])
    at = ", ".join(f"{x:.3f}" for x in pts[i])
    return [f"{WHERE}: path: {what} passes through the workpiece at {bad.size} of the checked "
            f"points, the first at t = {t[i]:.2f} s ({at}) m, {-d[i] * 1e3:.1f} mm inside "
            "(allowed: a path outside the object)"]


def best_S(world: World, targets: np.ndarray) -> np.ndarray:
    """A lower bound of the largest S (eq. 19) among the shapes that reach each target x_d (k,
    target_w) within the joint limits (-inf where none found does; positive wherever a shape
    with S > 0 was found): a planar arm's free joints on a grid, both elbow branches, a sparse
    subset of it first and the whole grid only for the targets the subset leaves at S <= 0; a
    chain's random starts projected by damped least squares."""
    arm, scene = world.arm, world.scene
    targets = np.asarray(targets, float)
    if arm.kind != "planar":
        out = np.full(len(targets), -np.inf)
        q0 = arm.random_q(np.random.default_rng(0), CHAIN_STARTS)
        for i, x in enumerate(targets):
            q, ok = dls_project(arm, q0, x, iters=CHAIN_ITERS[arm.task_kind])
            if ok.any():
                out[i] = float(np.nanmax(evaluate(arm, scene, q[ok]).S))
        return out
    free = planar_free(arm)
    axes = [np.linspace(arm.lower_rad[j], arm.upper_rad[j], PLANAR_GRID) for j in range(free)]
    head = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, free)
    head = np.concatenate([head, head])
    branch = np.r_[np.ones(len(head) // 2), -np.ones(len(head) // 2)]
    sparse = np.arange(0, len(head), PLANAR_SPARSE)
    out = _planar_best(world, head[sparse], branch[sparse], targets)
    low = np.flatnonzero(~(out > 0.0))
    if low.size:
        out[low] = np.maximum(out[low], _planar_best(world, head, branch, targets[low]))
    return out


def _planar_best(world: World, head, branch, targets) -> np.ndarray:
    """The largest S over the closures of the free joints ``head`` (k, free) with their
    ``branch`` (k,) onto each of ``targets`` (p, target_w), -inf where none reaches."""
    arm = world.arm
    heads = planar_heads(arm, head)
    q, ok = planar_close_from(arm, heads, targets[:, None, :], branch)  # (p, k, n), (p, k)
    S = np.full(ok.shape, -np.inf)
    if ok.any():
        S[ok] = evaluate(arm, world.scene, q[ok]).S
    return np.nanmax(np.where(np.isnan(S), -np.inf, S), axis=1)


def approach_problems(world: World, start: tuple, path: HandPath, speed_m_s: float,
                      where: str) -> list[str]:
    """The approach from ``start`` (position m, rotation) to the path's start: outside the
    workpiece, and a shape with S > 0 at every S_STEP_M along it. ``where`` says where the
    hand will be (for the line)."""
    p0, R0 = start
    p1, R1 = path.position(0.0), path.rotation(0.0)
    a = straight(world.arm, p0, R0, p1, R1, speed_m_s, path.axis_only)
    if a is None:
        return []
    what = (f"the approach from {where} ({', '.join(f'{x:.3f}' for x in p0)}) m to the "
            "path's start")
    return _through(world, a, what) or _shapeless(world, a, what, "an approach")


def _shapeless(world: World, path: HandPath, what: str, allowed: str) -> list[str]:
    """The samples of ``path`` every S_STEP_M (and at its vertices) where no shape of the arm
    that meets the task there has S > 0 (:func:`best_S`): one line, ``allowed`` naming what
    would pass."""
    t, _ = _samples(path, S_STEP_M)
    S = best_S(world, path.target(world.arm, t))
    bad = np.flatnonzero(~(S > 0.0))
    if not bad.size:
        return []
    i = int(bad[0])
    at = ", ".join(f"{x:.3f}" for x in path.position(t[i]))
    return [f"{WHERE}: path: {what} has no shape of the arm with S > 0 at {bad.size} of its "
            f"{len(t)} checked points, the first at t = {t[i]:.2f} s ({at}) m (best S "
            f"{S[i]:.3g}) (allowed: {allowed} the arm can make clear of the object)"]


def check_job(world: World, job: Job, workpiece: Workpiece, start: tuple, where: str,
              speed_m_s: float) -> tuple[Checked | None, list[str]]:
    """The whole check of one job (see the module): its models, or None and the problems."""
    problems = _fit(world, job) or _object_problems(world, job)
    if problems:
        return None, problems
    checked = job_world(world, job, workpiece)
    problems = path_problems(checked.world, WHERE)
    problems += _through(checked.world, checked.path, "the path")
    if problems:
        return None, problems
    problems = _shapeless(checked.world, checked.path, "the path", "a path")
    if problems:
        return None, problems
    problems = approach_problems(checked.world, start, checked.path, speed_m_s, where)
    return (None, problems) if problems else (checked, [])
