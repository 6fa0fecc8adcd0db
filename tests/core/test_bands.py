"""The object's signed distance and the bands of eqs. 9-10 are defined once (amsipd.core.bands)
and every consumer uses that definition: the index's kernels, the object map's grid, the viewer
and the ground truth. Checked against the reference oracle, which is written apart."""

from __future__ import annotations

import numpy as np

from amsipd.core import bands
from amsipd.core.index import evaluate
from amsipd.offline.reference import distance_to_object, point_potential
from amsipd.perception.objectmap import MapConfig, ObjectMap

DH_M = (0.1, 0.13, 0.07, 0.03, 0.25)  # 0.13 and 0.07: a float32 quotient rounds across k dh


def _near_boundaries(dh_m: float, nk: int, dtype) -> np.ndarray:
    """Distances at and a few ulps either side of 0 and every k dh, in ``dtype``."""
    out = []
    for b in [0.0] + [k * dh_m for k in range(1, nk + 1)]:
        x = np.array(b, dtype)
        out.append(x)
        lo = hi = x
        for _ in range(4):
            lo, hi = np.nextafter(lo, dtype(-1)), np.nextafter(hi, dtype(1))
            out += [lo, hi]
    return np.array(out, dtype)


def test_the_points_distance_is_the_oracles(planar, rng):
    obj = planar.config.scene.object
    pts = rng.uniform([-1, 0], [3, 3.5], (2000, 2))
    d = bands.polygon_sdist_points(planar.scene.polygon_m, pts)
    for p, di in zip(pts, d):
        dist, inside = distance_to_object(obj, p)
        assert inside == (di < 0), p
        if not inside:
            assert abs(di - dist) < 1e-12, p
    assert (d < 0).any() and (d > 0).any()


def test_one_band_rule_at_every_boundary(planar):
    """float32 (the object map's field) and float64 distances at the band boundaries: the band
    of eq. 9 is the one the inequality (k-1) dh <= d < k dh gives for the distance's value."""
    pot = planar.config.scene.potential
    nk = len(pot.v)
    for dh in DH_M:
        p = pot.model_copy(update={"dh_m": dh})
        for dtype in (np.float32, np.float64):
            d = _near_boundaries(dh, nk, dtype)
            oracle = [point_potential(p, float(x), float(x) < 0) for x in d]
            values = bands.band_values(d, np.zeros(d.shape, bool), pot.v0, np.asarray(pot.v), dh)
            assert values.tolist() == oracle, (dh, dtype)
            codes = bands.band_codes(d, dh, nk)
            by_code = [pot.v0, *pot.v, 0.0]
            assert [by_code[c] for c in codes] == oracle, (dh, dtype)


def test_the_object_map_grid_is_the_rule_on_its_field():
    """The object map's band grid is :func:`band_codes` of its own distance field, cell by cell
    (dh 0.13: float32 distances whose quotient rounds across a boundary occur)."""
    cfg = MapConfig(origin_m=(0.0, 0.0), size_m=(1.0, 1.0), cell_m=0.01, dh_m=0.13, nk=3)
    m = ObjectMap(cfg)
    square = np.array([[0.4, 0.4], [0.6, 0.4], [0.6, 0.6], [0.4, 0.6]])
    footprint = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert m.update([square], footprint)
    assert np.array_equal(m.grid, bands.band_codes(m.sdf_m, cfg.dh_m, cfg.nk))
    assert set(np.unique(m.grid)) == {0, 1, 2, 3, 4}


def test_the_index_uses_the_rule(planar, rng):
    """U of the index (its kernel, exact distances where its grid is undecided) is the sum of
    band_values over the specified points' exact distances."""
    from amsipd.core.kinematics import specified_points

    arm, sc = planar.arm, planar.scene
    q = arm.random_q(rng, 500)
    pts = specified_points(arm, q)[..., :2]
    d = bands.polygon_sdist_points(sc.polygon_m, pts)
    pen = np.repeat(arm.seg_pen_only, arm.per_link)
    U = bands.band_values(d, pen, sc.v0, sc.v, sc.dh_m).sum(axis=-1)
    np.testing.assert_allclose(evaluate(arm, sc, q).U, U, atol=1e-9)
