"""AMSIP evaluations per second, batched, on one core, against the straightforward
per-configuration implementation (amsipd.reference: a Python loop doing np.linalg.pinv and
np.linalg.svd) measured in the same run.

    python bench/bench_index.py [--json] [--n 200000] [--baseline 300] [--arms pa10,panda]
                                [--interleave ROUNDS] [--no-pose] [--report FILE.json]

Two populations per arm: configurations with the hand on the path (what the GA evaluates: the
closure is applied before timing and is not counted) and uniformly random ones. The headline
figure ``<arm>_per_s`` is the lower of the two. The URDF arms (the Panda on panda-box, the LBR
iiwa 14 on iiwa-shelf: general chains, docs/robots.md) have no baseline row: the straightforward
implementation (amsipd.offline.reference) reads DH and planar tables only; issues 18 and 28 ask
every 7-DoF arm for at least 0.5 M evaluations/s on one core.

The pose task (issue 28; unless --no-pose): ``<arm>_pose_per_s``, the index in the null space
of the TCP's 6 rows (3 planar) on the same two populations, and ``<arm>_pose_closures_per_s``,
the pose closure in a row of its own: the planar arm's (the wrist from the hand's angle, then
the 2-link closure) from random free joints, a chain's DLS onto x_d with the GA's steps
(ImaginaryArm's dls_iters) from shapes 0.02 rad off a solution (the GA's population a frame
later), with the share that reaches the pose.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy loads

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import dataclasses  # noqa: E402
import inspect  # noqa: E402

import numpy as np  # noqa: E402
import reportlib  # noqa: E402

from amsipd.core.closure import dls_project, planar_close, planar_pose_close  # noqa: E402
from amsipd.core.index import evaluate  # noqa: E402
from amsipd.core.task import pack_target, tcp_pose  # noqa: E402
from amsipd.core.world import build_arm, load_world  # noqa: E402
from amsipd.offline.reference import reference_index_many  # noqa: E402
from amsipd.preview.ga import ImaginaryArm  # noqa: E402

GA_DLS_ITERS = inspect.signature(ImaginaryArm).parameters["dls_iters"].default


ARMS = {"planar4": "paper-planar4", "pa10": "paper-pa10", "panda": "panda-box",
        "iiwa14": "iiwa-shelf"}  # arm -> the scene it is timed on


def on_path(world, count, rng):
    arm, path = world.arm, world.scene.path
    targets = path.at_arclength(rng.uniform(0, path.length_m, count))
    if arm.kind == "planar":
        q, ok = planar_close(arm, targets, rng.uniform(-np.pi, np.pi, (count, 2)),
                             rng.choice([-1.0, 1.0], count))
    else:
        q, ok = dls_project(arm, arm.random_q(rng, count), targets, iters=30)
    return q[ok]


def rate(fn, count, repeats=5):
    fn()  # warm (numba compile/cache load)
    best = min(_timed(fn) for _ in range(repeats))
    return count / best


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def populations(scene: str, n: int, seed: int):
    w = load_world(scene)
    rng = np.random.default_rng(seed)
    return w, {"on_path": on_path(w, int(n * 1.6), rng)[:n], "random": w.arm.random_q(rng, n)}


def interleaved(arms: list[str], n: int, seed: int, rounds: int) -> dict:
    """Each arm's populations timed in turn, ``rounds`` times, the best of each: on a machine
    that others share, a burst of their load hits every arm alike (baselines: none)."""
    cases = {arm: populations(ARMS[arm], n, seed) for arm in arms}
    best = {(arm, p): np.inf for arm in arms for p in ("on_path", "random")}
    for _ in range(rounds + 1):  # the first round warms (numba's cache load)
        for arm, (w, pops) in cases.items():
            for p, q in pops.items():
                best[arm, p] = min(best[arm, p], _timed(lambda: evaluate(w.arm, w.scene, q)) / len(q))
    out = {}
    for arm in arms:
        r = {f"{p}_per_s": 1.0 / best[arm, p] for p in ("on_path", "random")}
        r["per_s"] = min(r.values())
        r["baseline_per_s"] = r["speedup"] = None
        out[arm] = r
    return out


def bench(scene: str, n: int, n_base: int, seed: int) -> dict:
    w, pops = populations(scene, n, seed)
    out = {}
    for name, q in pops.items():
        out[name + "_per_s"] = rate(lambda: evaluate(w.arm, w.scene, q), len(q))
    out["per_s"] = min(out["on_path_per_s"], out["random_per_s"])
    if w.arm.kind == "urdf":
        out["baseline_per_s"] = out["speedup"] = None
        return out
    qb = pops["on_path"][:n_base]
    out["baseline_per_s"] = rate(lambda: reference_index_many(w.config.robot, w.config.scene, qb),
                                 len(qb), repeats=2)
    out["speedup"] = out["per_s"] / out["baseline_per_s"]
    return out


def pose_world(world):
    """The scene's world with the arm's task the TCP's pose (its tool, if the scene has one)."""
    sc = world.config.scene
    arm = build_arm(world.config.robot, getattr(sc, "tool", None), "pose")
    return dataclasses.replace(world, arm=arm)


def bench_pose(scene: str, n: int, seed: int) -> dict:
    """The pose task's index rate (the two populations) and its closure's rate."""
    w, pops = populations(scene, n, seed)
    pw = pose_world(w)
    arm = pw.arm
    out = {f"{p}_per_s": rate(lambda: evaluate(arm, pw.scene, q), len(q)) for p, q in pops.items()}
    out["per_s"] = min(out["on_path_per_s"], out["random_per_s"])
    rng = np.random.default_rng(seed)
    q_true = pops["on_path"][: max(1, n // 4)]
    p, R = tcp_pose(arm, q_true)
    x_d = pack_target(arm, p[:, : arm.m], R)
    if arm.kind == "planar":
        head = rng.uniform(-np.pi, np.pi, (len(q_true), arm.n - 3))
        branch = rng.choice([-1.0, 1.0], len(q_true))
        fn = lambda: planar_pose_close(arm, x_d, head, branch)  # noqa: E731
        out["closure"] = "planar pose: the wrist from the hand's angle, 2-link"
    else:
        q0 = np.clip(q_true + rng.normal(scale=0.02, size=q_true.shape), arm.lower_rad, arm.upper_rad)
        fn = lambda: dls_project(arm, q0, x_d, iters=GA_DLS_ITERS)  # noqa: E731
        out["closure"] = f"DLS onto the pose, {GA_DLS_ITERS} steps from 0.02 rad off"
    out["closures_per_s"] = rate(fn, len(q_true))
    out["closure_reached"] = float(np.mean(fn()[1]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--n", type=int, default=200_000, help="configurations per population")
    ap.add_argument("--baseline", type=int, default=300, help="configurations for the baseline")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--arms", default=",".join(ARMS), help=f"which arms (default: {','.join(ARMS)})")
    ap.add_argument("--interleave", type=int, default=0, metavar="ROUNDS",
                    help="time the arms in turn, ROUNDS times, the best of each (no baselines)")
    ap.add_argument("--no-pose", action="store_true", help="leave out the pose task's rows")
    reportlib.add_argument(ap)
    args = ap.parse_args()
    run = reportlib.start()
    arms = [a for a in args.arms.split(",") if a]
    unknown = sorted(set(arms) - set(ARMS))
    if unknown:
        ap.error(f"--arms: {', '.join(unknown)} (allowed: {', '.join(ARMS)})")
    if args.interleave:
        res = interleaved(arms, args.n, args.seed, args.interleave)
    else:
        res = {arm: bench(ARMS[arm], args.n, args.baseline, args.seed) for arm in arms}
    pose = {} if args.no_pose else {arm: bench_pose(ARMS[arm], args.n, args.seed) for arm in arms}
    report = {
        **{f"{arm}_per_s": r["per_s"] for arm, r in res.items()},
        **{f"{arm}_speedup": r["speedup"] for arm, r in res.items() if r["speedup"] is not None},
        **{f"{arm}_pose_per_s": r["per_s"] for arm, r in pose.items()},
        **{f"{arm}_pose_closures_per_s": r["closures_per_s"] for arm, r in pose.items()},
        "detail": res, "pose": pose,
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "threads": 1},
    }
    report = run.finish(report)
    reportlib.write(report, args.report)
    if not args.json:
        print(f"{'arm':8} {'on path /s':>12} {'random /s':>12} {'baseline /s':>12} {'speedup':>9}")
        for arm, r in res.items():
            base = "-" if r["baseline_per_s"] is None else f"{r['baseline_per_s']:,.0f}"
            speedup = "-" if r["speedup"] is None else f"{r['speedup']:,.0f}x"
            print(f"{arm:8} {r['on_path_per_s']:12,.0f} {r['random_per_s']:12,.0f} "
                  f"{base:>12} {speedup:>9}")
        if pose:
            print(f"\n{'pose task':12} {'on path /s':>12} {'random /s':>12} {'closures /s':>12} "
                  f"{'reached':>8}  closure")
            for arm, r in pose.items():
                print(f"{arm:12} {r['on_path_per_s']:12,.0f} {r['random_per_s']:12,.0f} "
                      f"{r['closures_per_s']:12,.0f} {r['closure_reached']:8.3f}  {r['closure']}")
        print()
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
