"""Time per GA generation (and per optimizer frame) of two or more ``optimizer`` blocks, on the
paper scenes and the shipped pose scenes, interleaved frame by frame so that the machine's load
hits every block alike.

    python bench/bench_ga.py [--scene paper-planar4 --scene paper-pa10] [--frames 330]
                             [--block before=docs/tune/ga-before.yaml --block after=scene]
                             [--seed 1] [--json] [--report FILE.json]

By default the paper scenes (a position task) and one pose scene per arm (POSE_SCENES: the
planar arm's pose, the PA10's and the Panda's, the iiwa's tool axis), whose generation includes
the closure onto the task (the planar pose closure; a chain's DLS projection onto all the
task's rows); their target is GENERATION_TARGET_MS mean.

One run of the offline simulator with the scene's own block gives the actual arm's states
(path time, q) for the first ``--frames`` frames; every block then replays the same states, one
FrameOptimizer each, stepping in turn: block A's frame f, block B's frame f, ... The generation
time is the GA's own (``Best.eval_time_s``: immigrants, evaluation of the population, selection,
crossover, mutation); the frame time adds the selector or planner (``FramePlan.eval_time_s``).
A block is ``LABEL=FILE`` (a YAML file with an ``optimizer`` mapping, e.g. a scene file or
``amsipd tune``'s best.yaml, or the bare mapping) or ``LABEL=scene`` (the scene's own block).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy loads

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import reportlib  # noqa: E402
import yaml  # noqa: E402

from amsipd.core.world import load_world  # noqa: E402
from amsipd.offline.simulate import run  # noqa: E402
from amsipd.preview.pipeline import FrameOptimizer  # noqa: E402
from amsipd.schema.robot_scene import GAConfig  # noqa: E402

FRAME_S = 1.0 / 33.0  # a generation has to fit the camera's frame
POSITION_SCENES = ("paper-planar4", "paper-pa10")
POSE_SCENES = ("paper-planar4-pose", "paper-pa10-pose", "panda-box-pose", "iiwa-shelf-axis")
GENERATION_TARGET_MS = 1.0  # a pose task's generation, the closure included: mean


def block(spec: str, world) -> tuple[str, GAConfig]:
    label, _, src = spec.partition("=")
    if not src or src == "scene":
        return label, world.config.scene.optimizer
    data = yaml.safe_load(Path(src).read_text())
    return label, GAConfig(**data.get("optimizer", data))


def stats(ms: np.ndarray) -> dict:
    return {"mean_ms": float(np.mean(ms)), "p50_ms": float(np.percentile(ms, 50)),
            "p90_ms": float(np.percentile(ms, 90)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(np.max(ms))}


def bench_scene(name: str, specs: list[str], frames: int, seed: int) -> dict:
    world = load_world(name)
    blocks = [block(s, world) for s in specs]
    tr = run(world, "ga", 0, seed, frames=frames)  # the actual arm's states to replay
    opts = [FrameOptimizer(world, cfg, seed) for _, cfg in blocks]
    gen = np.full((len(blocks), len(tr.t)), np.nan)
    frame = np.full((len(blocks), len(tr.t)), np.nan)
    for f, (t, q) in enumerate(zip(tr.t, tr.q)):
        for k, opt in enumerate(opts):
            plan = opt.step(float(t), q)
            frame[k, f] = 1e3 * plan.eval_time_s
            if plan.best is not None and plan.best.generation == opt.ga.generation:
                gen[k, f] = 1e3 * plan.best.eval_time_s
    out = {"scene": name, "arm": world.arm.name, "task": world.arm.task_kind,
           "frames": int(len(tr.t)), "seed": seed, "blocks": {}}
    if world.arm.task_kind != "position":
        out["generation_target_mean_ms"] = GENERATION_TARGET_MS
    for k, (label, cfg) in enumerate(blocks):
        g = gen[k][np.isfinite(gen[k])][1:]  # the first generation loads the kernels
        out["blocks"][label] = {"config": cfg.model_dump(), "generation": stats(g),
                                "frame": stats(frame[k][1:]),
                                "generations_over_frame": int(np.count_nonzero(g > 1e3 * FRAME_S))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--block", action="append", default=None, metavar="LABEL=FILE|scene")
    ap.add_argument("--frames", type=int, default=330)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    rec = reportlib.start()
    scenes = args.scene or [*POSITION_SCENES, *POSE_SCENES]
    specs = args.block or ["scene=scene"]
    t0 = time.perf_counter()
    results = [bench_scene(s, specs, args.frames, args.seed) for s in scenes]
    report = rec.finish({"frames": args.frames, "blocks": specs, "scenes": results,
                         "seconds": time.perf_counter() - t0})
    if args.json:
        print(reportlib.dumps(report))
    else:
        print(f"{'scene':19} {'arm':8} {'task':8} {'block':10} {'gen mean':>9} {'gen p50':>8} "
              f"{'gen p99':>8} {'gen max':>8} {'frame mean':>10} {'frame p99':>9}  (ms)  target")
        for r in results:
            for label, b in r["blocks"].items():
                g, fr = b["generation"], b["frame"]
                target = r.get("generation_target_mean_ms")
                met = "" if target is None else (
                    f"<= {target:g} mean: {'met' if g['mean_ms'] <= target else 'NOT met'}")
                print(f"{r['scene']:19} {r['arm']:8} {r['task']:8} {label:10} {g['mean_ms']:9.3f} "
                      f"{g['p50_ms']:8.3f} {g['p99_ms']:8.3f} {g['max_ms']:8.3f} "
                      f"{fr['mean_ms']:10.3f} {fr['p99_ms']:9.3f}  {met}")
        print(f"load average before {rec.load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}")
    reportlib.write(report, args.report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
