"""The object map (amsipd.perception.objectmap): what was seen accumulates, never seen is not
free to the safety layer (its own field) and free to the index, an obstacle that appears changes the map and its version, and the band codes (eqs. 9-10) agree
with the exact distance to the true polygon away from band boundaries; the grid works in the
index as a Workpiece's."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from amsipd.core import kernels as K
from amsipd.core.index import evaluate
from amsipd.core.world import load_world
from amsipd.perception.extract import ExtractConfig, extract_surface
from amsipd.perception.objectmap import MapConfig, ObjectMap, band_codes
from amsipd.perception.render import render_view
from amsipd.perception.calibration import pose_matrix
from helpers.perception_scene import HARD, OBSTACLE, camera, options, pose, workpiece_polygon

CFG = MapConfig(origin_m=(-0.8, 0.2), size_m=(3.6, 3.0), cell_m=0.005, dh_m=0.1, nk=3)


SEE = ExtractConfig(uniform_level=130)  # views of free space only are free (the levels are known)


def see(m: ObjectMap, calib, P, polys, seed=0, **kw):
    img = render_view(calib, P, polys, options=options(seed, **(kw or HARD)))
    res = extract_surface(img, calib, P, SEE)
    assert res.ok, res.message
    return m.update(res.outlines_m, calib.footprint_m(P))


def exact_sdf(m: ObjectMap, polys) -> np.ndarray:
    """Exact signed distance (m) at the cell centres to the union of polygons."""
    xs, ys = m.centres_m()
    h = m.config.cell_m
    fields = [K.polygon_field(np.ascontiguousarray(p, dtype=float), xs[0], ys[0], h, len(xs), len(ys)) for p in polys]
    # the union's signed distance: the nearer surface outside; inside, the polygons here are
    # disjoint, so a point is inside at most one of them
    return np.minimum.reduce(fields)


def cell(m: ObjectMap, xy):
    i, j = m.cells_of(np.asarray(xy, float))
    return int(i), int(j)


def test_seen_stays_known_and_unseen_is_free():
    calib = camera()
    m = ObjectMap(CFG)
    assert m.version == 0 and not m.known.any() and np.all(m.grid == CFG.nk + 1)
    P0, P1 = pose_matrix(1.2, 0.75, 0.0), pose_matrix(0.1, 1.35, 0.2)
    assert see(m, calib, P0, [workpiece_polygon()])
    first_known, first_obj, v0 = m.known.copy(), m.object.copy(), m.version
    assert first_known.sum() > 5000 and first_obj[first_known].any() and (~first_obj[first_known]).any()
    assert see(m, calib, P1, [workpiece_polygon()])
    assert m.version == v0 + 1
    # the first view's cells are still known, and (outside the second view) unchanged
    assert np.all(m.known[first_known])
    fp1 = m.known & ~first_known
    only_first = first_known & ~fp1
    assert np.array_equal(m.object[only_first], first_obj[only_first])
    # never seen: free, far from anything seen beyond the bands, whatever the true scene has there
    i, j = cell(m, (2.2, 2.5))  # deep inside the true workpiece, never in view
    assert not m.known[i, j] and not m.object[i, j] and m.grid[i, j] == CFG.nk + 1
    assert m.sdf_m[i, j] == pytest.approx(CFG.clamp_m)


def test_never_seen_is_not_free_to_the_safety_field_unless_declared():
    """The safety field (what the safety layer's clearance reads) counts never-seen cells as
    not free: negative there, and the distance to them outside; a declared-free polygon is known
    from the start; what a frame shows as free becomes free there once the field catches up
    (at most SAFE_EVERY updates later), an object at once (issue 22, item 1)."""
    from amsipd.perception.objectmap import SAFE_EVERY

    free = ((-0.8, 0.2), (2.8, 0.2), (2.8, 0.6), (-0.8, 0.6))  # a strip along the map's bottom
    m = ObjectMap(MapConfig(origin_m=CFG.origin_m, size_m=CFG.size_m, cell_m=CFG.cell_m,
                            dh_m=CFG.dh_m, nk=CFG.nk, known_free_m=(free,)))
    low, high = cell(m, (1.0, 0.3)), cell(m, (1.2, 0.9))
    assert m.known[low] and not m.known[high]
    assert m.safe_sdf_m[low] > 0 and m.safe_sdf_m[high] < 0  # declared free; never seen
    # in the strip 0.1 m under its top: 0.1 m from the never-seen (half a cell either way)
    assert m.safe_sdf_m[cell(m, (1.0, 0.5))] == pytest.approx(0.1, abs=CFG.cell_m)
    assert m.sdf_m[high] == pytest.approx(CFG.clamp_m) and m.grid[high] == CFG.nk + 1  # the index: free
    calib = camera()
    P = pose_matrix(1.22, 0.6, 0.1)  # over the block's underside and the free space under it
    for k in range(SAFE_EVERY):
        see(m, calib, P, [workpiece_polygon()], seed=k)
    seen_free = cell(m, (1.22, 0.45))
    seen_obj = cell(m, (1.22, 0.75))
    assert m.known[seen_free] and not m.object[seen_free] and m.safe_sdf_m[seen_free] > 0
    assert m.object[seen_obj] and m.safe_sdf_m[seen_obj] < 0
    snap = m.snapshot()
    wp = snap.workpiece(np.zeros((1, 2)))
    assert wp.sdf_m is snap.safe_sdf_m and wp.grid is snap.grid  # the safety layer's, the index's


def test_the_safety_layer_keeps_the_arm_out_of_never_seen_space():
    """A map that knows only a strip under the arm: the null space may not pull a body point
    out of the known strip, as it may not into an object."""
    from amsipd.core.index import clearance
    from amsipd.core.kinematics import frames
    from amsipd.preview.control import PreviewController
    from amsipd.schema.robot_scene import ControlConfig

    world = load_world("paper-planar4")
    arm = world.arm
    q0 = np.array([0.3, 0.4, -0.6, 0.3])
    o = frames(arm, q0)
    top = float(o[:-1, 1].max()) + 0.02  # known up to 2 cm above the body's highest joint
    free = ((-4.0, -4.0), (4.0, -4.0), (4.0, top), (-4.0, top))
    m = ObjectMap(MapConfig(origin_m=(-4.0, -4.0), size_m=(8.0, 8.0), cell_m=0.01, dh_m=0.1,
                            nk=3, known_free_m=(free,)))
    scene = world.scene.with_workpiece(m.snapshot().workpiece(np.zeros((1, 2))))
    # the judge: the map's safety field itself, whatever the workpiece hands the controller
    judge = world.scene.with_workpiece(dataclasses.replace(scene.workpiece, sdf_m=m.safe_sdf_m.copy()))
    ctl = PreviewController(arm, scene, ControlConfig(clearance_m=0.0, clearance_margin_m=0.0,
                                                      hand_clearance_m=0.0))
    r = o[-1]
    q_t = q0 + np.array([0.0, 0.0, 0.6, -0.6])  # a shape that lifts the third joint
    q, worst = q0.copy(), np.inf
    for _ in range(150):
        cmd = ctl.command(q, r, np.zeros(2), q_t, 0.01)
        q = q + (cmd.qdot if cmd.safe else 0.0) * 0.01
        worst = min(worst, float(clearance(arm, judge, q[None])[0][0]))
    free_ctl = PreviewController(arm, scene, ControlConfig(), safety=False)
    qf, lifted = q0.copy(), np.inf
    for _ in range(150):
        qf = qf + free_ctl.command(qf, r, np.zeros(2), q_t, 0.01).qdot * 0.01
        lifted = min(lifted, float(clearance(arm, judge, qf[None])[0][0]))
    assert lifted < -0.02  # without the safety layer the body goes into never-seen space
    assert worst >= -1e-9


def test_same_view_again_changes_little_and_nothing_unseen():
    calib = camera()
    m = ObjectMap(CFG)
    P = pose(1)
    see(m, calib, P, [workpiece_polygon()], seed=1)
    before, v = m.grid.copy(), m.version
    see(m, calib, P, [workpiece_polygon()], seed=2)  # other noise: cells on the edge may flip
    assert m.version in (v, v + 1)
    assert np.count_nonzero(before != m.grid) < 0.01 * m.known.sum()
    assert not m.update([], np.array([[10.0, 10.0], [11.0, 10.0], [11.0, 11.0]]))  # off the map


def test_an_obstacle_appearing_changes_the_map_and_the_version():
    calib = camera()
    m = ObjectMap(CFG)
    P = pose_matrix(1.22, 0.6, 0.1)  # the block's underside C-D and the free space under it
    see(m, calib, P, [workpiece_polygon()])
    v, grid = m.version, m.grid.copy()
    centre = OBSTACLE.mean(axis=0)
    i, j = cell(m, centre)
    assert m.known[i, j] and not m.object[i, j] and grid[i, j] >= 1
    assert see(m, calib, P, [workpiece_polygon(), OBSTACLE])
    assert m.version == v + 1
    assert m.object[i, j] and m.grid[i, j] == 0
    # 5 cm under the obstacle: was in u_3 (0.23 m from the block), now in u_1
    near = cell(m, (1.34, 0.42))
    assert m.known[near] and grid[near] == 3 and m.grid[near] == 1
    # the obstacle moves away: seen free again
    assert see(m, calib, P, [workpiece_polygon()])
    assert not m.object[i, j] and m.version == v + 2


def test_band_codes_agree_with_the_exact_distance():
    """After two sweeps along the path, every cell whose surroundings out to its distance were
    seen has the band code of the exact distance to the true polygon (plus the obstacle),
    except within a cell and a half of a band boundary."""
    calib = camera()
    m = ObjectMap(CFG)
    polys = [workpiece_polygon(), OBSTACLE]
    path = load_world("paper-planar4").scene.path
    for k, s in enumerate(np.linspace(0.0, path.length_m, 30)):
        x, y = path.at_arclength(s)
        for dy in (0.1, 0.4):
            see(m, calib, pose_matrix(x, y - dy, 0.3 * np.sin(3 * s)), polys, seed=k)
    d = exact_sdf(m, polys)
    h = CFG.cell_m
    # the map can know a cell's distance d only where everything within d of it was seen
    to_unseen = cv2.distanceTransform(m.known.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * h
    judged = m.known & (to_unseen > np.minimum(np.abs(d), CFG.clamp_m) + 2 * h)
    bounds = np.array([0.0] + [k * CFG.dh_m for k in range(1, CFG.nk + 1)])
    away = np.min(np.abs(d[..., None] - bounds), axis=-1) > 1.5 * h
    sel = judged & away
    exact = band_codes(d.astype(np.float32), CFG.dh_m, CFG.nk)
    counts = np.bincount(exact[sel], minlength=CFG.nk + 2)
    assert np.all(counts > 1000), counts  # every band is tested
    assert np.array_equal(m.grid[sel], exact[sel]), np.count_nonzero(m.grid[sel] != exact[sel])
    # the distance field itself, outside where it is not clamped: the boundary is known to the
    # cell (half a cell either way, more at a sharp corner), on average much better
    out = judged & (d > 0) & (d < CFG.clamp_m - 2 * h)
    err = np.abs(m.sdf_m[out] - d[out])
    assert err.max() < 1.5 * h and err.mean() < 0.3 * h, (err.max(), err.mean())
    assert np.all(m.sdf_m[judged & (d < -h)] < 0) and np.all(m.sdf_m[judged & (d > h)] > 0)
    assert m.grid.min() >= 0  # never undecided


def test_outline_cut_by_the_border_classifies_the_inside():
    """A frame in which the object runs out of the image on three sides: cells inside the
    object are object, cells in the free part free, including cells at the footprint's edge."""
    calib = camera()
    m = ObjectMap(CFG)
    P = pose_matrix(0.85, 1.2, 0.3)
    see(m, calib, P, [workpiece_polygon()])
    d = exact_sdf(m, [workpiece_polygon()])
    k = m.known
    assert k.sum() > 8000
    assert np.all(m.object[k & (d < -2 * CFG.cell_m)])
    assert not np.any(m.object[k & (d > 2 * CFG.cell_m)])


def test_uniform_frame_inside_the_object():
    """A view wholly inside the object (uniform dark), classified by uniform_level, makes the
    whole footprint object."""
    calib = camera()
    m = ObjectMap(CFG)
    P = pose_matrix(1.0, 2.4, 0.0)
    img = render_view(calib, P, [workpiece_polygon()], options=options(0, noise_sigma=3))
    res = extract_surface(img, calib, P, ExtractConfig(uniform_level=130))
    assert res.ok and res.polylines_m == ()
    assert m.update(res.outlines_m, calib.footprint_m(P))
    assert np.all(m.object[m.known]) and m.known.sum() > 8000


def test_snapshot_is_a_workpiece_for_the_index():
    """A map that has seen the whole workpiece, as a Workpiece: the index gives the same U as
    with the scene's exact polygon for configurations whose points are away from band
    boundaries (here: nearly all), and the snapshot does not change with the map."""
    world = load_world("paper-planar4")
    poly = workpiece_polygon()
    m = ObjectMap(CFG)
    big = np.array([[-0.8, 0.2], [2.8, 0.2], [2.8, 3.2], [-0.8, 3.2]])
    assert m.update([poly], big)  # outlines given directly: the whole plane seen
    snap = m.snapshot()
    assert not np.shares_memory(snap.grid, m.grid) and not np.shares_memory(snap.sdf_m, m.sdf_m)
    wp = snap.workpiece(poly)
    assert wp.version == m.version == 1 and wp.grid_h_m == CFG.cell_m
    scene = world.scene.with_workpiece(wp)
    rng = np.random.default_rng(3)
    q = world.arm.random_q(rng, 3000)
    u_map = evaluate(world.arm, scene, q).U
    u_exact = evaluate(world.arm, world.scene, q).U
    agree = np.isclose(u_map, u_exact)
    assert agree.mean() > 0.97
    m.update([], big)  # everything seen free now
    assert m.version == 2 and snap.version == 1 and snap.grid.min() == 0
