"""The start-up's path check (amsipd.core.checks): the sparse first pass changes no answer."""

import numpy as np

from amsipd.core import checks
from amsipd.core.world import load_world


def test_the_sparse_first_pass_gives_the_full_grids_answer_point_by_point(monkeypatch):
    world = load_world("paper-planar4")
    arm = world.arm
    # points from well inside to beyond the 4 m reach, densest at its edge where few
    # configurations reach: some points reachable by many, some by few, some by none
    r = np.r_[np.linspace(0.05, 3.9, 20), np.linspace(3.95, 3.999, 30), np.linspace(4.01, 4.3, 10)]
    ang = np.linspace(-0.5, 3.6, 60)
    pts = np.c_[r * np.cos(ang), r * np.sin(ang)]
    monkeypatch.setattr(checks, "path_samples", lambda w: (np.arange(len(pts), dtype=float), pts))
    bad = {t for t, _ in checks.unreachable_path_points(world)}

    head = checks._free_joint_samples(arm, 0)
    head = np.concatenate([head, head])
    branch = np.r_[np.ones(len(head) // 2), -np.ones(len(head) // 2)]
    full = checks._planar_reached(arm, head, branch, pts)
    sparse = checks._planar_reached(arm, head[::checks.PLANAR_SPARSE], branch[::checks.PLANAR_SPARSE], pts)
    assert bad == {float(i) for i in np.flatnonzero(~full)}
    assert 0 < len(bad) < len(pts)  # the case has both kinds of point
    assert (full & ~sparse).any()  # and points only the second pass finds
