"""What the viewer draws, as numpy arrays (no Foxglove types): the scene that changes only with
the workpiece (:class:`VizScene`: the object, its bands, the desired path) and one frame's arrays
(:class:`VizFrame`: both arms, the tool frame, r_d(t), r_d(t*), the specified points and their
band codes),
made from amsipd's models by :func:`viz_scene` and :func:`viz_frame`; and the band outlines of
a planar object (marching squares over its signed distance). Distances and band codes are the
core's (:mod:`amsipd.core.bands`). Planar arms (m = 2) are drawn in the x-y plane at z = 0;
spatial arms (m = 3) in 3D with the object's boxes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.bands import band_codes, boxes_sdist_points, polygon_sdist_points
from ..core.kinematics import frames, specified_points
from ..core.task import tcp_pose


def contour_segments(x: np.ndarray, y: np.ndarray, f: np.ndarray, level: float) -> np.ndarray:
    """Marching squares: the segments (S, 2, 2) where ``f`` (nx, ny) on the grid ``x`` (nx,) x
    ``y`` (ny,) crosses ``level``, linearly interpolated along the cell edges."""
    below = f < level
    X, Y = np.meshgrid(x, y, indexing="ij")

    def cross(i0, j0, i1, j1):  # crossing point and mask along the edge (i0,j0)-(i1,j1)
        f0, f1 = f[i0, j0], f[i1, j1]
        m = below[i0, j0] != below[i1, j1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(m, (level - f0) / (f1 - f0), 0.0)
        pt = np.stack([X[i0, j0] + t * (X[i1, j1] - X[i0, j0]),
                       Y[i0, j0] + t * (Y[i1, j1] - Y[i0, j0])], axis=-1)
        return pt, m

    s0, s1 = slice(0, -1), slice(1, None)
    edges = [cross(s0, s0, s1, s0), cross(s0, s1, s1, s1),   # bottom, top
             cross(s0, s0, s0, s1), cross(s1, s0, s1, s1)]   # left, right
    pts = np.stack([e[0] for e in edges], axis=-2).reshape(-1, 4, 2)
    mask = np.stack([e[1] for e in edges], axis=-1).reshape(-1, 4)
    n = mask.sum(-1)
    two = n == 2
    order = np.argsort(~mask[two], axis=-1, kind="stable")[:, :2]
    segs = [np.take_along_axis(pts[two], order[..., None], axis=1)]
    four = n == 4
    if four.any():  # saddle: bottom-left and top-right
        segs += [pts[four][:, [0, 2]], pts[four][:, [1, 3]]]
    return np.concatenate(segs, axis=0)


def polygon_band_outlines(poly_m, dh_m: float, nk: int, cell_m: float | None = None) -> list:
    """The outer boundaries of the bands u_1..u_nk of a polygon (at d = k dh), as segments
    (S, 2, 2) per band, from the signed distance on a grid of ``cell_m`` (default dh / 5)."""
    poly = np.asarray(poly_m, float)
    h = dh_m / 5.0 if cell_m is None else cell_m
    margin = nk * dh_m + 2 * h
    lo, hi = poly.min(0) - margin, poly.max(0) + margin
    x = np.arange(lo[0], hi[0] + h, h)
    y = np.arange(lo[1], hi[1] + h, h)
    X, Y = np.meshgrid(x, y, indexing="ij")
    f = polygon_sdist_points(poly, np.stack([X, Y], -1))
    return [contour_segments(x, y, f, k * dh_m) for k in range(1, nk + 1)]



@dataclass(frozen=True)
class VizScene:
    """What changes only with the workpiece: ``polygon_m`` (k, 2) or ``boxes_m`` (B, 2, 3)
    (min, max corners), the band width ``dh_m`` and count ``nk`` (eqs. 9-10), the desired path's
    vertices ``path_m`` (p, m) and a ``version`` (the workpiece's)."""

    path_m: np.ndarray
    dh_m: float
    nk: int
    polygon_m: np.ndarray | None = None
    boxes_m: np.ndarray | None = None
    version: int = 0
    # an object map instead (planar): its signed distance (nx, ny) m (< 0 inside) on cells of
    # ``sdf_h_m`` from ``sdf_origin_m``, values off the map at ``sdf_far_m``
    sdf_m: np.ndarray | None = None
    sdf_origin_m: tuple = (0.0, 0.0)
    sdf_h_m: float = 0.0
    sdf_far_m: float = 0.0

    def __post_init__(self):
        if sum(a is not None for a in (self.polygon_m, self.boxes_m, self.sdf_m)) != 1:
            raise ValueError("give exactly one of polygon_m, boxes_m, sdf_m")

    @property
    def planar(self) -> bool:
        return self.boxes_m is None

    def sdist(self, pts_m) -> np.ndarray:
        """Signed distance (m) of points (..., m) to the object."""
        if self.polygon_m is not None:
            return polygon_sdist_points(self.polygon_m, pts_m)
        if self.boxes_m is not None:
            return boxes_sdist_points(self.boxes_m, pts_m)
        p = np.asarray(pts_m, float)
        ij = np.floor((p[..., :2] - np.asarray(self.sdf_origin_m)) / self.sdf_h_m).astype(np.int64)
        nx, ny = self.sdf_m.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
        d = self.sdf_m[np.clip(ij[..., 0], 0, nx - 1), np.clip(ij[..., 1], 0, ny - 1)]
        return np.where(inside, d, self.sdf_far_m).astype(float)


@dataclass(frozen=True)
class VizFrame:
    """One frame: frame origins (n+1, m) of the actual arm and of the imaginary arm at t* (or
    None), r_d(t) and r_d(t*) (m,), the specified points (P, m) with their band codes (P,), the
    actual q (rad) and qdot (rad/s), the command (rad/s) and q_d(t*) (rad) or None."""

    actual_frames_m: np.ndarray
    rd_t_m: np.ndarray
    points_m: np.ndarray
    point_bands: np.ndarray
    q_rad: np.ndarray
    qdot_rad_s: np.ndarray
    command_rad_s: np.ndarray
    imaginary_frames_m: np.ndarray | None = None
    rd_tstar_m: np.ndarray | None = None
    q_target_rad: np.ndarray | None = None
    # the tool frame: the TCP's rotation (3, 3) in the base frame (its origin is the last of
    # actual_frames_m), and the path's desired R_d(t) at r_d(t) (None: a path without one)
    tcp_rotation: np.ndarray | None = None
    rd_rotation: np.ndarray | None = None


MAP_DRAW_CELL_M = 0.02  # an object map is drawn (and its points' bands looked up) on this grid


def viz_scene(scene, workpiece=None, path=None) -> VizScene:
    """The :class:`VizScene` of an :class:`amsipd.core.model.SceneModel`, around ``workpiece``
    (default: the scene's) along ``path`` (a HandPath; default: the scene's). An object map
    (a workpiece with a sampled distance field) is drawn from its field subsampled to cells of
    about ``MAP_DRAW_CELL_M``."""
    wp = scene.workpiece if workpiece is None else workpiece
    path = scene.path if path is None else path
    planar = path.vertices_m.shape[1] == 2
    common = dict(path_m=path.vertices_m, dh_m=float(scene.dh_m), nk=len(scene.v),
                  version=wp.version)
    if not planar:
        return VizScene(boxes_m=wp.boxes_m, **common)
    if wp.sdf_m.size > 1 and wp.grid_h_m > 0:
        step = max(1, int(round(MAP_DRAW_CELL_M / wp.grid_h_m)))
        sdf = np.asarray(wp.sdf_m[::step, ::step], float)
        h = wp.grid_h_m * step
        origin = (wp.grid_origin_m[0] + (step - 1) * wp.grid_h_m / 2,
                  wp.grid_origin_m[1] + (step - 1) * wp.grid_h_m / 2)
        return VizScene(sdf_m=sdf, sdf_origin_m=origin, sdf_h_m=h, sdf_far_m=float(wp.sdf_far_m),
                        **common)
    return VizScene(polygon_m=wp.polygon_m, **common)


def viz_frame(arm, scene, q, qdot, command, t_s: float, q_target=None, viz: VizScene | None = None,
              path=None) -> VizFrame:
    """The :class:`VizFrame` of the actual arm at ``q`` and, with ``q_target``, the imaginary
    arm at t* = t + preview (``arm``: an ArmModel, ``scene``: a SceneModel; the points' bands
    against ``viz``'s object if given, else the scene's; r_d along ``path``, default the
    scene's)."""
    pts = specified_points(arm, q)
    path = scene.path if path is None else path
    if viz is not None:
        d = viz.sdist(pts)
    else:
        wp = scene.workpiece
        d = polygon_sdist_points(wp.polygon_m, pts) if arm.m == 2 else boxes_sdist_points(wp.boxes_m, pts)
    return VizFrame(
        actual_frames_m=frames(arm, q), rd_t_m=path.position(t_s), points_m=pts,
        point_bands=band_codes(d, scene.dh_m, len(scene.v)), q_rad=np.asarray(q, float),
        qdot_rad_s=np.asarray(qdot, float), command_rad_s=np.asarray(command, float),
        imaginary_frames_m=None if q_target is None else frames(arm, q_target),
        rd_tstar_m=path.position(t_s + scene.preview_s),
        q_target_rad=None if q_target is None else np.asarray(q_target, float),
        tcp_rotation=tcp_pose(arm, q)[1], rd_rotation=path.rotation(t_s))
