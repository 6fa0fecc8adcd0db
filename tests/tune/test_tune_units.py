"""amsipd tune's parts without a study: the parameters a trial runs, the references' cache key,
the score and the choice of the best (issue 21)."""

from __future__ import annotations

import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from amsipd.offline.simulate import reference_S_max, run
from amsipd.offline.tune import cache as refcache
from amsipd.offline.tune.study import best_trial
from amsipd.offline.tune.trial import Case, ga_config, run_case, score, with_optimizer
from amsipd.schema.robot_scene import GAConfig


def test_ga_config_rounds_and_keeps_the_immigrants_within_the_population():
    cfg = ga_config({"population": 40, "elite": 12, "random_immigrants": 80,
                     "mutation_sigma_rad": 0.0123456, "crossover_rate": 0.70000001})
    assert cfg.random_immigrants == 40 - 12 - 1  # elite + immigrants + 1 <= population
    assert cfg.mutation_sigma_rad == 0.0123 and cfg.crossover_rate == 0.7
    assert cfg.dls_iters == GAConfig().dls_iters  # not searched: the base's
    base = GAConfig(dls_iters=7)
    assert ga_config({"population": 100}, base).dls_iters == 7


def test_reference_key_follows_geometry_seed_and_code_not_the_optimizer(planar, pa10, tmp_path):
    grid = 361
    key = refcache.reference_key(refcache.reference_doc(planar, grid, 1))
    tuned = with_optimizer(planar, GAConfig(population=50, random_immigrants=5))
    assert refcache.reference_key(refcache.reference_doc(tuned, grid, 1)) == key
    # a planar grid has no randomness: one reference for every seed; a chain's starts do
    assert refcache.reference_key(refcache.reference_doc(planar, grid, 2)) == key
    assert (refcache.reference_key(refcache.reference_doc(pa10, 20000, 1))
            != refcache.reference_key(refcache.reference_doc(pa10, 20000, 2)))
    assert refcache.reference_key(refcache.reference_doc(planar, 181, 1)) != key
    moved = planar.config.scene.model_copy(update={"preview_s": 9.0})
    other = SimpleNamespace(config=SimpleNamespace(scene=moved, robot=planar.config.robot),
                            arm=planar.arm)
    assert refcache.reference_key(refcache.reference_doc(other, grid, 1)) != key
    # the code: a changed line of the numeric core is another hash
    root = tmp_path / "amsipd"
    shutil.copytree(refcache.PACKAGE / "core", root / "core")
    (root / "offline" / "tune").mkdir(parents=True)
    shutil.copy(refcache.PACKAGE / "offline" / "simulate.py", root / "offline")
    shutil.copy(refcache.PACKAGE / "offline" / "tune" / "cache.py", root / "offline" / "tune")
    h = refcache.code_hash(root)
    assert h == refcache.code_hash()
    with open(root / "core" / "scan.py", "a") as fh:
        fh.write("\n# changed\n")
    assert refcache.code_hash(root) != h


def test_cache_keeps_values_exactly_and_leaves_no_temporary_file(tmp_path):
    store = refcache.ReferenceCache(tmp_path / "c")
    vals = {0: 4.591234567890123, 33: 0.1 + 0.2}
    store.store("k", {"what": 1}, vals)
    store.store("k", {"what": 1}, {66: 2.0})
    assert store.load("k") == vals | {66: 2.0}
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["k.json"]
    (tmp_path / "c" / "k.json").write_text("{half")  # a damaged file is computed again
    assert store.load("k") == {}


def test_a_trial_measures_what_simulate_scan_every_measures(planar):
    """run_case with the cached references gives the same GA / max as simulate's own scans."""
    frames, every, seed = 12, 11, 2
    ref = {f: reference_S_max(planar, f, 361, seed) for f in range(0, frames, every)}
    key = refcache.reference_key(refcache.reference_doc(planar, 361, 0))
    cfg = GAConfig(population=60, random_immigrants=10)
    res = run_case(Case(planar.config, key, seed, frames, every), cfg.model_dump(), ref)
    tr = run(with_optimizer(planar, cfg), "ga", every, seed, frames=frames)
    has = np.isfinite(tr.S_max) & (tr.S_max > 0)
    assert res["frames"] == frames == len(tr.t)
    assert res["ratios"] == (tr.S_ga[has] / tr.S_max[has]).tolist()
    assert res["S_min"] == float(np.min(tr.S))


def _result(scene, seed, ratios, s_min):
    return {"scene": scene, "seed": seed, "ratios": ratios, "S_min": s_min, "collisions": 0,
            "ratio_frames": list(range(0, 11 * len(ratios), 11)), "frames": 10, "wall_s": 0.1}


def test_score_pools_seeds_and_holds_the_floor_and_the_budget():
    res = [_result("a", 1, [1.0] * 19 + [0.9], 3.0), _result("a", 2, [1.0] * 20, 2.6),
           _result("b", 1, [0.99] * 20, 0.05)]
    s = score(res, ["a", "b"], {"a": 2.5, "b": 0.02}, population=200, budget=200)
    assert s["scenes"]["a"]["ratio_frames"] == 40 and s["scenes"]["a"]["S_min"] == 2.6
    assert s["scenes"]["a"]["S_min_seed"] == 2
    assert s["scenes"]["a"]["p05"] == pytest.approx(np.percentile([1.0] * 39 + [0.9], 5))
    assert s["values"][0] == pytest.approx(min((s["scenes"]["a"]["p05"] + s["scenes"]["a"]["mean"]) / 2,
                                               0.99))
    assert s["scenes"]["a"]["seeds"]["1"]["worst"][0] == [19 * 11, 0.9]  # frame, ratio
    assert s["feasible"]
    assert not score(res, ["a", "b"], {"a": 2.7}, 200, 200)["feasible"]  # a seed under its floor
    assert not score(res, ["a", "b"], {}, 210, 200)["feasible"]  # over the budget


def test_best_is_the_best_feasible_then_the_smaller_population():
    def t(n, q, pop, feas, viol=0.0):
        return SimpleNamespace(number=n, values=[q, pop],
                               user_attrs={"feasible": feas, "constraints": [viol]})
    trials = [t(0, 0.99, 200, True), t(1, 0.995, 150, True), t(2, 0.999, 300, False, 0.5),
              t(3, 0.995, 120, True)]
    assert best_trial(trials).number == 3
    assert best_trial([t(0, 0.9, 100, False, 0.2), t(1, 0.99, 100, False, 0.5)]).number == 0
    assert best_trial([]) is None


def test_the_selector_floor_reaches_the_chain_selector_and_a_retune(pa10):
    from amsipd.preview.pipeline import FrameOptimizer
    from amsipd.preview.selector import TargetSelector

    opt = FrameOptimizer(pa10, GAConfig(population=20, random_immigrants=2, selector_min_S=0.03))
    assert isinstance(opt.selector, TargetSelector) and opt.selector.min_S == 0.03
    opt.retune(GAConfig(population=20, random_immigrants=2, selector_min_S=0.01))
    assert opt.selector.min_S == 0.01
    assert FrameOptimizer(pa10, GAConfig(population=20, random_immigrants=2)).selector.min_S == 0.0


@pytest.mark.slow
def test_evidence_the_selector_floor_keeps_the_pa10_arm_free_on_seed_2(pa10):
    """The whole path, seed 2 (about 10 s): with no floor the actual arm passes through
    S = E = 0.0002 at t = 14 s; with the shipped paper-pa10 block S stays >= 0.02."""
    plain = run(with_optimizer(pa10, GAConfig()), "ga", 0, 2)
    assert plain.S.min() < 0.01
    tuned = run(pa10, "ga", 0, 2)
    assert tuned.S.min() >= 0.02
