"""Values to and from shared-memory records (:mod:`amsipd.runtime.shm`), one way each.

- :class:`RecordCodec`: a dataclass (floats, ints, bools, fixed-shape arrays) as one record;
  the fields' dtypes come from the dataclass's annotations, the arrays' shapes are given.
- :func:`put_text` / :func:`get_text`: a line or a JSON text in a ``length`` + bytes field pair.
- The workpiece (:func:`workpiece_dtype`, :func:`pack_workpiece`, :func:`unpack_workpiece`) in
  records sized once per run (:func:`workpiece_capacity`), the same for every child.
- The hand path with its orientations and how to follow it (:func:`path_dtype`,
  :func:`pack_path`, :func:`unpack_path`, :class:`PathOrder`).

A record is a one-element structured array (``np.zeros(1, dtype)``), preallocated by its
writer and filled in place; unpacking into views (``copy=False``) costs nothing and suits a
reader that keeps the record until it takes the next one.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass

import numpy as np

from ..core.model import HandPath, Workpiece
from ..errors import AmsipError
from .shm import record_dtype

PATH_CAPACITY = 20000  # vertices of a hand path (the camera's is stitched from its frames)
POLYGON_CAPACITY = 4096  # vertices of a workpiece's outline (at least; more if the scene has them)
BOXES_CAPACITY = 64  # boxes of a workpiece (at least)
CELLS_CAPACITY = 1 << 21  # cells of the band grid and of the safety layer's field (at least)


# --------------------------------------------------------------------------- text


def put_text(r: np.void, text: str, field: str = "message") -> None:
    """``text`` into ``r[field]`` (bytes) and ``r["length"]``, cut to the field's size."""
    data = text.encode("utf-8", "replace")[: r[field].shape[0]]
    r["length"] = len(data)
    r[field][: len(data)] = np.frombuffer(data, np.uint8)


def get_text(r: np.void, field: str = "message") -> str:
    return bytes(r[field][: int(r["length"])]).decode("utf-8", "replace")


# --------------------------------------------------------------------------- dataclasses


_SCALARS = {float: "f8", int: "i8", bool: "i8"}


class RecordCodec:
    """``cls`` (a dataclass) as a record: ``RecordCodec(ArmSample, shapes={"q": (n,), ...})``.

    Scalar fields (float, int, bool) take f8 / i8; array fields (annotated ``np.ndarray``, or
    ``np.ndarray | None``) are float64 of the shape given in ``shapes``, NaN for None. ``extra``
    fields (``(name, dtype[, shape])``) follow the dataclass's, for what the record carries
    besides the value. :meth:`pack` writes a value into a record in place; :meth:`unpack`
    builds one (arrays copied)."""

    def __init__(self, cls, shapes: dict[str, tuple[int, ...]], extra: tuple = ()):
        hints = typing.get_type_hints(cls)
        self.cls = cls
        self.fields: list[tuple[str, object]] = []  # (name, the scalar type or None for arrays)
        spec = []
        for f in dataclasses.fields(cls):
            kind = hints[f.name]
            if kind in _SCALARS:
                spec.append((f.name, _SCALARS[kind]))
                self.fields.append((f.name, kind))
            elif f.name in shapes:
                spec.append((f.name, "f8", tuple(shapes[f.name])))
                self.fields.append((f.name, None))
            else:
                raise TypeError(f"{cls.__name__}.{f.name}: {kind} has no record type (give its "
                                "shape if it is an array)")
        self.dtype = record_dtype(*spec, *extra)

    def record(self) -> np.ndarray:
        """A new zeroed record of this codec's dtype."""
        return np.zeros(1, self.dtype)

    def pack(self, value, rec: np.ndarray) -> None:
        r = rec[0]
        for name, kind in self.fields:
            v = getattr(value, name)
            r[name] = math.nan if v is None else v

    def unpack(self, r: np.void):
        out = {}
        for name, kind in self.fields:
            v = r[name]
            out[name] = np.array(v) if kind is None else kind(v)
        return self.cls(**out)


# --------------------------------------------------------------------------- the workpiece


@dataclass(frozen=True)
class WorkpieceCapacity:
    """How much workpiece a record holds: outline vertices, boxes, grid (and field) cells."""

    polygon: int
    boxes: int
    cells: int


def workpiece_capacity(*workpieces: Workpiece, map_cells: int = 0) -> WorkpieceCapacity:
    """The capacity for a run whose workpieces start as ``workpieces`` (the scene's, the
    camera's first) and whose object map (if any) has ``map_cells`` cells (:func:`map_cells`):
    the defaults, or more where these need it. Every child's record has this capacity."""
    return WorkpieceCapacity(max([POLYGON_CAPACITY] + [w.polygon_m.shape[0] for w in workpieces]),
                             max([BOXES_CAPACITY] + [w.boxes_m.shape[0] for w in workpieces]),
                             max([CELLS_CAPACITY, int(map_cells)]
                                 + [max(w.grid.size, w.sdf_m.size) for w in workpieces]))


def map_cells(camera) -> int:
    """The object map's cells for the daemon's ``camera`` section (0 without images): the
    workpiece's grid and field have its shape."""
    if camera.calibration is None:
        return 0
    m = camera.map
    return int(math.ceil(m.size_m[0] / m.cell_m - 1e-9)) * int(math.ceil(m.size_m[1] / m.cell_m - 1e-9))


def workpiece_dtype(cap: WorkpieceCapacity, field: bool = True) -> np.dtype:
    """A workpiece record: its band grid, and with ``field`` the safety layer's distance field
    (the optimizer's needs only the grid)."""
    f8 = "f8"
    spec = [("version", "i8"), ("n_polygon", "i8"), ("n_boxes", "i8"), ("nx", "i8"), ("ny", "i8"),
            ("sdf_nx", "i8"), ("sdf_ny", "i8"), ("origin_m", f8, (2,)), ("h_m", f8), ("far_m", f8),
            ("polygon_m", f8, (cap.polygon, 2)), ("boxes_m", f8, (cap.boxes, 2, 3)),
            ("grid", "i1", (cap.cells,))]
    if field:
        spec.append(("sdf_m", "f4", (cap.cells,)))
    return record_dtype(*spec)


def pack_workpiece(wp: Workpiece, rec: np.ndarray, what: str) -> None:
    """``wp`` into the record ``rec`` (its field too where the record has one); AmsipError
    naming ``what`` (the shared memory's owner) and the capacity when it does not fit."""
    r = rec[0]
    field = "sdf_m" in rec.dtype.names
    poly, boxes, grid, sdf = wp.polygon_m, wp.boxes_m, wp.grid, wp.sdf_m
    cells = max(grid.size, sdf.size) if field else grid.size
    caps = (r["polygon_m"].shape[0], r["boxes_m"].shape[0], r["grid"].shape[0])
    if poly.shape[0] > caps[0] or boxes.shape[0] > caps[1] or cells > caps[2]:
        raise AmsipError(f"the workpiece ({poly.shape[0]} vertices, {boxes.shape[0]} boxes, "
                         f"{cells} cells) exceeds {what}'s shared memory ({caps[0]}, {caps[1]}, "
                         f"{caps[2]}: set at the start from the scene's workpiece and camera.map)")
    r["version"], r["n_polygon"], r["n_boxes"] = wp.version, poly.shape[0], boxes.shape[0]
    r["nx"], r["ny"] = grid.shape
    r["origin_m"], r["h_m"], r["far_m"] = wp.grid_origin_m, wp.grid_h_m, wp.sdf_far_m
    r["polygon_m"][: poly.shape[0]] = poly
    r["boxes_m"][: boxes.shape[0]] = boxes
    r["grid"][: grid.size] = grid.reshape(-1)
    if field:
        r["sdf_nx"], r["sdf_ny"] = sdf.shape
        r["sdf_m"][: sdf.size] = sdf.reshape(-1)


def unpack_workpiece(r: np.void, copy: bool) -> Workpiece:
    """The workpiece of record ``r``: its arrays copied, or (``copy=False``) views into the
    record (the reader keeps the record while it uses them). A record without a field gives
    the Workpiece's default (none)."""
    take = np.array if copy else (lambda a: a)
    nx, ny = int(r["nx"]), int(r["ny"])
    extra = {}
    if "sdf_m" in r.dtype.names:
        sx, sy = int(r["sdf_nx"]), int(r["sdf_ny"])
        extra = {"sdf_m": take(r["sdf_m"][: sx * sy].reshape(sx, sy)), "sdf_far_m": float(r["far_m"])}
    return Workpiece(take(r["polygon_m"][: int(r["n_polygon"])]), take(r["boxes_m"][: int(r["n_boxes"])]),
                     take(r["grid"][: nx * ny].reshape(nx, ny)),
                     (float(r["origin_m"][0]), float(r["origin_m"][1])), float(r["h_m"]),
                     int(r["version"]), **extra)


# --------------------------------------------------------------------------- the hand path


def path_dtype(m: int) -> np.dtype:
    """A hand path record of at most PATH_CAPACITY vertices in ``m`` dimensions: the vertices,
    their arclengths, a timed path's times, the orientations at the vertices with each segment's
    rotation vector, and how to follow it (``restart``: from path time 0, the clock from rest;
    ``idle``: no path, the arm held still)."""
    cap = PATH_CAPACITY
    return record_dtype(("version", "i8"), ("count", "i8"), ("speed_m_s", "f8"),
                        ("duration_s", "f8"), ("restart", "i8"), ("idle", "i8"), ("timed", "i8"),
                        ("oriented", "i8"), ("axis_only", "i8"),
                        ("vertices_m", "f8", (cap, m)), ("cum_s_m", "f8", (cap,)),
                        ("times_s", "f8", (cap,)), ("rotations", "f8", (cap, 3, 3)),
                        ("rotvecs_rad", "f8", (cap, 3)))


@dataclass(frozen=True)
class PathOrder:
    """What the control loop is told to follow: ``path`` (None: nothing, the arm held still),
    from path time 0 (``restart``) or on from the clock's time (a camera's newer path, a
    cancel's shortened one), and the order's ``version`` (its samples carry it)."""

    path: HandPath | None
    version: int
    restart: bool = False


def pack_path(path: HandPath | None, version: int, rec: np.ndarray, restart: bool = False) -> None:
    """``path`` (None: idle) into the record ``rec``; AmsipError when it has more vertices than
    the record holds."""
    r = rec[0]
    r["version"], r["restart"], r["idle"] = version, bool(restart), path is None
    if path is None:
        r["count"] = 0
        return
    k = path.vertices_m.shape[0]
    if k > r["vertices_m"].shape[0]:
        raise AmsipError(f"the hand path has {k} vertices (the control process takes at most "
                         f"{r['vertices_m'].shape[0]})")
    r["count"], r["speed_m_s"], r["duration_s"] = k, path.speed_m_s, path.duration_s
    r["vertices_m"][:k] = path.vertices_m
    r["cum_s_m"][:k] = path.cum_s_m
    r["timed"] = path.times_s is not None
    if path.times_s is not None:
        r["times_s"][:k] = path.times_s
    r["oriented"], r["axis_only"] = path.rotations is not None, bool(path.axis_only)
    if path.rotations is not None:
        r["rotations"][:k] = path.rotations
        r["rotvecs_rad"][: k - 1] = path.rotvecs_rad


def unpack_path(r: np.void) -> HandPath | None:
    """The path of record ``r`` (None: idle), its arrays views into the record."""
    if r["idle"]:
        return None
    k = int(r["count"])
    oriented = bool(r["oriented"])
    return HandPath(r["vertices_m"][:k], r["cum_s_m"][:k], float(r["speed_m_s"]),
                    float(r["duration_s"]), r["times_s"][:k] if r["timed"] else None,
                    r["rotations"][:k] if oriented else None,
                    r["rotvecs_rad"][: k - 1] if oriented else None, bool(r["axis_only"]))


def unpack_path_order(r: np.void) -> PathOrder:
    """The :class:`PathOrder` of record ``r`` (the path's arrays views into it)."""
    return PathOrder(unpack_path(r), int(r["version"]), bool(r["restart"]))
