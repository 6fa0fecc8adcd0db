"""AMSIP evaluations per second, batched, on one core, against the straightforward
per-configuration implementation (amsipd.reference: a Python loop doing np.linalg.pinv and
np.linalg.svd) measured in the same run.

    python bench/bench_index.py [--json] [--n 200000] [--baseline 300] [--report FILE.json]

Two populations per arm: configurations with the hand on the path (what the GA evaluates: the
closure is applied before timing and is not counted) and uniformly random ones. The headline
figure ``<arm>_per_s`` is the lower of the two.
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


def bench(scene: str, n: int, n_base: int, seed: int) -> dict:
    w = load_world(scene)
    rng = np.random.default_rng(seed)
    pops = {"on_path": on_path(w, int(n * 1.6), rng)[:n], "random": w.arm.random_q(rng, n)}
    out = {}
    for name, q in pops.items():
        out[name + "_per_s"] = rate(lambda: evaluate(w.arm, w.scene, q), len(q))
    qb = pops["on_path"][:n_base]
    out["baseline_per_s"] = rate(lambda: reference_index_many(w.config.robot, w.config.scene, qb),
                                 len(qb), repeats=2)
    out["per_s"] = min(out["on_path_per_s"], out["random_per_s"])
    out["speedup"] = out["per_s"] / out["baseline_per_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--n", type=int, default=200_000, help="configurations per population")
    ap.add_argument("--baseline", type=int, default=300, help="configurations for the baseline")
    ap.add_argument("--seed", type=int, default=1)
    reportlib.add_argument(ap)
    args = ap.parse_args()
    run = reportlib.start()
    res = {arm: bench(scene, args.n, args.baseline, args.seed)
           for arm, scene in (("planar4", "paper-planar4"), ("pa10", "paper-pa10"))}
    report = {
        "planar4_per_s": res["planar4"]["per_s"], "pa10_per_s": res["pa10"]["per_s"],
        "planar4_speedup": res["planar4"]["speedup"], "pa10_speedup": res["pa10"]["speedup"],
        "detail": res, "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                                   "numpy": np.__version__, "threads": 1},
    }
    report = run.finish(report)
    reportlib.write(report, args.report)
    if not args.json:
        print(f"{'arm':8} {'on path /s':>12} {'random /s':>12} {'baseline /s':>12} {'speedup':>9}")
        for arm, r in res.items():
            print(f"{arm:8} {r['on_path_per_s']:12,.0f} {r['random_per_s']:12,.0f} "
                  f"{r['baseline_per_s']:12,.0f} {r['speedup']:8,.0f}x")
        print()
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
