"""The object map: what the camera has seen of the work plane, as the index needs it.

Cells of side ``cell_m`` over a fixed extent of the work plane. Each frame's update takes the
frame's outlines (work-plane metres, :attr:`Extraction.outlines_m`: closed, holes included, the
image border closing an outline the border cuts) and its view footprint (the work-plane polygon
the image covers, :meth:`Calibration.footprint_m`). A cell at least half inside the footprint
becomes known, object or free by whether at least half of its part in view lies inside the
outlines (exact area coverage); a cell outside keeps its state. Seen stays known; never seen counts as free.

Where a cell changed between object and free, the signed distance field (float32 m, < 0
inside, clamped to +-(nk dh + margin)) and the band codes of eqs. 9-10
(:func:`amsipd.core.bands.band_codes`, int8: 0 inside, k = 1..nk band u_k for
(k-1) dh <= d < k dh, nk+1 beyond; never -1) are rebuilt on the cells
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

from ..core.bands import band_codes
from ..core.model import Workpiece
from .geometry import polygon_coverage

SAFE_EVERY = 4  # updates between two rebuilds of the safety field for newly seen free space


@dataclass(frozen=True)
class MapConfig:
    """The map's extent and resolution, and the bands it codes.

    ``origin_m`` the work-plane corner (x, y) of cell [0, 0]; ``size_m`` (width, height) m;
    ``cell_m`` the cell side (m); ``dh_m`` and ``nk`` the bands of eq. 9 (the scene's
    ``potential.dh_m`` and ``len(potential.v)``); ``margin_m`` the distance field is exact to
    nk dh + margin and clamped beyond; ``known_free_m`` polygons (each (k, 2) work-plane m)
    declared free: known from the start (module docstring).
    """

    origin_m: tuple[float, float] = (-1.0, 0.0)
    size_m: tuple[float, float] = (4.0, 3.5)
    cell_m: float = 0.005
    dh_m: float = 0.1
    nk: int = 3
    margin_m: float = 0.02
    known_free_m: tuple = ()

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

    ``grid`` (nx, ny) int8 band codes; ``sdf_m`` (nx, ny) float32 signed distance (m) to what
    was seen as object, and ``safe_sdf_m`` to that or never seen, each None when not asked for;
    ``known`` (nx, ny) bool; ``grid_origin_m``, ``grid_h_m`` as a Workpiece's; ``version``.
    """

    grid: np.ndarray
    sdf_m: np.ndarray | None
    known: np.ndarray
    grid_origin_m: tuple[float, float]
    grid_h_m: float
    version: int
    sdf_far_m: float = 0.0
    safe_sdf_m: np.ndarray | None = None

    def workpiece(self, polygon_m, version: int | None = None) -> Workpiece:
        """The :class:`Workpiece` the index and the safety layer read: this grid (never -1, so
        the index never falls back to exact distances; the index and the optimizer judge what
        was seen), the safety distance field (the clearance samples it: never seen is not
        free) and ``polygon_m`` (P, 2), kept for consumers that want a polygon; ``version``
        (default the map's)."""
        field = self.safe_sdf_m if self.safe_sdf_m is not None else self.sdf_m
        sdf = np.zeros((1, 1), np.float32) if field is None else field
        return Workpiece(np.ascontiguousarray(polygon_m, dtype=float), np.zeros((1, 2, 3)), self.grid,
                         self.grid_origin_m, self.grid_h_m,
                         self.version if version is None else version, sdf, self.sdf_far_m)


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
        self._unseen_sdf = np.full((nx, ny), c, np.float32)  # to the never-seen cells (<0 inside)
        self._safe = np.full((nx, ny), c, np.float32)  # min of the two: the safety layer's
        self._pending: tuple[int, int, int, int] | None = None  # newly known, not yet in _safe
        self._updates_since_safe = 0
        self.version = 0
        self.last_update = {"seen": 0, "changed": 0, "recomputed": 0, "newly_known": 0}
        polygon_coverage([np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])], 3, 3)  # load the kernels now
        band_codes(self._sdf[:1, :1], config.dh_m, config.nk)
        self._declare_free(config.known_free_m)
        self._rebuild_unseen(0, nx, 0, ny)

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
    def safe_sdf_m(self) -> np.ndarray:
        """Signed distance (m) to what was seen as object or never seen: the safety layer's."""
        return self._view(self._safe)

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
        safe = self._safe.copy() if sdf else None
        # copies, to be treated as immutable, but not flagged read-only: a read-only array is
        # another type to the compiled kernels, which would load a second specialization in a
        # timed loop
        return MapSnapshot(g, d, k, self.grid_origin_m, float(self.config.cell_m), self.version,
                           float(self.config.clamp_m), safe)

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
        self.last_update = {"seen": 0, "changed": 0, "recomputed": 0, "newly_known": 0}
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
        newly = seen & ~self._known[roi]
        self._known[roi] |= seen
        self.last_update["seen"] = int(np.count_nonzero(seen))
        if newly.any():
            self._pending = _union(self._pending, _box(newly, ix0, iy0))
            self.last_update["newly_known"] = int(np.count_nonzero(newly))
        self._updates_since_safe += 1
        # newly seen free space goes into the safety field every SAFE_EVERY updates (until then
        # the field errs on the safe side: that space still counts as never seen); an object
        # seen goes in at once
        late = self._pending is not None and self._updates_since_safe >= SAFE_EVERY
        if not changed.any() and not late:
            return False
        if changed.any():
            self._obj[roi] = new
            box = _box(changed, ix0, iy0)
            self._rebuild(*box)
            self._merge_safe(*box)
            self.last_update["changed"] = int(np.count_nonzero(changed))
        if late:
            self._rebuild_unseen(*self._pending)
            self._pending, self._updates_since_safe = None, 0
        self.version += 1
        return True

    def _declare_free(self, polygons_m) -> None:
        """Cells at least half inside the declared-free polygons are known (and free)."""
        polys = [np.asarray(p, float) for p in polygons_m]
        for p in polys:
            if p.ndim != 2 or p.shape[0] < 3 or p.shape[1] != 2 or not np.all(np.isfinite(p)):
                raise ValueError(f"known_free_m: a polygon of shape {p.shape} (allowed: (k >= 3, 2) "
                                 "finite work-plane metres)")
        if polys:
            nx, ny = self.config.shape
            cov = polygon_coverage([self._cell_coords(p, 0, 0) for p in polys], ny, nx)
            self._known |= cov >= 0.5

    def _window(self, cx0: int, cx1: int, cy0: int, cy1: int):
        """The cells within the fields' reach of the box [cx0, cx1) x [cy0, cy1) (a), and the
        window one reach wider the distance transform runs on (b), as (x0, x1, y0, y1)."""
        cfg = self.config
        nx, ny = cfg.shape
        R = int(math.ceil(cfg.clamp_m / cfg.cell_m)) + 1
        a = (max(cx0 - R, 0), min(cx1 + R, nx), max(cy0 - R, 0), min(cy1 + R, ny))
        b = (max(a[0] - R, 0), min(a[1] + R, nx), max(a[2] - R, 0), min(a[3] + R, ny))
        return a, b

    def _signed(self, inside: np.ndarray, a, b) -> np.ndarray:
        """The clamped signed distance (m, float32) on window ``a`` to the cells ``inside``
        (uint8 on window ``b``): exact Euclidean outside, the 5 x 5 chamfer inside."""
        cfg = self.config
        d_out = cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        d_in = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_5)
        w = (slice(a[0] - b[0], a[1] - b[0]), slice(a[2] - b[2], a[3] - b[2]))
        h, c = np.float32(cfg.cell_m), np.float32(cfg.clamp_m)
        sdf = np.where(inside[w] > 0, -(d_in[w] - 0.5), d_out[w] - 0.5) * h
        return np.clip(sdf, -c, c).astype(np.float32)

    def _rebuild_unseen(self, cx0: int, cx1: int, cy0: int, cy1: int) -> None:
        """The distance to the never-seen cells near the box whose cells became known, and the
        safety field there."""
        a, b = self._window(cx0, cx1, cy0, cy1)
        unseen = (~self._known[b[0]:b[1], b[2]:b[3]]).astype(np.uint8)
        self._unseen_sdf[a[0]:a[1], a[2]:a[3]] = self._signed(unseen, a, b)
        self._merge_safe(cx0, cx1, cy0, cy1)

    def _merge_safe(self, cx0: int, cx1: int, cy0: int, cy1: int) -> None:
        """The safety field near the box: the nearer of the object and the never seen (the
        signed distance to their union outside both, negative inside either)."""
        a, _ = self._window(cx0, cx1, cy0, cy1)
        w = (slice(a[0], a[1]), slice(a[2], a[3]))
        np.minimum(self._sdf[w], self._unseen_sdf[w], out=self._safe[w])

    def _rebuild(self, cx0: int, cx1: int, cy0: int, cy1: int) -> None:
        """The distance field and band codes on the cells within the reach of the changed box
        [cx0, cx1) x [cy0, cy1), from a window one reach wider."""
        a, b = self._window(cx0, cx1, cy0, cy1)
        sdf = self._signed(self._obj[b[0]:b[1], b[2]:b[3]], a, b)
        self._sdf[a[0]:a[1], a[2]:a[3]] = sdf
        self._grid[a[0]:a[1], a[2]:a[3]] = band_codes(sdf, self.config.dh_m, self.config.nk, np.int8)
        self.last_update["recomputed"] = int(sdf.size)


def _union(a, b):
    if a is None:
        return b
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])


def _box(mask: np.ndarray, ix0: int, iy0: int) -> tuple[int, int, int, int]:
    """The bounding box [x0, x1) x [y0, y1) of a mask's true cells, offset by (ix0, iy0)."""
    rows = np.nonzero(mask.any(axis=1))[0]
    cols = np.nonzero(mask.any(axis=0))[0]
    return ix0 + int(rows[0]), ix0 + int(rows[-1]) + 1, iy0 + int(cols[0]), iy0 + int(cols[-1]) + 1
