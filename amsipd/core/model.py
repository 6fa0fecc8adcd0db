"""Immutable numeric models (the Pinocchio ``Model`` idea): the arm (:class:`ArmModel`), the
object as the index sees it (:class:`Workpiece`), and the scene's bands, hand path and preview
time around it (:class:`SceneModel`). :mod:`amsipd.core.world` builds them from configuration.

The hot path only reads these arrays; nothing here is built per cycle. A new workpiece (the
camera saw something new) is a new :class:`Workpiece` with a higher version, put into the scene
with :meth:`SceneModel.with_workpiece`.
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from ..schema.robot_scene import PathConfig, Scene
from . import angles
from . import rotations as rot
from . import kernels as K
from .bands import band_codes
from .task_kernels import task_code, task_shape


def ball_volume(p: int) -> float:
    """c_p = pi^(p/2) / Gamma(p/2 + 1), the volume of the unit p-ball (eq. 14)."""
    return math.pi ** (p / 2) / math.gamma(p / 2 + 1)


@dataclass(frozen=True, eq=False)
class ArmModel:
    """A serial arm of n revolute joints: DH arrays (a planar chain: alpha = d = 0), or a general
    chain (a URDF's, :mod:`amsipd.core.chain`: ``origin_rot``/``origin_trans``; its DH arrays
    are zeros).

    Frame k = origin of DH frame k (planar: end of link k); frame 0 = base, frame n = hand. In a
    general chain frame k (k < n) is the position of joint k+1, frame n the hand (tip_link).
    """

    name: str
    kind: str  # "planar" | "dh" | "urdf"
    m: int  # task dimension (hand position only)
    cos_alpha: np.ndarray  # (n,)
    sin_alpha: np.ndarray  # (n,)
    a_m: np.ndarray  # (n,)
    d_m: np.ndarray  # (n,)
    offset_rad: np.ndarray  # (n,)
    lower_rad: np.ndarray  # (n,) joint position limits
    upper_rad: np.ndarray  # (n,)
    vmax_rad_s: np.ndarray  # (n,) joint velocity limits
    joint_names: tuple[str, ...]
    amsi_frames: np.ndarray  # (K,) int64, points with structural rank 0 dropped
    ranks: np.ndarray  # (K,) int64 structural ranks p_i
    c_p: np.ndarray  # (K,) c_p of each point (eq. 14)
    seg_from: np.ndarray  # (L,) int64
    seg_to: np.ndarray  # (L,) int64
    seg_pen_only: np.ndarray  # (L,) bool
    per_link: int
    # a general chain: joint origins (n+1, 3, 3) rotations and (n+1, 3) translations (m), row n
    # the tip; None for a DH or planar arm
    origin_rot: np.ndarray | None = None
    origin_trans: np.ndarray | None = None
    # (name, frame index) of every named point: the links of a URDF's chain at a frame, "frame k"
    # for a DH or planar arm
    named_frames: tuple[tuple[str, int], ...] = ()
    # the task (amsipd.core.task): "position" | "axis" | "pose" (a planar arm's pose:
    # its position and hand angle); its rows task_m and its targets' width target_w follow
    task_kind: str = "position"
    task_m: int = dataclasses.field(default=0, init=False)
    target_w: int = dataclasses.field(default=0, init=False)
    # the tool (TCP) folded into the chain's frame n: ((x, y, z) m, (roll, pitch, yaw) deg), or None
    tool: tuple | None = None

    def __post_init__(self):
        tm, tw = task_shape(self.task_kind, self.m)
        object.__setattr__(self, "task_m", tm)
        object.__setattr__(self, "target_w", tw)

    @property
    def task_code(self) -> int:
        """The task kind's code for the kernels (amsipd.core.task_kernels.TASK_*)."""
        return task_code(self.task_kind, self.m)

    @property
    def n(self) -> int:
        return self.lower_rad.shape[0]

    @property
    def chain(self) -> tuple:
        """The kernels' chain arrays (amsipd.core.chain_kernels): DH (cos alpha, sin alpha, a, d,
        offset) or general (origin rotations, origin translations, offset)."""
        if self.origin_rot is not None:
            return (self.origin_rot, self.origin_trans, self.offset_rad)
        return (self.cos_alpha, self.sin_alpha, self.a_m, self.d_m, self.offset_rad)

    @property
    def reach_m(self) -> float:
        """An upper bound of the distance from the base to any frame (m)."""
        if self.origin_trans is not None:
            return float(np.sum(np.linalg.norm(self.origin_trans, axis=1)))
        return float(np.sum(np.hypot(self.a_m, self.d_m)))

    @functools.cached_property
    def continuous(self) -> np.ndarray:
        """(n,) bool, read-only: joints whose limits span the whole circle turn without a stop
        (as URDF's continuous joints); their angles wrap to [-pi, pi). Computed once (the
        control thread asks every cycle)."""
        c = angles.continuous(self.lower_rad, self.upper_rad)
        c.setflags(write=False)
        return c

    def joint_diff(self, q_to, q_from) -> np.ndarray:
        """q_to - q_from (rad), the short way round on continuous joints."""
        return angles.joint_diff(q_to, q_from, self.continuous)

    def integrate(self, q, qdot_rad_s, dt_s: float) -> np.ndarray:
        """q + qdot dt: continuous joints wrapped, the others clamped to their limits."""
        return angles.integrate(q, qdot_rad_s, dt_s, self.lower_rad, self.upper_rad, self.continuous)

    def random_q(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Uniform random configurations within the joint limits, (count, n) rad."""
        return rng.uniform(self.lower_rad, self.upper_rad, size=(count, self.n))


@dataclass(frozen=True, eq=False)
class HandPath:
    """The desired TCP trajectory r_d(t) (m) and its velocity (m/s): a polyline at constant speed,
    a straight line r_d = start + velocity t (eq. 26), or waypoints at given times (piecewise
    linear in time); and, when the path gives one, the TCP's desired orientation R_d(t) (held, or
    slerped between the vertices at constant rate) with its angular velocity in the base frame.

    ``times_s`` (V,) the vertex times of a timed path (None: constant speed, the vertex at
    arclength s reached at s / speed; ``speed_m_s`` is then the mean speed). ``rotations``
    (V, 3, 3) R_d at each vertex and ``rotvecs_rad`` (V-1, 3) each segment's rotation vector w_k:
    R_d = exp(u [w_k]x) R_k at the fraction u of the segment's time (a planar hand's angle, or
    a held orientation, needs no more). ``axis_only``: the path gave the tool's z axis only
    (R_d[:, 2] is meant; its roll is arbitrary).
    """

    vertices_m: np.ndarray  # (V, m) polyline vertices (a line: its two ends)
    cum_s_m: np.ndarray  # (V,) arclength at each vertex
    speed_m_s: float
    duration_s: float
    times_s: np.ndarray | None = None  # (V,) a timed path's vertex times (s)
    rotations: np.ndarray | None = None  # (V, 3, 3) R_d at the vertices
    rotvecs_rad: np.ndarray | None = None  # (V-1, 3) w_k of each segment (base frame)
    axis_only: bool = False

    @classmethod
    def from_config(cls, p: PathConfig) -> "HandPath":
        times = None
        if p.kind == "polyline":
            v = np.asarray(p.points_m, float)
            speed = p.speed_m_s
        elif p.kind == "waypoints":
            v = np.asarray([w.position_m for w in p.waypoints], float)
            if p.waypoints[0].t_s is not None:
                times = np.asarray([w.t_s for w in p.waypoints], float)
            speed = p.speed_m_s
        else:
            start = np.asarray(p.start_m, float)
            vel = np.asarray(p.velocity_m_s, float)
            v = np.stack([start, start + vel * p.duration_s])
            speed = float(np.linalg.norm(vel))
        seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        if times is not None:
            duration = float(times[-1])
            speed = float(cum[-1] / duration)
        else:
            duration = p.duration_s if p.kind == "line" else float(cum[-1] / speed)
        rotations, rotvecs = path_rotations(p, v.shape[0])
        return cls(v, cum, speed, duration, times, rotations, rotvecs, p.orientation_key == "axis")

    @property
    def length_m(self) -> float:
        return float(self.cum_s_m[-1])

    @property
    def has_orientation(self) -> bool:
        return self.rotations is not None

    @functools.cached_property
    def vertex_times_s(self) -> np.ndarray:
        """(V,) the time (s) at which each vertex is reached (computed once)."""
        return self.times_s if self.times_s is not None else self.cum_s_m / self.speed_m_s

    def time_at_arclength(self, s_m) -> np.ndarray:
        """The path time (s) at arclength ``s_m`` (...) m."""
        if self.times_s is None:
            return np.asarray(s_m, float) / self.speed_m_s
        return np.interp(s_m, self.cum_s_m, self.times_s)

    def arclength_at(self, t_s: float) -> float:
        """The path length (m) done at path time ``t_s`` (s), clamped to the path: the inverse of
        :meth:`time_at_arclength`."""
        if self.times_s is not None:
            return float(np.interp(t_s, self.times_s, self.cum_s_m))
        return float(min(max(t_s, 0.0) * self.speed_m_s, self.length_m))

    def at_arclength(self, s_m) -> np.ndarray:
        """Point(s) at arclength s (m), clamped to the path: (...,) -> (..., m)."""
        s = np.asarray(s_m, float)
        flat = np.ascontiguousarray(s.reshape(-1))
        out = np.empty((flat.shape[0], self.vertices_m.shape[1]))
        K.polyline_points(self.cum_s_m, self.vertices_m, flat, out)
        return out.reshape(*s.shape, self.vertices_m.shape[1])

    def position(self, t_s) -> np.ndarray:
        """r_d(t) (m); held at the end after the path's duration."""
        if self.times_s is not None:
            return self.at_arclength(np.interp(t_s, self.times_s, self.cum_s_m))
        return self.at_arclength(np.asarray(t_s, float) * self.speed_m_s)

    def velocity(self, t_s) -> np.ndarray:
        """rdot_d(t) (m/s); zero before 0 and after the end."""
        t = np.asarray(t_s, float)
        if self.times_s is not None:
            k = self._segment(t)
            v = (self.vertices_m[k + 1] - self.vertices_m[k]) / \
                (self.times_s[k + 1] - self.times_s[k])[..., None]
            return np.where(((t >= 0) & (t < self.duration_s))[..., None], v, 0.0)
        s = t * self.speed_m_s
        k = np.clip(np.searchsorted(self.cum_s_m, s, side="right") - 1, 0, len(self.cum_s_m) - 2)
        d = self.vertices_m[k + 1] - self.vertices_m[k]
        v = d / np.linalg.norm(d, axis=-1, keepdims=True) * self.speed_m_s
        moving = ((t >= 0) & (s < self.length_m))[..., None]
        return np.where(moving, v, 0.0)

    def _segment_one(self, t: float) -> int:
        """:meth:`_segment` of one time (s)."""
        T = self.vertex_times_s
        return min(max(bisect.bisect_right(T, t) - 1, 0), len(T) - 2)

    def _segment(self, t) -> np.ndarray:
        """The segment (index of its first vertex) in whose time ``t`` (...) s falls, clipped."""
        return np.clip(np.searchsorted(self.vertex_times_s, t, side="right") - 1, 0,
                       len(self.cum_s_m) - 2)

    def rotation(self, t_s) -> np.ndarray | None:
        """R_d(t) (..., 3, 3), the TCP's desired orientation in the base frame (held before 0 and
        after the end; slerp at constant rate along each segment); None for a position-only path."""
        if self.rotations is None:
            return None
        t = np.asarray(t_s, float)
        if not self.rotvecs_rad.any():  # held along the whole path: nothing to interpolate
            return np.broadcast_to(self.rotations[0], t.shape + (3, 3)).copy()
        T = self.vertex_times_s
        if t.ndim == 0:  # one time (the control cycle's): scalar arithmetic, the same maths
            k = self._segment_one(float(t))
            u = min(max((float(t) - T[k]) / (T[k + 1] - T[k]), 0.0), 1.0)
            wx, wy, wz = (u * self.rotvecs_rad[k]).tolist()
            return rot.so3_exp_one(wx, wy, wz) @ self.rotations[k]
        k = self._segment(t)
        u = np.clip((t - T[k]) / (T[k + 1] - T[k]), 0.0, 1.0)
        return rot.so3_exp(u[..., None] * self.rotvecs_rad[k]) @ self.rotations[k]

    def angular_velocity(self, t_s) -> np.ndarray:
        """omega_d(t) (..., 3) rad/s in the base frame: w_k over the segment's time, zero before 0
        and after the end, and for a path without orientation."""
        t = np.asarray(t_s, float)
        if self.rotations is None or not self.rotvecs_rad.any():
            return np.zeros(t.shape + (3,))
        T = self.vertex_times_s
        if t.ndim == 0:
            tf = float(t)
            if not 0.0 <= tf < self.duration_s:
                return np.zeros(3)
            k = self._segment_one(tf)
            return self.rotvecs_rad[k] / (T[k + 1] - T[k])
        k = self._segment(t)
        w = self.rotvecs_rad[k] / (T[k + 1] - T[k])[..., None]
        return np.where(((t >= 0) & (t < self.duration_s))[..., None], w, 0.0)

    def target(self, arm, t_s) -> np.ndarray:
        """x_d(t) (..., arm.target_w): the position and the orientation packed for the arm's
        task (:func:`amsipd.core.task.pack_target`)."""
        from .task import pack_target

        return pack_target(arm, self.position(t_s), self.rotation(t_s))


def orientation_matrix(o) -> np.ndarray:
    """R (3, 3) of a schema Orientation (rpy_deg, quat_xyzw or a planar angle_deg) or of a
    Waypoint's own keys (the same ones)."""
    if o.rpy_deg is not None:
        return rot.rpy_matrix(np.radians(o.rpy_deg))
    if o.quat_xyzw is not None:
        return rot.quat_matrix(o.quat_xyzw)
    return rot.rot_z(math.radians(o.angle_deg))


def path_rotations(p: PathConfig, count: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The path's R_d at its ``count`` vertices (count, 3, 3) and each segment's rotation vector
    (count-1, 3) rad (:class:`HandPath`), or (None, None) for a position-only path.

    Between waypoints: the shortest rotation (slerp), log(R_k+1 R_k^T); a planar hand's angle
    linearly, as given (0 -> 270 deg turns 270 deg); tool axes along the great circle, each
    segment's rotation about a_k x a_k+1 applied to the frame so far."""
    key = p.orientation_key
    if key is None:
        return None, None
    if p.orientation is not None or p.axis is not None:  # held along the whole path
        R = orientation_matrix(p.orientation) if p.orientation is not None else rot.align_z(p.axis)
        return np.repeat(R[None], count, axis=0), np.zeros((count - 1, 3))
    w = p.waypoints
    if key == "axis":
        a = np.asarray([x.axis for x in w], float)
        steps = rot.align(a[:-1], a[1:])  # (V-1, 3, 3)
        R = [rot.align_z(a[0])]
        for S in steps:
            R.append(S @ R[-1])
        return np.stack(R), rot.so3_log(steps)
    R = np.stack([orientation_matrix(x) for x in w])
    if key == "angle_deg":
        da = np.radians(np.diff([x.angle_deg for x in w]))
        return R, np.stack([np.zeros_like(da), np.zeros_like(da), da], axis=-1)
    return R, rot.so3_log(R[1:] @ np.swapaxes(R[:-1], -1, -2))


@dataclass(frozen=True, eq=False)
class Workpiece:
    """The object the arm works around, as the index (eqs. 9-10) and the safety layer see it.

    ``polygon_m`` (P, 2) a planar outline ((1, 2) zeros for a spatial scene); ``boxes_m``
    (B, 2, 3) min/max corners ((1, 2, 3) zeros for a planar one); ``grid`` int8 band codes of the
    outline (:func:`polygon_band_grid`) on cells of ``grid_h_m`` from ``grid_origin_m``
    (``grid_h_m`` 0: exact distances everywhere); ``version`` increases with every change, so a
    consumer in another thread or process knows when to take the new one.
    """

    polygon_m: np.ndarray
    boxes_m: np.ndarray
    grid: np.ndarray = dataclasses.field(repr=False)
    grid_origin_m: tuple[float, float] = (0.0, 0.0)
    grid_h_m: float = 0.0
    version: int = 1
    # a sampled signed distance field (an object map: float32 (nx, ny) m on the grid's cells, <0
    # inside) that the clearance uses instead of the polygon; (1, 1) zeros when there is none
    sdf_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 1), np.float32),
                                          repr=False)
    sdf_far_m: float = 0.0  # the field's value off its extent and where it is clamped

    @property
    def sdf_geom(self) -> np.ndarray:
        """(x0, y0, h, far) of the sampled field (h 0: none) for the kernels."""
        h = self.grid_h_m if self.sdf_m.size > 1 else 0.0
        return np.array([*self.grid_origin_m, h, self.sdf_far_m])

    @classmethod
    def of_polygon(cls, polygon_m, dh_m: float, nk: int, grid_h_m: float = 0.004,
                   version: int = 1) -> "Workpiece":
        """A planar outline (P, 2) m with its band grid for bands of width ``dh_m`` (m), ``nk``."""
        poly = np.ascontiguousarray(polygon_m, dtype=float)
        grid, origin, h = polygon_band_grid(poly, dh_m, nk, grid_h_m)
        return cls(poly, np.zeros((1, 2, 3)), grid, origin, h, version)

    @classmethod
    def of_boxes(cls, boxes_m, version: int = 1) -> "Workpiece":
        """Axis-aligned boxes (B, 2, 3) m (exact distances, no grid)."""
        return cls(np.zeros((1, 2)), np.ascontiguousarray(boxes_m, dtype=float),
                   np.full((1, 1), -1, np.int8), (0.0, 0.0), 0.0, version)


@dataclass(frozen=True, eq=False)
class SceneModel:
    """The object (:class:`Workpiece`), the potential bands (eqs. 9-10), the path and the
    preview time. The workpiece's arrays are also reachable as attributes of the scene
    (``polygon_m``, ``boxes_m``, ``grid``, ``grid_origin_m``, ``grid_h_m``)."""

    name: str
    workpiece: Workpiece
    v0: float
    v: np.ndarray  # (nk,) v_1..v_nk
    dh_m: float
    path: HandPath
    preview_s: float
    # the scene's timed obstacles (ground truth): (polygon (k, 2) m, appear_at_s, velocity (2,) m/s)
    obstacles: tuple = ()

    def obstacles_at(self, t_s: float) -> list[np.ndarray]:
        """The obstacles' polygons (k, 2) m that are there at path time ``t_s``."""
        return [poly + vel * (t_s - t0) for poly, t0, vel in self.obstacles if t_s >= t0]

    @classmethod
    def from_config(cls, scene: Scene, grid_h_m: float = 0.004) -> "SceneModel":
        pot = scene.potential
        if scene.object.polygon_m is not None:
            wp = Workpiece.of_polygon(scene.object.polygon_m, pot.dh_m, len(pot.v), grid_h_m)
        else:
            wp = Workpiece.of_boxes([[b.min_m, b.max_m] for b in scene.object.boxes])
        obstacles = tuple((np.asarray(o.polygon_m, float), float(o.appear_at_s),
                           np.asarray(o.velocity_m_s, float)) for o in scene.obstacles)
        return cls(scene.name, wp, float(pot.v0), np.asarray(pot.v, float), pot.dh_m,
                   HandPath.from_config(scene.path), scene.preview_s, obstacles)

    def with_workpiece(self, workpiece: Workpiece) -> "SceneModel":
        """The same scene around another workpiece (no array is copied)."""
        return dataclasses.replace(self, workpiece=workpiece)

    @property
    def polygon_m(self) -> np.ndarray:
        return self.workpiece.polygon_m

    @property
    def boxes_m(self) -> np.ndarray:
        return self.workpiece.boxes_m

    @property
    def grid(self) -> np.ndarray:
        return self.workpiece.grid

    @property
    def grid_origin_m(self) -> tuple[float, float]:
        return self.workpiece.grid_origin_m

    @property
    def grid_h_m(self) -> float:
        return self.workpiece.grid_h_m

    @property
    def sdf_m(self) -> np.ndarray:
        return self.workpiece.sdf_m

    @property
    def sdf_geom(self) -> np.ndarray:
        return self.workpiece.sdf_geom


def polygon_band_grid(poly: np.ndarray, dh_m: float, nk: int, h_m: float):
    """Band codes of eq. 9 on square cells of side h over the polygon's bounding box widened by
    the bands plus two cells: 0 inside, k = 1..nk band u_k, nk+1 beyond, -1 undecided.

    The signed distance is 1-Lipschitz, so within a cell it stays within r = h / sqrt(2) of its
    exact value at the centre: a cell is decided when [d - r, d + r] holds one band. Points in
    undecided cells (near a boundary) get their distance computed exactly, so U is exact.
    Returns (grid int8 (nx, ny), (x0, y0) m, h m); h = 0 disables the grid.
    """
    if h_m <= 0:
        return np.full((1, 1), -1, np.int8), (0.0, 0.0), 0.0
    margin = dh_m * nk + 2 * h_m
    lo = poly.min(axis=0) - margin
    hi = poly.max(axis=0) + margin
    nx, ny = (np.ceil((hi - lo) / h_m).astype(int)).tolist()
    d = K.polygon_field(poly, float(lo[0] + h_m / 2), float(lo[1] + h_m / 2), h_m, nx, ny)
    r = h_m / math.sqrt(2.0) * 1.001 + 1e-12

    lo_code, hi_code = band_codes(d - r, dh_m, nk), band_codes(d + r, dh_m, nk)
    grid = np.where(lo_code == hi_code, lo_code, -1).astype(np.int8)
    return grid, (float(lo[0]), float(lo[1])), h_m
