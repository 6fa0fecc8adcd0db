"""The hand path from the camera (amsipd.perception.surface_path): stitched onto the path's
arclength at the hand, corners the blur rounded restored, round surfaces left round, the end
where the path ends, a surface that is not the hand's refused."""

from __future__ import annotations

import numpy as np

from amsipd.offline.runlog import path_distance_m
from amsipd.perception.surface_path import SurfacePath, SurfacePathConfig, sharpen_corners


def _seen(path, s_lo, s_hi, rng, noise_m=0.00015, round_m=0.003):
    """The true path between two arclengths as a camera sees it: points every 2.5 mm (a pixel
    of config/planar4_camera.yaml) with noise (0.15 mm: the extraction's mean error there,
    0.06 px, bench_vision), each corner rounded over ``round_m``."""
    s = np.arange(max(s_lo, 0.0), min(s_hi, path.length_m), 0.0025)
    pts = path.at_arclength(s)
    for c in path.cum_s_m[1:-1]:
        near = np.abs(s - c) < round_m
        if near.any():
            pts[near] = (path.at_arclength(c - round_m) + path.at_arclength(c + round_m)) / 2
    return pts + rng.normal(0, noise_m, pts.shape)


def _config(path):
    v = path.vertices_m
    return SurfacePathConfig(tuple(v[0]), tuple(v[1] - v[0]), path.speed_m_s, path.length_m)


def test_the_path_follows_the_surface_and_keeps_its_arclength(planar):
    p = planar.scene.path
    sp = SurfacePath(_config(p))
    rng = np.random.default_rng(5)
    worst_across = worst_along = 0.0
    for t in np.arange(0.0, p.duration_s, 1 / 33):
        s = t * p.speed_m_s
        assert sp.update([_seen(p, s - 0.2, s + 0.8, rng)], [False], s)
        here = sp.path.at_arclength(s)
        worst_across = max(worst_across, path_distance_m(p.vertices_m, here[None])[0])
        worst_along = max(worst_along, float(np.linalg.norm(here - p.at_arclength(s))))
    assert worst_across < 0.0008  # on the true path
    # and near where it should be along it: arclength measured along a seen surface drifts a
    # at each corner and with the noise (6.3 mm here; 2.4 mm over the path from real images)
    assert worst_along < 0.01
    assert sp.misses == 0


def test_rounded_corners_are_restored_and_round_surfaces_are_left_alone(planar):
    p = planar.scene.path
    rng = np.random.default_rng(1)
    pts = _seen(p, 0.5, 1.0, rng, noise_m=0.0002, round_m=0.004)
    sharp = sharpen_corners(pts)
    corner = p.vertices_m[1]
    assert np.linalg.norm(pts - corner, axis=1).min() > 0.001  # rounded off by the blur
    assert np.linalg.norm(sharp - corner, axis=1).min() < 0.0008  # restored
    arc = 0.1 * np.stack([np.cos(np.linspace(0, 1.5, 120)), np.sin(np.linspace(0, 1.5, 120))], axis=1)
    arc += rng.normal(0, 0.0002, arc.shape)
    np.testing.assert_array_equal(sharpen_corners(arc), arc)


def test_the_path_ends_where_it_ends(planar):
    """Past the path's length the hand's arclength is held at the end: the kept surface does
    not creep on frame after frame (the surface itself goes on)."""
    p = planar.scene.path
    sp = SurfacePath(_config(p))
    rng = np.random.default_rng(2)
    assert sp.update([_seen(p, 0.0, p.length_m, rng)], [False], 0.0)  # all of it in view once
    for t in np.arange(45.0, 60.0, 1 / 33):
        s = t * p.speed_m_s
        longer = np.vstack([_seen(p, s - 0.3, p.length_m, rng), p.vertices_m[-1] + np.outer(np.arange(1, 80) * 0.0025, [1, 0])])
        sp.update([longer], [False], s)
    assert sp.path.cum_s_m[-1] <= p.length_m + 1e-9
    assert np.linalg.norm(sp.path.position(1e9) - p.vertices_m[-1]) < 0.01


def test_a_surface_away_from_the_hand_is_not_its_path(planar):
    p = planar.scene.path
    sp = SurfacePath(_config(p))
    rng = np.random.default_rng(4)
    assert sp.update([_seen(p, 0.0, 0.5, rng)], [False], 0.0)
    version, path = sp.version, sp.path
    far = _seen(p, 0.0, 0.5, rng) + np.array([0.0, -0.05])  # 5 cm off: another edge
    assert not sp.update([far], [False], 0.01)
    assert sp.version == version and sp.path is path and sp.misses == 1
