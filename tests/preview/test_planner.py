"""The reachable-peak planner: its way stays in free space and ends in the chosen region."""

import numpy as np

from amsipd.preview.ga import ImaginaryArm
from amsipd.preview.planner import ReachablePeakPlanner
from amsipd.preview.pipeline import start_configuration


def test_way_is_free_continuous_and_better_at_t_star(planar):
    arm, sc = planar.arm, planar.scene
    fit = ImaginaryArm(arm, sc)
    planner = ReachablePeakPlanner(fit, grid=61)
    q0 = start_configuration(planar, 0)
    start = fit.genes_of(q0)
    now, star = sc.path.position(0.0), sc.path.position(sc.preview_s)
    way, S_goal = planner.plan(start, [now], star)
    assert np.allclose(way[0], start, atol=planner.h)
    assert np.all(way[:, -1] == start[-1])  # the elbow branch is kept
    steps = np.abs(np.diff(way[:, :2], axis=0))
    assert steps.max() <= planner.h * 1.0001  # neighbouring cells: no jump across the region
    assert np.all(fit(way[1:], now).fitness > 0)  # every waypoint is free with the hand at r_d(t)
    assert S_goal >= float(fit(start[None], star).fitness[0])


def test_regions_join_across_the_continuous_edge(planar):
    planner = ReachablePeakPlanner(ImaginaryArm(planar.arm, planar.scene), grid=31)
    mask = np.zeros((31, 31), bool)
    mask[0, 5] = mask[-1, 5] = True  # two cells at q1 = -pi and q1 = +pi - h
    labels = planner._regions(mask)
    assert labels[0, 5] == labels[-1, 5] != 0
