"""AMSIP evaluations per second, batched, on one core, against the straightforward
per-configuration implementation (amsipd.reference: a Python loop doing np.linalg.pinv and
np.linalg.svd) measured in the same run.

    python bench/bench_index.py [--json] [--n 200000] [--baseline 300] [--arms pa10,panda]
                                [--interleave ROUNDS] [--report FILE.json]

Two populations per arm: configurations with the hand on the path (what the GA evaluates: the
closure is applied before timing and is not counted) and uniformly random ones. The headline
figure ``<arm>_per_s`` is the lower of the two. The URDF arms (the Panda on panda-box, the LBR
iiwa 14 on iiwa-shelf: general chains, docs/robots.md) have no baseline row: the straightforward
implementation (amsipd.offline.reference) reads DH and planar tables only; issue 18 asks them
for at least 0.5 M evaluations/s on one core.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy loads

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import reportlib  # noqa: E402

from amsipd.core.closure import dls_project, planar_close  # noqa: E402
from amsipd.core.index import evaluate  # noqa: E402
from amsipd.core.world import load_world  # noqa: E402
from amsipd.offline.reference import reference_index_many  # noqa: E402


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--n", type=int, default=200_000, help="configurations per population")
    ap.add_argument("--baseline", type=int, default=300, help="configurations for the baseline")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--arms", default=",".join(ARMS), help=f"which arms (default: {','.join(ARMS)})")
    ap.add_argument("--interleave", type=int, default=0, metavar="ROUNDS",
                    help="time the arms in turn, ROUNDS times, the best of each (no baselines)")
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
    report = {
        **{f"{arm}_per_s": r["per_s"] for arm, r in res.items()},
        **{f"{arm}_speedup": r["speedup"] for arm, r in res.items() if r["speedup"] is not None},
        "detail": res, "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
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
        print()
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
