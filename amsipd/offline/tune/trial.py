"""One trial: the parameters it searches, the runs it makes and how they are scored.

A trial is deterministic in its parameters and seeds: every run is the offline simulator
(:func:`amsipd.offline.simulate.run`) with the trial's ``optimizer`` block, the run's seed and the
cached references, and nothing in the score is a measured time (the time a run took is kept
beside it, in the trial's attributes, not in its values).

The score, per scene, pools GA / max over the reference frames of all its seeds (as the issue's
acceptance does). Values (Optuna's objectives):

* ``quality`` (maximise): the worst scene's (p05 + mean) / 2 of GA / max: p05 first, since its
  spread over parameter sets is several times the mean's, the mean second;
* ``population`` (minimise): individuals evaluated per generation, which is what a generation's
  time grows with (docs/tune.md, "The time budget"): deterministic where a measured time is not.

Constraints (<= 0 is met; Optuna's samplers and the choice of the best respect them): per
scene, S of the actual arm stays above its floor on every seed; the population is within the
budget (no quality bought with a generation that no longer fits its frame).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ...core.model import SceneModel
from ...core.world import World, build_arm
from ...schema.loading import LoadedScene
from ...schema.robot_scene import PLANNER_PEAKS, GAConfig
from ..runlog import collision_frames, ga_over_max
from ..simulate import run

# The searched parameters of optimizer: name -> (kind, low, high, step or log). The rates in
# steps of 0.01 and the scales on a log axis (a block a person reads); dls_iters (chains) stays:
# it sets the chain's cost per individual, which the population budget does not see.
SPACE: dict[str, tuple] = {
    "population": ("int", 40, 300, 10),
    "elite": ("int", 1, 12, 1),
    "tournament": ("int", 1, 6, 1),
    "crossover_rate": ("float", 0.0, 1.0, 0.01),
    "blend_alpha": ("float", 0.0, 1.0, 0.01),
    "mutation_rate": ("float", 0.0, 1.0, 0.01),
    "mutation_sigma_rad": ("float", 0.003, 0.3, "log"),
    "mutation_sigma_large_rad": ("float", 0.1, 2.0, "log"),
    "large_mutation_fraction": ("float", 0.0, 1.0, 0.01),
    "random_immigrants": ("int", 0, 80, 1),
    "actual_immigrant": ("bool",),
    # the chain selector's floor (a planner's knob that matters: without it a PA10 run passed
    # through E = 0.0002, docs/tune.md); a planar arm's planner does not read it
    "selector_min_S": ("float", 0.0, 0.06, 0.005),
    # peaks kept apart, the start-up seeding and the planar planner's peak (what held
    # p05 down was the frame where the maximum jumps to another peak, and the first frame)
    "niches": ("int", 0, 8, 1),
    "niche_radius_rad": ("float", 0.1, 1.5, "log"),
    "seed_count": ("int", 1, 40, 1),
    "planner_immigrant": ("bool",),
}
LOG_DIGITS = 3  # significant digits kept of a log-scale parameter
WORST = 3  # the worst GA / max frames kept per run (frame index, ratio)


def suggest(trial) -> dict:
    """The trial's parameters, as sampled (Optuna's define-by-run)."""
    out = {}
    for name, spec in SPACE.items():
        kind = spec[0]
        if kind == "int":
            out[name] = trial.suggest_int(name, spec[1], spec[2], step=spec[3])
        elif kind == "bool":
            out[name] = trial.suggest_categorical(name, [True, False])
        elif spec[3] == "log":
            out[name] = trial.suggest_float(name, spec[1], spec[2], log=True)
        else:
            out[name] = trial.suggest_float(name, spec[1], spec[2], step=spec[3])
    return out


def ga_config(params: dict, base: GAConfig | None = None) -> GAConfig:
    """The ``optimizer`` block a trial runs: ``base`` (default: the schema's) with the sampled
    parameters, log-scale ones rounded to LOG_DIGITS significant digits, rates to their step,
    and the immigrants (then the niches) cut to what the population holds (elite + immigrants +
    2 x niches + the planner's peaks + 1 <= population)."""
    base = base or GAConfig()
    vals = base.model_dump()
    for name, v in params.items():
        spec = SPACE.get(name)
        if spec is None:
            continue
        if spec[0] == "float" and spec[3] == "log":
            v = float(f"{v:.{LOG_DIGITS}g}")
        elif spec[0] == "float":
            v = round(round(v / spec[3]) * spec[3], 6)
        vals[name] = v
    planner = PLANNER_PEAKS * int(vals["planner_immigrant"])
    room = vals["population"] - vals["elite"] - 2 * vals["niches"] - planner - 1
    vals["random_immigrants"] = max(0, min(vals["random_immigrants"], room))
    if room < 0:  # the peaks do not fit either: as many as do
        vals["niches"] = max(0, (vals["population"] - vals["elite"] - planner - 1) // 2)
    return GAConfig(**vals)


@dataclass(frozen=True)
class Case:
    """One run of a trial: a scene (validated, with its robot: a worker needs no files) and a
    seed, over the first ``frames`` frames (None: the whole path), scored every ``scan_every``-th."""

    loaded: LoadedScene
    key: str  # the scene's reference key (cache.reference_key): the world is built once per worker
    seed: int
    frames: int | None
    scan_every: int

    @property
    def scene(self) -> str:
        return self.loaded.scene.name


_WORLDS: dict[str, World] = {}  # per worker process, by reference key


def _world(key: str, loaded: LoadedScene) -> World:
    world = _WORLDS.get(key)
    if world is None:
        world = _WORLDS[key] = World(loaded, build_arm(loaded.robot),
                                     SceneModel.from_config(loaded.scene))
    return world


def with_optimizer(world: World, cfg: GAConfig) -> World:
    """The world with another ``optimizer`` block (the arm and scene models shared)."""
    loaded = world.config
    scene = loaded.scene.model_copy(update={"optimizer": cfg})
    return World(LoadedScene(scene, loaded.robot, loaded.scene_file, loaded.robot_file),
                 world.arm, world.scene)


def run_case(case: Case, ga: dict, reference: dict[int, float]) -> dict:
    """Simulate one case with the ``optimizer`` block ``ga`` (a GAConfig's dump) against the
    references (frame -> S_max): GA / max at the reference frames, S of the actual arm, the
    time the run took (wall, not part of the score)."""
    world = with_optimizer(_world(case.key, case.loaded), GAConfig(**ga))
    t0 = time.perf_counter()
    tr = run(world, "ga", case.scan_every, case.seed, frames=case.frames, reference=reference)
    wall = time.perf_counter() - t0
    frames, ratios = ga_over_max(tr)
    return {"scene": case.scene, "seed": case.seed, "frames": int(len(tr.t)),
            "ratios": ratios.tolist(), "ratio_frames": frames.tolist(),
            "S_min": float(np.min(tr.S)), "S_min_t": float(tr.t[int(np.argmin(tr.S))]),
            "collisions": collision_frames(tr), "wall_s": wall}


def _run_figures(r: dict) -> dict:
    x = np.asarray(r["ratios"], float)
    worst = np.argsort(x, kind="stable")[:WORST]
    return {"S_min": r["S_min"], "S_min_t": r.get("S_min_t"), "ratio_p05": float(np.percentile(x, 5)) if x.size else None,
            "worst": [[int(r["ratio_frames"][k]), float(x[k])] for k in worst]}


def score(results: list[dict], scenes: list[str], floors: dict[str, float], population: int,
          budget: int) -> dict:
    """The trial's values, constraints and per-scene figures from its runs' results."""
    per = {}
    for name in scenes:
        rs = [r for r in results if r["scene"] == name]
        ratios = np.concatenate([np.asarray(r["ratios"], float) for r in rs]) if rs else np.zeros(0)
        per[name] = {
            "p05": float(np.percentile(ratios, 5)) if ratios.size else float("nan"),
            "mean": float(np.mean(ratios)) if ratios.size else float("nan"),
            "ratio_frames": int(ratios.size),
            "S_min": min(r["S_min"] for r in rs),
            "S_min_seed": min(rs, key=lambda r: r["S_min"])["seed"],
            "collisions": sum(r["collisions"] for r in rs),
            "seeds": {str(r["seed"]): _run_figures(r) for r in rs},
        }
    qualities = [(s["p05"] + s["mean"]) / 2 for s in per.values()]
    quality = min(qualities) if qualities and all(map(math.isfinite, qualities)) else 0.0
    constraints = []
    for name in scenes:
        floor = floors.get(name, 0.0)
        constraints.append((floor - per[name]["S_min"]) / max(abs(floor), 1e-3))
    constraints.append((population - budget) / budget)
    return {"values": [quality, float(population)], "constraints": constraints,
            "feasible": all(c <= 0 for c in constraints), "scenes": per,
            "wall_s": sum(r["wall_s"] for r in results),
            "frames": sum(r["frames"] for r in results)}
