"""The GA's means against a maximum that jumps to another peak (issue 21): peaks kept apart
(optimizer.niches), the first population seeded from a start-up exploration (seed_count,
seed_starts) and the planar planner's grid peak as an immigrant (planner_immigrant)."""

import numpy as np
import pytest

from amsipd.core.scan import best_configurations
from amsipd.preview.ga import INFEASIBLE, OneStepGA, niche_leaders
from amsipd.preview.pipeline import FrameOptimizer, start_configuration
from amsipd.schema.robot_scene import GAConfig
from helpers import ROOT
from helpers.fitness import TwoPeaks


def best_after_the_switch(niches: int, seed: int) -> float:
    """S of the GA's best in the frame where the peak at pi becomes the higher one (1.1 against
    1), after 100 frames where it was the lower (0.9): no random immigrants, no large steps."""
    cfg = GAConfig(population=30, elite=2, random_immigrants=0, large_mutation_fraction=0.0,
                   niches=niches, niche_radius_rad=0.5)
    ga = OneStepGA(TwoPeaks(), cfg, seed=seed)
    for _ in range(100):
        ga.step(np.array([0.9]))
    return ga.step(np.array([1.1])).S


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_second_peak_kept_is_the_best_the_frame_it_becomes_the_higher(seed):
    assert best_after_the_switch(2, seed) >= 0.99 * 1.1  # on the new maximum at once
    assert best_after_the_switch(0, seed) < 1.0 + 1e-9  # the plain GA still on the old peak


def test_niche_leaders_are_the_best_of_each_separate_peak():
    genes = np.array([[0.0, 1], [0.1, 1], [1.0, 1], [1.05, 1], [3.0, 1], [-3.1, 1], [0.05, -1]])
    fit = np.array([5.0, 4, 3, 2, 1, 0.5, 0.2])
    per = np.array([True, False])
    assert niche_leaders(genes, fit, per, 8, 0.5).tolist() == [0, 2, 4, 6]  # -3.1 is near 3.0
    assert niche_leaders(genes, fit, per, 2, 0.5).tolist() == [0, 2]
    assert niche_leaders(genes, fit, per, 8, 2.0).tolist() == [0, 4, 6]  # the other branch
    fit[0] = INFEASIBLE
    assert niche_leaders(genes, fit, per, 8, 0.5).tolist() == [1, 2, 4, 6]


def test_the_peaks_and_the_seeds_must_fit_the_population():
    with pytest.raises(ValueError, match=r"elite.*2 x niches 3.*population 10"):
        GAConfig(population=10, elite=2, random_immigrants=3, niches=3)
    GAConfig(population=10, elite=2, random_immigrants=3, niches=2)


def test_a_scene_file_with_more_seeds_than_individuals_names_the_field(tmp_path):
    from amsipd.schema.check import check_file

    text = (ROOT / "config" / "scenes" / "paper-planar4.yaml").read_text()
    bad = tmp_path / "paper-planar4.yaml"
    bad.write_text(text.replace("  population: 60\n", "  population: 60\n  seed_count: 61\n"))
    problems = check_file(bad)
    assert len(problems) == 1 and "optimizer.seed_count" in problems[0], problems
    assert "61 exceeds population 60 (allowed: 1..population)" in problems[0]


def test_the_first_population_starts_from_the_best_shapes_of_the_start_up_exploration(pa10):
    sc = pa10.scene
    first = sc.path.position(sc.preview_s)
    opt = FrameOptimizer(pa10, GAConfig(population=30, seed_count=20, seed_starts=2000), seed=4)
    best = best_configurations(pa10, first, grid=2000, seed=4, count=20)
    assert np.array_equal(opt.ga.genes[:20], best)
    # the default: the start's quick exploration, its best shape alone (as before)
    one = FrameOptimizer(pa10, GAConfig(population=30), seed=4)
    assert np.array_equal(one.ga.genes[0], best_configurations(pa10, first, grid=181, seed=4, count=1)[0])
    assert not np.array_equal(one.ga.genes[1], opt.ga.genes[1])


def test_the_planners_peaks_join_the_generation_of_its_re_planning_frame(planar):
    q = start_configuration(planar, 2)
    target = planar.scene.path.position(planar.scene.preview_s)
    opt = FrameOptimizer(planar, GAConfig(population=60, planner_immigrant=True), seed=2)
    peaks = opt.selector.planner.grid_peaks(target, 1.0 if q[-1] >= 0 else -1.0)
    assert 1 <= len(peaks) <= 3
    opt.step(0.0, q)  # frame 0 re-plans: the grid's best peaks at t* are in its generation
    for peak in peaks:
        assert np.any(np.all(opt.ga.ranked.genes == peak, axis=1))
    assert opt.selector.peak_for_ga(q, target) is None  # frame 1 does not re-plan
    plain = FrameOptimizer(planar, GAConfig(population=60), seed=2)
    plain.step(0.0, q)
    assert not np.any(np.all(plain.ga.ranked.genes == peaks[0], axis=1))


@pytest.mark.parametrize("t_s", [10.0 + 25 / 33, 11.03])
def test_the_planners_peaks_are_refined_past_the_grid(planar, t_s):
    """Near t = 10.8 s the best peak lies between the 91 grid's cells (4.67 on its nearest cell
    against 4.83 on a 361 grid): the refined peak is within 1 % of the fine grid's."""
    from amsipd.core.scan import scan
    from amsipd.preview.ga import ImaginaryArm
    from amsipd.preview.planner import ReachablePeakPlanner

    fit = ImaginaryArm(planar.arm, planar.scene)
    pl = ReachablePeakPlanner(fit, 91)
    target = planar.scene.path.position(t_s + planar.scene.preview_s)
    fine = scan(planar, target, grid=361)
    branch = 1.0 if fine.q[-1] >= 0 else -1.0
    coarse = pl._S_star(target, branch).max()
    S = fit(pl.grid_peaks(target, branch), target).S
    assert coarse < 0.98 * fine.S_max and S.max() >= 0.99 * fine.S_max, (coarse, S, fine.S_max)


def test_a_new_workpiece_is_a_new_grid(planar):
    from amsipd.preview.planner import ReachablePeakPlanner
    from amsipd.preview.ga import ImaginaryArm

    fit = ImaginaryArm(planar.arm, planar.scene)
    pl = ReachablePeakPlanner(fit, 31)
    target = planar.scene.path.position(1.0)
    first = pl._S_star(target, 1.0)
    assert pl._S_star(target, 1.0) is first  # cached within the frame
    fit.use_scene(planar.scene.with_workpiece(planar.scene.workpiece))
    assert pl._S_star(target, 1.0) is not first
