"""The object map: what the camera has seen of the work plane, as the index needs it (issue 10,
item 4).

Cells of side ``cell_m`` over a fixed extent of the work plane. Each frame's update takes the
frame's outlines (work-plane metres, :attr:`Extraction.outlines_m`: closed, holes included, the
image border closing an outline the border cuts) and its view footprint (the work-plane polygon
the image covers, :meth:`Calibration.footprint_m`). A cell at least half inside the footprint
becomes known, object or free by whether at least half of its part in view lies inside the
outlines (exact area coverage); a cell outside keeps its state. Seen stays known; never seen counts as free.

Where a cell changed between object and free, the signed distance field (float32 m, < 0
inside, clamped to +-(nk dh + margin)) and the band codes of eqs. 9-10 (int8: 0 inside,
k = 1..nk band u_k for (k-1) dh <= d < k dh, nk+1 beyond; never -1) are rebuilt on the cells
within nk dh + margin of the change, from ``cv2.distanceTransform`` over a window one such reach
wider: exact Euclidean outside (what the band codes need), the 5 x 5 chamfer inside (the depth
within 2 %, a third of the cost; every inside cell has code 0 whatever its depth). Distances are between cell centres, less half a cell: the boundary
lies between an object cell and a free one, so a band code can differ from the exact distance's
only within about a cell of a band boundary. ``version`` increases with every change.

Arrays are laid out as :class:`amsipd.core.model.Workpiece`'s grid: index [ix, iy], cell
[0, 0] spans origin .. origin + cell. The map is written by one thread (the frame loop);
others read the immutable :meth:`ObjectMap.snapshot`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..core.model import Workpiece
from .geometry import polygon_coverage


@dataclass(frozen=True)
class MapConfig:
    """The map's extent and resolution, and the bands it codes.

    ``origin_m`` the work-plane corner (x, y) of cell [0, 0]; ``size_m`` (width, height) m;
    ``cell_m`` the cell side (m); ``dh_m`` and ``nk`` the bands of eq. 9 (the scene's
    ``potential.dh_m`` and ``len(potential.v)``); ``margin_m`` the distance field is exact to
    nk dh + margin and clamped beyond.
    """

    origin_m: tuple[float, float] = (-1.0, 0.0)
    size_m: tuple[float, float] = (4.0, 3.5)
    cell_m: float = 0.005
    dh_m: float = 0.1
    nk: int = 3
    margin_m: float = 0.02

    def __post_init__(self):
        if not (self.cell_m > 0 and self.dh_m > 0 and self.nk >= 1 and self.margin_m >= 0
                and min(self.size_m) >= self.cell_m):
            raise ValueError(f"MapConfig: cell_m {self.cell_m}, dh_m {self.dh_m}, nk {self.nk}, margin_m "
                             f"{self.margin_m}, size_m {self.size_m} (allowed: cell, dh > 0, nk >= 1, "
                             "margin >= 0, sizes >= one cell)")

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny) cells."""
        return (int(math.ceil(self.size_m[0] / self.cell_m - 1e-9)), int(math.ceil(self.size_m[1] / self.cell_m - 1e-9)))

    @property
    def clamp_m(self) -> float:
        """The distance field's reach (m): nk dh + margin."""
        return self.nk * self.dh_m + self.margin_m


@dataclass(frozen=True, eq=False)
class MapSnapshot:
    """An immutable copy of the map for another thread or process.

    ``grid`` (nx, ny) int8 band codes; ``sdf_m`` (nx, ny) float32 signed distance (m), or None
    when not asked for; ``known`` (nx, ny) bool; ``grid_origin_m``, ``grid_h_m`` as a
    Workpiece's; ``version``.
    """

    grid: np.ndarray
    sdf_m: np.ndarray | None
    known: np.ndarray
    grid_origin_m: tuple[float, float]
    grid_h_m: float
    version: int
    sdf_far_m: float = 0.0

    def workpiece(self, polygon_m, version: int | None = None) -> Workpiece:
        """The :class:`Workpiece` the index and the safety layer read: this grid (never -1, so
        the index never falls back to exact distances), the distance field (the clearance
        samples it) and ``polygon_m`` (P, 2), kept for consumers that want a polygon;
        ``version`` (default the map's)."""
        sdf = np.zeros((1, 1), np.float32) if self.sdf_m is None else self.sdf_m
        return Workpiece(np.ascontiguousarray(polygon_m, dtype=float), np.zeros((1, 2, 3)), self.grid,
                         self.grid_origin_m, self.grid_h_m,
                         self.version if version is None else version, sdf, self.sdf_far_m)


def band_codes(sdf_m: np.ndarray, dh_m: float, nk: int) -> np.ndarray:
    """Band codes of eq. 9 (int8): 0 where d < 0, k for (k-1) dh <= d < k dh (k <= nk), nk+1
    beyond."""
    k = np.floor(sdf_m / np.float32(dh_m)).astype(np.int32) + 1
    return np.where(sdf_m < 0, 0, np.minimum(k, nk + 1)).astype(np.int8)


class ObjectMap:
    """The accumulated object map (module docstring).

    Attributes (read-only views, (nx, ny)): ``object`` bool, ``known`` bool, ``sdf_m`` float32,
    ``grid`` int8; ``version`` int; ``config`` :class:`MapConfig`; ``last_update`` a dict of the
    last update's counts (cells seen, changed, recomputed).
    """

    def __init__(self, config: MapConfig = MapConfig()):
        self.config = config
        nx, ny = config.shape
        self._obj = np.zeros((nx, ny), np.uint8)
        self._known = np.zeros((nx, ny), np.bool_)
        c = np.float32(config.clamp_m)
        self._sdf = np.full((nx, ny), c, np.float32)
        self._grid = np.full((nx, ny), config.nk + 1, np.int8)
        self.version = 0
        self.last_update = {"seen": 0, "changed": 0, "recomputed": 0}
        polygon_coverage([np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])], 3, 3)  # load the kernel now

    # ---------------------------------------------------------------- views

    def _view(self, a: np.ndarray) -> np.ndarray:
        v = a.view()
        v.setflags(write=False)
        return v

    @property
    def object(self) -> np.ndarray:
        return self._view(self._obj.view(np.bool_))

    @property
    def known(self) -> np.ndarray:
        return self._view(self._known)

    @property
    def sdf_m(self) -> np.ndarray:
        return self._view(self._sdf)

    @property
    def grid(self) -> np.ndarray:
        return self._view(self._grid)

    @property
    def grid_origin_m(self) -> tuple[float, float]:
        return (float(self.config.origin_m[0]), float(self.config.origin_m[1]))

    def cells_of(self, xy_m) -> np.ndarray:
        """Work-plane points (..., 2) m -> cell indices (..., 2) int (may lie off the grid)."""
        p = (np.asarray(xy_m, float) - self.config.origin_m) / self.config.cell_m
        return np.floor(p).astype(np.int64)

    def centres_m(self) -> tuple[np.ndarray, np.ndarray]:
        """The cell centres' x (nx,) and y (ny,) m."""
        nx, ny = self.config.shape
        h = self.config.cell_m
        return (self.config.origin_m[0] + (np.arange(nx) + 0.5) * h, self.config.origin_m[1] + (np.arange(ny) + 0.5) * h)

    def snapshot(self, sdf: bool = True) -> MapSnapshot:
        """An immutable copy (the band grid, known, and the distance field unless ``sdf`` is
        False)."""
        g = self._grid.copy()
        k = self._known.copy()
        d = self._sdf.copy() if sdf else None
        # copies, to be treated as immutable, but not flagged read-only: a read-only array is
        # another type to the compiled kernels, which would load a second specialization in a
        # timed loop
        return MapSnapshot(g, d, k, self.grid_origin_m, float(self.config.cell_m), self.version,
                           float(self.config.clamp_m))

    # ---------------------------------------------------------------- update

    def _cell_coords(self, pts_m: np.ndarray, ix0: int, iy0: int) -> np.ndarray:
        """Work-plane metres -> coordinates in an ROI whose "pixel" (r, c) is cell (ix0 + r,
        iy0 + c) centred at integers: (x: iy, y: ix), as polygon_coverage takes (column, row)."""
        h = self.config.cell_m
        f = (np.asarray(pts_m, float) - self.config.origin_m) / h - 0.5
        return np.stack([f[:, 1] - iy0, f[:, 0] - ix0], axis=1)

    def update(self, outlines_m: Sequence[np.ndarray], footprint_m: np.ndarray) -> bool:
        """Take one frame: cells at least half in ``footprint_m`` (k, 2) become known, object
        where at least half inside ``outlines_m`` (closed outlines (k, 2) m, holes of opposite
        sense; the border of the footprint closing an outline it cuts). Rebuilds the distance
        field and the band codes near the change and increases ``version`` when any cell
        changed between free and object. Returns whether it did.
        Raises: ValueError for a footprint that is not a finite (k >= 3, 2) array.
        """
        cfg = self.config
        nx, ny = cfg.shape
        fp = np.asarray(footprint_m, float)
        if fp.ndim != 2 or fp.shape[0] < 3 or fp.shape[1] != 2 or not np.all(np.isfinite(fp)):
            raise ValueError(f"footprint_m has shape {fp.shape} (allowed: (k >= 3, 2) finite work-plane metres)")
        lo = self.cells_of(fp.min(axis=0)) - 1
        hi = self.cells_of(fp.max(axis=0)) + 2
        ix0, iy0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        ix1, iy1 = min(int(hi[0]), nx), min(int(hi[1]), ny)
        self.last_update = {"seen": 0, "changed": 0, "recomputed": 0}
        if ix1 <= ix0 or iy1 <= iy0:
            return False
        rw, rh = iy1 - iy0, ix1 - ix0  # the ROI as an image: columns iy, rows ix
        in_view = polygon_coverage([self._cell_coords(fp, ix0, iy0)], rw, rh)
        seen = in_view >= 0.5
        polys = [self._cell_coords(o, ix0, iy0) for o in outlines_m if len(o) >= 3]
        # object where most of the part of the cell in view is inside (a cell at the image's edge
        # sees only part of itself)
        inside = (polygon_coverage(polys, rw, rh, holes=True) >= 0.5 * in_view) if polys else np.zeros((rh, rw), bool)
        roi = (slice(ix0, ix1), slice(iy0, iy1))
        old = self._obj[roi]
        new = np.where(seen, inside, old.view(np.bool_))
        changed = new != old.view(np.bool_)
        self._known[roi] |= seen
        self.last_update["seen"] = int(np.count_nonzero(seen))
        if not changed.any():
            return False
        self._obj[roi] = new
        rows = np.nonzero(changed.any(axis=1))[0]
        cols = np.nonzero(changed.any(axis=0))[0]
        self._rebuild(ix0 + int(rows[0]), ix0 + int(rows[-1]) + 1, iy0 + int(cols[0]), iy0 + int(cols[-1]) + 1)
        self.last_update["changed"] = int(np.count_nonzero(changed))
        self.version += 1
        return True

    def _rebuild(self, cx0: int, cx1: int, cy0: int, cy1: int) -> None:
        """The distance field and band codes on the cells within the reach of the changed box
        [cx0, cx1) x [cy0, cy1), from a window one reach wider."""
        cfg = self.config
        nx, ny = cfg.shape
        R = int(math.ceil(cfg.clamp_m / cfg.cell_m)) + 1
        ax0, ax1, ay0, ay1 = max(cx0 - R, 0), min(cx1 + R, nx), max(cy0 - R, 0), min(cy1 + R, ny)
        bx0, bx1, by0, by1 = max(ax0 - R, 0), min(ax1 + R, nx), max(ay0 - R, 0), min(ay1 + R, ny)
        obj = self._obj[bx0:bx1, by0:by1]
        d_out = cv2.distanceTransform(1 - obj, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)  # free cells: to an object cell
        d_in = cv2.distanceTransform(obj, cv2.DIST_L2, cv2.DIST_MASK_5)  # object cells: to a free one
        a = (slice(ax0 - bx0, ax1 - bx0), slice(ay0 - by0, ay1 - by0))
        h = np.float32(cfg.cell_m)
        c = np.float32(cfg.clamp_m)
        sdf = np.where(obj[a] > 0, -(d_in[a] - 0.5), d_out[a] - 0.5) * h
        sdf = np.clip(sdf, -c, c).astype(np.float32)
        self._sdf[ax0:ax1, ay0:ay1] = sdf
        self._grid[ax0:ax1, ay0:ay1] = band_codes(sdf, cfg.dh_m, cfg.nk)
        self.last_update["recomputed"] = int(sdf.size)
