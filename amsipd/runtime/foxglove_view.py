"""The Foxglove view: a live WebSocket server (``foxglove-sdk``) and/or an MCAP file with the
channels of :mod:`amsipd.schema.viz`, logged from one call the frame loop makes per frame.

- :class:`VizScene` is what changes only with the workpiece (object, bands, desired path);
  :class:`VizFrame` is one frame's arrays (both arms' frame origins, r_d(t), r_d(t*), the
  specified points and their band codes, q, qdot, the command). Planar arms (m = 2) are drawn in
  the x-y plane at z = 0; spatial arms (m = 3) in 3D with the object's boxes.
- :meth:`FoxgloveView.log_frame` builds the ``SceneUpdate`` and the two ``JointStates``, logs
  them and the JSON payloads, and flushes the queued log lines; it never raises (errors are
  counted). The daemon calls it in its viewer process (:mod:`amsipd.runtime.viewer_process`,
  fed by :mod:`amsipd.runtime.viewing`), never from the control thread; ``amsipd record``
  calls it in its own process.
- A slow viewer loses data, not the daemon's time: each client has a bounded queue
  (``backlog``) from which the oldest data message is dropped when it is full.
- The MCAP writer uses lz4 chunks or none (zstd chunk writes stalled up to 3 ms).
- What a client sends is foreign: foxglove-sdk logs each bad message with its text. While a
  server runs, :data:`CLIENT_ERRORS` (a filter on the SDK's WebSocket loggers) escapes and cuts
  that text and lets through at most one line per client per ``CLIENT_ERROR_INTERVAL_S``, with
  the count; what it held back is reported in one line per interval (:meth:`ClientErrors.flush`).
"""

from __future__ import annotations

import collections
import functools
import logging
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from hal.text import foreign

from ..errors import AmsipError, ConfigError
from ..schema import viz as V
from ..schema.network import loopback_hostport
from ..schema.telemetry import dumps

log = logging.getLogger("amsipd.foxglove")

DEFAULT_LISTEN = "127.0.0.1:8765"
MCAP_COMPRESSIONS = ("lz4", "none")
ERROR_LOG_INTERVAL_S = 10.0
CLIENT_ERROR_INTERVAL_S = 10.0  # at most one line per client per interval about its messages
SERVER_STOP_S = 0.5  # close() waits this long for the server's stop
# the loggers foxglove-sdk (0.30, through pyo3-log) logs its WebSocket clients' doings on
SDK_WEBSOCKET_LOGGERS = ("foxglove.websocket.server", "foxglove.websocket.connected_client",
                         "foxglove.websocket.connected_client.poller",
                         "foxglove.websocket.connected_client.send_lossy",
                         "foxglove.websocket.advertise")


# -- geometry (numpy, no Foxglove types) ---------------------------------------------------------
def band_codes(dist_m, dh_m: float, nk: int) -> np.ndarray:
    """Band code per signed distance: 0 inside, k = 1..nk in band u_k, nk + 1 beyond."""
    d = np.asarray(dist_m, float)
    k = np.floor(d / dh_m).astype(np.int64)
    # the quotient can round across a boundary (0.3 / 0.1 < 3): decide by the products, as the
    # index's kernel does (amsipd.core.kernels._band)
    k = np.where(d >= (k + 1) * dh_m, k + 1, np.where((k > 0) & (d < k * dh_m), k - 1, k))
    return np.where(d < 0, 0, np.minimum(k + 1, nk + 1))


def polygon_sdist(poly_m, pts_m) -> np.ndarray:
    """Exact signed distance (m) of points (..., 2) to a simple polygon (k, 2): < 0 inside."""
    poly = np.asarray(poly_m, float)
    p = np.asarray(pts_m, float)[..., None, :]
    a, b = poly, np.roll(poly, -1, axis=0)
    e = b - a
    w = p - a
    t = np.clip((w * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
    d = np.sqrt(((w - t[..., None] * e) ** 2).sum(-1)).min(-1)
    ay, by = a[:, 1], b[:, 1]
    y, x = p[..., 1], p[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[:, 0] + (y - ay) * e[:, 0] / e[:, 1]
    crosses = ((ay > y) != (by > y)) & (x < xc)
    inside = crosses.sum(-1) % 2 == 1
    return np.where(inside, -d, d)


def boxes_sdist(boxes_m, pts_m) -> np.ndarray:
    """Signed distance (m) of points (..., 3) to a union of axis-aligned boxes (B, 2, 3)."""
    b = np.asarray(boxes_m, float)
    p = np.asarray(pts_m, float)[..., None, :]
    q = np.abs(p - b[:, :, :].mean(axis=1)) - (b[:, 1] - b[:, 0]) / 2
    outside = np.sqrt((np.maximum(q, 0.0) ** 2).sum(-1))
    return (outside + np.minimum(q.max(-1), 0.0)).min(-1)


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
    f = polygon_sdist(poly, np.stack([X, Y], -1))
    return [contour_segments(x, y, f, k * dh_m) for k in range(1, nk + 1)]


def _xyz(a) -> np.ndarray:
    """(..., 2 or 3) -> (..., 3), planar coordinates at z = 0."""
    a = np.asarray(a, float)
    if a.shape[-1] == 3:
        return a
    return np.concatenate([a, np.zeros(a.shape[:-1] + (1,))], axis=-1)


# -- what the caller passes ----------------------------------------------------------------------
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
            return polygon_sdist(self.polygon_m, pts_m)
        if self.boxes_m is not None:
            return boxes_sdist(self.boxes_m, pts_m)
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
    from ..core.kinematics import frames, specified_points

    pts = specified_points(arm, q)
    path = scene.path if path is None else path
    if viz is not None:
        d = viz.sdist(pts)
    else:
        wp = scene.workpiece
        d = polygon_sdist(wp.polygon_m, pts) if arm.m == 2 else boxes_sdist(wp.boxes_m, pts)
    return VizFrame(
        actual_frames_m=frames(arm, q), rd_t_m=path.position(t_s), points_m=pts,
        point_bands=band_codes(d, scene.dh_m, len(scene.v)), q_rad=np.asarray(q, float),
        qdot_rad_s=np.asarray(qdot, float), command_rad_s=np.asarray(command, float),
        imaginary_frames_m=None if q_target is None else frames(arm, q_target),
        rd_tstar_m=path.position(t_s + scene.preview_s),
        q_target_rad=None if q_target is None else np.asarray(q_target, float))


# -- Foxglove messages ---------------------------------------------------------------------------
ACTUAL_RGBA = (0.15, 0.45, 0.95, 1.0)
IMAGINARY_RGBA = (1.0, 0.55, 0.1, 0.55)
OBJECT_RGBA = (0.35, 0.35, 0.38, 0.9)
PATH_RGBA = (0.1, 0.7, 0.3, 1.0)
RD_T_RGBA = (0.1, 0.8, 0.3, 1.0)
RD_TSTAR_RGBA = (0.85, 0.2, 0.85, 1.0)
INSIDE_RGBA = (0.5, 0.0, 0.0, 1.0)
BEYOND_RGBA = (0.2, 0.75, 0.3, 1.0)
SURFACE_RGBA = (1.0, 0.2, 0.1, 1.0)


def band_rgba(code: int, nk: int) -> tuple[float, float, float, float]:
    """Colour of a band code: dark red inside, red (u_1) to yellow (u_nk), green beyond."""
    if code <= 0:
        return INSIDE_RGBA
    if code > nk:
        return BEYOND_RGBA
    s = (code - 1) / max(nk - 1, 1)
    return (1.0, 0.15 + 0.75 * s, 0.1, 1.0)


class _Messages:
    """Builds the SceneUpdate entities and JointStates from numpy arrays (foxglove.messages)."""

    def __init__(self, joint_names: Sequence[str]):
        import foxglove.messages as M

        self.M = M
        self.joint_names = [str(j) for j in joint_names]
        self._colors: dict[tuple, Any] = {}
        self._identity = M.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        self._outlines: tuple = (None, [])

    def color(self, rgba) -> Any:
        c = self._colors.get(rgba)
        if c is None:
            c = self._colors[rgba] = self.M.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        return c

    def pose(self, p=(0.0, 0.0, 0.0)) -> Any:
        M = self.M
        return M.Pose(position=M.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                      orientation=self._identity)

    def points(self, a) -> list:
        P3 = self.M.Point3
        return [P3(x=x, y=y, z=z) for x, y, z in _xyz(a).tolist()]

    def spheres(self, centres, size_m: float, colors) -> list:
        M = self.M
        size = M.Vector3(x=size_m, y=size_m, z=size_m)
        return [M.SpherePrimitive(pose=self.pose(c), size=size, color=col)
                for c, col in zip(_xyz(centres).tolist(), colors)]

    def line(self, pts, rgba, thickness_m: float, kind: str = "LineStrip") -> Any:
        M = self.M
        return M.LinePrimitive(type=getattr(M.LinePrimitiveLineType, kind), pose=self.pose(),
                               thickness=thickness_m, points=self.points(pts),
                               color=self.color(rgba))

    def entity(self, entity_id: str, stamp, **prims) -> Any:
        return self.M.SceneEntity(timestamp=stamp, frame_id=V.WORLD_FRAME, id=entity_id, **prims)

    def arm(self, entity_id: str, frames_m, rgba, stamp) -> Any:
        return self.entity(entity_id, stamp, lines=[self.line(frames_m, rgba, 0.025)],
                           spheres=self.spheres(frames_m, 0.05, [self.color(rgba)] * len(frames_m)))

    def outlines(self, scene: VizScene) -> list:
        """The band outlines of a planar scene (a polygon's, or an object map's with the
        object's own outline first), computed once per scene."""
        if self._outlines[0] is not scene:
            if scene.polygon_m is not None:
                segs = polygon_band_outlines(scene.polygon_m, scene.dh_m, scene.nk)
            else:
                nx, ny = scene.sdf_m.shape
                x = scene.sdf_origin_m[0] + (np.arange(nx) + 0.5) * scene.sdf_h_m
                y = scene.sdf_origin_m[1] + (np.arange(ny) + 0.5) * scene.sdf_h_m
                segs = [contour_segments(x, y, scene.sdf_m, k * scene.dh_m)
                        for k in range(0, scene.nk + 1)]
            self._outlines = (scene, segs)
        return self._outlines[1]

    def static_entities(self, scene: VizScene, stamp) -> list:
        """The object with its bands and the desired path."""
        M = self.M
        if scene.sdf_m is not None:
            outline, *bands = self.outlines(scene)
            lines = [self.line(outline.reshape(-1, 2), OBJECT_RGBA, 0.012, "LineList")]
            for k, segs in enumerate(bands):
                rgba = band_rgba(k + 1, scene.nk)[:3] + (0.8,)
                lines.append(self.line(segs.reshape(-1, 2), rgba, 0.004, "LineList"))
            obj = self.entity("object", stamp, lines=lines)
        elif scene.polygon_m is not None:
            lines = [self.line(scene.polygon_m, OBJECT_RGBA, 0.012, "LineLoop")]
            for k, segs in enumerate(self.outlines(scene)):
                rgba = band_rgba(k + 1, scene.nk)[:3] + (0.8,)
                lines.append(self.line(segs.reshape(-1, 2), rgba, 0.004, "LineList"))
            obj = self.entity("object", stamp, lines=lines)
        else:
            cubes = []
            for lo, hi in np.asarray(scene.boxes_m, float).tolist():
                lo, hi = np.array(lo), np.array(hi)
                for k in range(scene.nk, -1, -1):  # the bands as boxes grown by k dh (outer bound)
                    rgba = OBJECT_RGBA if k == 0 else band_rgba(k, scene.nk)[:3] + (0.07,)
                    size = hi - lo + 2 * k * scene.dh_m
                    cubes.append(M.CubePrimitive(
                        pose=self.pose((lo + hi) / 2),
                        size=M.Vector3(x=size[0], y=size[1], z=size[2]), color=self.color(rgba)))
            obj = self.entity("object", stamp, cubes=cubes)
        path = self.entity("path", stamp, lines=[self.line(scene.path_m, PATH_RGBA, 0.006)])
        return [obj, path]

    def frame_entities(self, f: VizFrame, nk: int, stamp) -> list:
        """The actual and imaginary arms, r_d(t), r_d(t*) and the specified points."""
        out = [self.arm("arm/actual", f.actual_frames_m, ACTUAL_RGBA, stamp)]
        if f.imaginary_frames_m is not None:
            out.append(self.arm("arm/imaginary", f.imaginary_frames_m, IMAGINARY_RGBA, stamp))
        targets = [f.rd_t_m] + ([] if f.rd_tstar_m is None else [f.rd_tstar_m])
        cols = [self.color(RD_T_RGBA), self.color(RD_TSTAR_RGBA)][:len(targets)]
        out.append(self.entity("targets", stamp, spheres=self.spheres(np.array(targets), 0.04, cols)))
        cols = [self.color(band_rgba(int(c), nk)) for c in np.asarray(f.point_bands).tolist()]
        out.append(self.entity("points", stamp, spheres=self.spheres(f.points_m, 0.025, cols)))
        return out

    def joint_states(self, stamp, position, velocity) -> Any:
        M = self.M
        pos = [None] * len(self.joint_names) if position is None else np.asarray(position).tolist()
        vel = np.asarray(velocity).tolist()
        return M.JointStates(timestamp=stamp, joints=[
            M.JointState(name=n, position=p, velocity=v)
            for n, p, v in zip(self.joint_names, pos, vel)])


# -- the view ------------------------------------------------------------------------------------
class LogQueue(logging.Handler):
    """A logging handler that only queues records (bounded; the oldest go first), so any thread
    may log; :meth:`FoxgloveView.log_frame` drains the queue onto the Log channel."""

    def __init__(self, maxlen: int = 256, level: int = logging.INFO):
        super().__init__(level)
        self.records: collections.deque = collections.deque(maxlen=maxlen)

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


_CLIENT = re.compile(r"(?<![\w.:])(\d{1,3}(?:\.\d{1,3}){3}|\[[0-9A-Fa-f:.]+\]):\d{1,5}(?![\w.])")


class _Client:
    __slots__ = ("total", "held", "line_t")

    def __init__(self):
        self.total = self.held = 0
        self.line_t = -float("inf")


class ClientErrors(logging.Filter):
    """What foxglove-sdk logs about its clients' messages (WARNING and above on its WebSocket
    loggers), made safe: the text (which carries what the client sent) escaped and cut
    (:func:`hal.text.foreign`), and at most one line per client (its address in the text; one
    bucket for lines that name none) per ``interval_s``, carrying the client's count; at most
    ``max_lines`` such lines per interval for all clients together (a client that connects
    again has a new address: a flood of connections gets no more). What is held back is
    counted and reported by :meth:`flush` in one line per interval. Records below WARNING pass
    untouched (the formatter still escapes them). Thread-safe: the SDK logs from its threads.

    A flood: building each record costs the process about 50 us of Python (pyo3-log), twice the
    SDK's own work on a bad message (measured: 74 and 23 us a message; in the flood bench the
    viewer process used 3.2 s of CPU in 5 s, 0.7 s without the records). So after
    ``flood_messages`` in an interval the SDK's per-message records are turned off for the rest
    of it: pyo3-log asks the logger's ``isEnabledFor`` before it builds a record, and the
    answer is no (counted, not told apart by client) until :meth:`flush` turns them on again."""

    def __init__(self, interval_s: float = CLIENT_ERROR_INTERVAL_S, max_lines: int = 3,
                 max_clients: int = 1024, flood_messages: int = 100, clock=time.monotonic):
        super().__init__()
        self.interval_s, self.max_lines, self.max_clients = interval_s, max_lines, max_clients
        self.flood_messages = flood_messages
        self.clock = clock
        self.lock = threading.Lock()
        self.clients: dict[str, _Client] = {}
        self.total = 0
        self.flooding = False
        self.unattributed = 0  # records not built while flooding
        self._flood_t = -float("inf")
        self._window_t = -float("inf")
        self._window_lines = self._window_count = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING:
            return True
        try:
            text = record.getMessage()
        except Exception:  # a record whose arguments do not fit its format: still one line
            text = f"{record.msg!r} % {record.args!r}"
        m = _CLIENT.search(text)
        who = m.group(0) if m else "a client"
        now = self.clock()
        with self.lock:
            self.total += 1
            c = self.clients.get(who)
            if c is None:
                if len(self.clients) >= self.max_clients:
                    who = "other clients"
                c = self.clients.setdefault(who, _Client())
            c.total += 1
            if now - self._window_t >= self.interval_s:
                self._window_t, self._window_lines, self._window_count = now, 0, 0
            self._window_count += 1
            if self._window_count >= self.flood_messages and not self.flooding:
                self.flooding, self._flood_t = True, now
            if now - c.line_t < self.interval_s or self._window_lines >= self.max_lines:
                c.held += 1
                return False
            since, c.held, c.line_t = c.held + 1, 0, now
            self._window_lines += 1
            total = c.total
        record.msg = "%s (client %s: %d bad message(s) since its last line, %d in all; at most one line per %g s)"
        record.args = (foreign(text, 300), who, since, total, self.interval_s)
        return True

    def is_enabled_for(self, logger: logging.Logger, level: int) -> bool:
        """The SDK loggers' ``isEnabledFor`` (:meth:`install`): no, and counted, for a record
        of WARNING and above while flooding."""
        if self.flooding and level >= logging.WARNING:
            with self.lock:
                self.total += 1
                self.unattributed += 1
            return False
        return logging.Logger.isEnabledFor(logger, level)

    def flush(self, force: bool = False) -> None:
        """One line for the messages held back from clients whose interval is over (every
        client with ``force``) and those not told apart while flooding; the SDK's records on
        again once a flood's interval is over; clients that said nothing for an interval
        forgotten."""
        now = self.clock()
        held = []
        with self.lock:
            for who, c in list(self.clients.items()):
                if now - c.line_t < self.interval_s and not force:
                    continue
                if c.held:
                    held.append((who, c.held, c.total))
                    c.held, c.line_t = 0, now
                else:
                    del self.clients[who]
            unattributed = 0
            if self.flooding and (force or now - self._flood_t >= self.interval_s):
                self.flooding, unattributed, self.unattributed = False, self.unattributed, 0
                self._window_t = -float("inf")  # a new interval: a flood that goes on is seen again
        if held or unattributed:
            held.sort(key=lambda h: -h[1])
            shown = "; ".join(f"{w}: {n} ({t} in all)" for w, n, t in held[:5])
            more = f"; and {len(held) - 5} more clients" if len(held) > 5 else ""
            flood = (f"{'; and ' if held else ''}{unattributed} more from clients, not told apart: "
                     f"more than {self.flood_messages} in {self.interval_s:g} s turned the SDK's "
                     f"record of each off (it costs about 50 us a message)") if unattributed else ""
            log.warning("foxglove: bad client messages not logged (at most one line per client "
                        "per %g s): %s%s%s", self.interval_s, shown, more, flood)

    def install(self) -> None:
        """Put the filter and the flood check on the SDK's WebSocket loggers (idempotent)."""
        for name in SDK_WEBSOCKET_LOGGERS:
            lg = logging.getLogger(name)
            lg.addFilter(self)
            lg.isEnabledFor = functools.partial(self.is_enabled_for, lg)  # type: ignore[method-assign]


CLIENT_ERRORS = ClientErrors()  # one per process: the SDK's loggers are the process's


_LEVELS = {logging.DEBUG: "Debug", logging.INFO: "Info", logging.WARNING: "Warning",
           logging.ERROR: "Error", logging.CRITICAL: "Fatal"}


@dataclass
class ViewCounters:
    frames: int = 0
    skipped: int = 0  # frames not built: no viewer subscribed and no file
    images: int = 0
    errors: int = 0
    log_lines: int = 0
    last_error: str = ""
    stage_s: dict = field(default_factory=dict)  # last frame: build, live, mcap, image


class _Output:
    """One sink's context with every channel on it: the live server's or the MCAP file's (two
    contexts, so that each one's cost is measured on its own)."""

    def __init__(self, name: str):
        import foxglove
        from foxglove.channels import (CompressedImageChannel, ImageAnnotationsChannel,
                                       JointStatesChannel, LogChannel, SceneUpdateChannel)

        self.name = name
        self.context = ctx = foxglove.Context()
        self.scene = SceneUpdateChannel(V.SCENE, context=ctx)
        self.joints = JointStatesChannel(V.JOINT_STATES, context=ctx)
        self.command = JointStatesChannel(V.JOINT_COMMAND, context=ctx)
        self.log = LogChannel(V.LOG, context=ctx)
        self.image = CompressedImageChannel(V.IMAGE, context=ctx)
        self.surface = ImageAnnotationsChannel(V.IMAGE_SURFACE, context=ctx)
        self.json = {topic: foxglove.Channel(topic, schema=schema, context=ctx)
                     for topic, schema in V.JSON_SCHEMAS.items()}

    def wants_frame(self) -> bool:
        return any(ch.has_sinks() for ch in (self.scene, self.joints, self.command,
                                             *self.json.values()))

    def wants_image(self) -> bool:
        return self.image.has_sinks() or self.surface.has_sinks()


class FoxgloveView:
    """Foxglove channels with a live server and/or an MCAP file (each on a context of its own).

    :param joint_names: the arm's joint names (the JointStates' names).
    :param scene: the static scene (:class:`VizScene`); replace with :meth:`set_scene`.
    :param listen: ``HOST:PORT`` on the loopback for the live server (default
        ``127.0.0.1:8765``; port 0 picks a free one), or None for no server.
    :param mcap_path: a file to record into, or None; ``mcap_compression`` "lz4" or "none".
    :param backlog: messages queued per viewer before the oldest data message is dropped.
    :param static_every_n_frames: the object and path are sent again every N frames (a viewer
        that connects later sees them within N frames), and whenever the scene changes.
    A frame that no viewer has subscribed to and no file records is not built at all.
    Raises ConfigError for a listen address off the loopback or a bad compression, AmsipError if
    the server cannot listen or the file cannot be created.
    """

    def __init__(self, joint_names: Sequence[str], scene: VizScene, *,
                 listen: str | None = DEFAULT_LISTEN, mcap_path: str | None = None,
                 mcap_compression: str = "lz4", name: str = "amsipd", backlog: int = 64,
                 static_every_n_frames: int = 33, allow_overwrite: bool = False):
        import foxglove

        hostport = None if listen is None else loopback_hostport(listen)
        if mcap_compression not in MCAP_COMPRESSIONS:
            raise ConfigError([f"<telemetry.foxglove>: mcap_compression: {mcap_compression!r} "
                               f"(allowed: {', '.join(MCAP_COMPRESSIONS)}; zstd stalls writes)"])
        self.msgs = _Messages(joint_names)
        self.scene = scene
        if scene.planar:
            self.msgs.outlines(scene)  # once, at start-up
        self.static_every = max(1, int(static_every_n_frames))
        self.counters = ViewCounters()
        self.log_queue = LogQueue()
        self._last_error_log = -float("inf")
        self._next_flush = 0.0
        self._static_due = True
        self._static: tuple = (None, [])
        self.closed = False
        self.server = self.mcap = None
        self.outputs: list[_Output] = []
        try:
            if mcap_path is not None:
                out = _Output("mcap")
                self.mcap = foxglove.open_mcap(mcap_path, allow_overwrite=allow_overwrite,
                                               context=out.context,
                                               writer_options=_mcap_options(mcap_compression))
                self.outputs.append(out)
            if hostport is not None:
                out = _Output("live")
                CLIENT_ERRORS.install()  # before a client can connect
                self.server = foxglove.start_server(name=name, host=hostport[0], port=hostport[1],
                                                    context=out.context,
                                                    message_backlog_size=int(backlog))
                self.outputs.append(out)
        except Exception as e:
            self.close()
            raise AmsipError(f"foxglove: cannot start ({'listen ' + listen if listen else ''}"
                             f"{' mcap ' + str(mcap_path) if mcap_path else ''}): {e} (is the "
                             f"port taken or the file there? change telemetry.foxglove.listen)") from None

    @property
    def port(self) -> int | None:
        """The live server's port (the one picked when listening on port 0)."""
        return None if self.server is None else self.server.port

    def wants_frame(self) -> bool:
        """Whether a frame would go anywhere (a subscribed viewer or the file)."""
        return any(o.wants_frame() for o in self.outputs)

    def wants_image(self) -> bool:
        return any(o.wants_image() for o in self.outputs)

    def set_scene(self, scene: VizScene) -> None:
        """A new workpiece or path: the static entities go out with the next frame."""
        if scene.planar:
            self.msgs.outlines(scene)
        self.scene = scene
        self._static_due = True

    def _stamp(self, now_ns: int):
        return self.msgs.M.Timestamp(sec=now_ns // 1_000_000_000, nsec=now_ns % 1_000_000_000)

    def log_frame(self, frame: VizFrame, payloads: dict[str, dict] | None = None,
                  log_time_ns: int | None = None) -> None:
        """Log one frame: the scene, both JointStates, the JSON payloads (telemetry topic ->
        payload, as :func:`amsipd.runtime.payloads.frame_payloads` returns) and the queued log
        lines. Never raises."""
        if self.closed:
            return
        self._flush_client_errors()
        try:
            outs = [o for o in self.outputs if o.wants_frame()]
            now = time.time_ns() if log_time_ns is None else int(log_time_ns)
            if not outs:
                self.counters.skipped += 1
                for o in self.outputs:
                    self._drain_log(o, now, keep=True)
                return
            t0 = time.perf_counter()
            stamp = self._stamp(now)
            n = self.counters.frames
            static = self._static_due or n % self.static_every == 0
            entities = list(self._static_entities(stamp)) if static else []
            entities += self.msgs.frame_entities(frame, self.scene.nk, stamp)
            update = self.msgs.M.SceneUpdate(entities=entities)
            joints = self.msgs.joint_states(stamp, frame.q_rad, frame.qdot_rad_s)
            command = self.msgs.joint_states(stamp, frame.q_target_rad, frame.command_rad_s)
            texts = [(V.JSON_TOPIC_OF.get(topic), dumps(payload))
                     for topic, payload in (payloads or {}).items()]
            stage = {"build": time.perf_counter() - t0}
            records = self._take_log()
            for o in outs:
                t1 = time.perf_counter()
                o.scene.log(update, log_time=now)
                o.joints.log(joints, log_time=now)
                o.command.log(command, log_time=now)
                for topic, text in texts:
                    ch = o.json.get(topic)
                    if ch is not None:
                        ch.log(text, log_time=now)
                self._log_records(o, records, now)
                stage[o.name] = time.perf_counter() - t1
            self._static_due = False
            self.counters.frames = n + 1
            self.counters.stage_s = stage
        except Exception as e:
            self._error(f"log_frame: {e}")

    def log_json(self, topic: str, payload: Any, log_time_ns: int | None = None) -> None:
        """One telemetry payload (topic of :data:`amsipd.schema.telemetry.TOPICS`) on its JSON
        channel alone (``amsipd record`` writes them as they arrive). Never raises."""
        if self.closed:
            return
        try:
            now = time.time_ns() if log_time_ns is None else int(log_time_ns)
            text = payload if isinstance(payload, str) else dumps(payload)
            for o in self.outputs:
                ch = o.json.get(V.JSON_TOPIC_OF.get(topic, ""))
                if ch is not None:
                    ch.log(text, log_time=now)
        except Exception as e:
            self._error(f"log_json: {e}")

    def skip(self, log_time_ns: int | None = None) -> None:
        """A frame nobody wants (no subscribed viewer, no file): counted, log lines kept."""
        self._flush_client_errors()
        self.counters.skipped += 1
        now = time.time_ns() if log_time_ns is None else int(log_time_ns)
        for o in self.outputs:
            self._drain_log(o, now)

    def log_image(self, image: np.ndarray, polylines_px=(), width_px: int = 320,
                  log_time_ns: int | None = None, quality: int = 80) -> None:
        """The camera's frame (grey or BGR uint8) as JPEG, downscaled to ``width_px``, and the
        extracted surface (polylines in the image's pixels) as annotations on it. Never raises."""
        if self.closed or not self.wants_image():
            return
        try:
            jpeg, scale = encode_jpeg(image, width_px, quality)
        except Exception as e:
            self._error(f"log_image: {e}")
            return
        self.log_jpeg(jpeg, polylines_px, scale, log_time_ns)

    def log_jpeg(self, jpeg: bytes, polylines_px=(), scale: float = 1.0,
                 log_time_ns: int | None = None) -> None:
        """A JPEG of the camera's frame and the surface (polylines in the full image's pixels,
        drawn at ``scale``, the JPEG's size over the full image's). Never raises."""
        if self.closed:
            return
        try:
            outs = [o for o in self.outputs if o.wants_image()]
            if not outs:
                return
            t0 = time.perf_counter()
            now = time.time_ns() if log_time_ns is None else int(log_time_ns)
            stamp = self._stamp(now)
            M = self.msgs.M
            msg = M.CompressedImage(timestamp=stamp, frame_id=V.CAMERA_FRAME, data=bytes(jpeg),
                                    format="jpeg")
            colour = self.msgs.color(SURFACE_RGBA)
            P2 = M.Point2
            points = [M.PointsAnnotation(
                timestamp=stamp, type=M.PointsAnnotationType.LineStrip,
                points=[P2(x=float(x) * scale, y=float(y) * scale)
                        for x, y in np.asarray(pl, float).reshape(-1, 2).tolist()],
                outline_color=colour, thickness=2.0)
                for pl in polylines_px if len(pl) >= 2]
            ann = M.ImageAnnotations(points=points)
            for o in outs:
                o.image.log(msg, log_time=now)
                o.surface.log(ann, log_time=now)
            self.counters.images += 1
            self.counters.stage_s = dict(self.counters.stage_s, image=time.perf_counter() - t0)
        except Exception as e:
            self._error(f"log_image: {e}")

    def _static_entities(self, stamp) -> list:
        """The object and path entities, built once per scene (their stamp: the first send)."""
        if self._static[0] is not self.scene:
            self._static = (self.scene, self.msgs.static_entities(self.scene, stamp))
        return self._static[1]

    def _take_log(self) -> list:
        q = self.log_queue.records
        out = []
        while q:
            out.append(q.popleft())
        return out

    def _drain_log(self, o: _Output, now_ns: int, keep: bool = False) -> None:
        """Log lines when no frame goes out: to a subscribed Log channel, else kept queued."""
        if o.log.has_sinks():
            self._log_records(o, self._take_log(), now_ns)

    def _log_records(self, o: _Output, records: list, now_ns: int) -> None:
        M = self.msgs.M
        for r in records:
            ns = int(r.created * 1e9)
            o.log.log(M.Log(
                timestamp=M.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
                level=getattr(M.LogLevel, _LEVELS.get(r.levelno, "Unknown")),
                message=r.getMessage(), name=r.name, file=r.pathname or "", line=r.lineno or 0),
                log_time=now_ns)
            self.counters.log_lines += 1

    def _flush_client_errors(self) -> None:
        """The clients' held-back bad messages, reported at most once a second (a dict walk)."""
        if self.server is not None and time.monotonic() >= self._next_flush:
            self._next_flush = time.monotonic() + 1.0
            CLIENT_ERRORS.flush()

    def _error(self, what: str) -> None:
        self.counters.errors += 1
        self.counters.last_error = what
        now = time.monotonic()
        if now - self._last_error_log >= ERROR_LOG_INTERVAL_S:
            log.warning("foxglove: %s; %d errors so far", what, self.counters.errors)
            self._last_error_log = now

    def close(self) -> None:
        """Finish the MCAP file and stop the server; idempotent. The server's stop is waited for
        at most ``SERVER_STOP_S``: after a flood it first works through every message a client
        left queued (measured: 13,000 a second, for seconds), and the stop must not wait for a
        client (the rest ends with the process)."""
        if self.closed:
            return
        self.closed = True
        for what, obj, method in (("mcap", self.mcap, "close"), ("server", self.server, "stop")):
            if obj is None:
                continue
            try:
                if what == "server":
                    _bounded(obj.stop, SERVER_STOP_S, "foxglove: the server did not stop within "
                             f"{SERVER_STOP_S:g} s (clients' queued messages); left to the process's end")
                else:
                    obj.close()
            except Exception as e:
                log.warning("foxglove: closing the %s: %s", what, e)
        if self.server is not None:
            CLIENT_ERRORS.flush(force=True)  # the counts of the last interval
        self.server = self.mcap = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _bounded(call, timeout_s: float, late: str) -> None:
    """``call()`` in a thread of its own, waited for at most ``timeout_s`` (then ``late`` is
    logged and the thread left running: it is a daemon thread)."""
    errors: list = []

    def run() -> None:
        try:
            call()
        except Exception as e:
            errors.append(e)

    th = threading.Thread(target=run, name="foxglove-stop", daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        log.warning("%s", late)
    elif errors:
        raise errors[0]


def encode_jpeg(image: np.ndarray, width_px: int = 320, quality: int = 80) -> tuple[bytes, float]:
    """(JPEG bytes, scale) of a grey or BGR uint8 image downscaled to ``width_px`` (OpenCV,
    which releases the GIL while it works)."""
    import cv2

    img = np.asarray(image)
    scale = min(1.0, float(width_px) / img.shape[1])
    if scale < 1.0:
        img = cv2.resize(img, (int(round(img.shape[1] * scale)), int(round(img.shape[0] * scale))),
                         interpolation=cv2.INTER_AREA)
    ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return jpg.tobytes(), scale


def _mcap_options(compression: str):
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    return MCAPWriteOptions(compression=MCAPCompression.Lz4 if compression == "lz4" else None,
                            profile="")
