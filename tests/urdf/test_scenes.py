"""The URDF arms' scenes (issue 18, item 5): the path reachable within the joint limits, a
collision-free (S > 0) shape at every sampled point of it, and what the method is for: the
AMSI-optimal shape (E alone) puts the body into the bands, the AMSIP optimum does not. The
closed-loop runs (simulate, the daemon) are checked by their commands in docs/robots.md."""

from __future__ import annotations

import numpy as np
import pytest

from amsipd.core.closure import dls_project
from amsipd.core.index import evaluate
from amsipd.core.world import load_world

SCENES = ("panda-box", "iiwa-shelf")


@pytest.fixture(scope="module", params=SCENES)
def world(request):
    return load_world(request.param)


def test_the_path_is_reachable_within_limits_and_free_somewhere_everywhere(world):
    arm, path = world.arm, world.scene.path
    rng = np.random.default_rng(5)
    lowest_s = np.inf
    for t in np.linspace(0, path.duration_s, 9):
        q, ok = dls_project(arm, arm.random_q(rng, 3000), path.position(t), iters=30)
        assert ok.mean() > 0.2, (t, ok.mean())
        q = q[ok]
        assert np.all((q >= arm.lower_rad) & (q <= arm.upper_rad))
        lowest_s = min(lowest_s, float(np.max(evaluate(arm, world.scene, q).S)))
    assert lowest_s > 0, lowest_s


def test_the_amsi_optimum_enters_the_bands_somewhere(world):
    arm, path = world.arm, world.scene.path
    rng = np.random.default_rng(6)
    worst_u = 0.0
    for t in np.linspace(0, path.duration_s, 5):
        q, ok = dls_project(arm, arm.random_q(rng, 5000), path.position(t), iters=30)
        r = evaluate(arm, world.scene, q[ok])
        worst_u = min(worst_u, float(r.U[np.argmax(r.E)]))
    assert worst_u < 0, "the E-optimal shape keeps out of the bands: the scene shows nothing"
