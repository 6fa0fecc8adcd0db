"""Immutable numeric models built once from the configuration (the Pinocchio ``Model`` idea):
the arm (:class:`ArmModel`), the scene's object, bands and hand path (:class:`SceneModel`).

The hot path only reads these arrays; nothing here is built per cycle.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from . import _kernels as K
from .config import LoadedScene, PathConfig, Robot, Scene, load_scene


def ball_volume(p: int) -> float:
    """c_p = pi^(p/2) / Gamma(p/2 + 1), the volume of the unit p-ball (eq. 14)."""
    return math.pi ** (p / 2) / math.gamma(p / 2 + 1)


@dataclass(frozen=True, eq=False)
class ArmModel:
    """A serial arm of n revolute joints as DH arrays (a planar chain: alpha = d = 0).

    Frame k = origin of DH frame k (planar: end of link k); frame 0 = base, frame n = hand.
    """

    name: str
    kind: str  # "planar" | "dh"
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

    @property
    def n(self) -> int:
        return self.a_m.shape[0]

    @property
    def dh_arrays(self) -> tuple:
        return (self.cos_alpha, self.sin_alpha, self.a_m, self.d_m, self.offset_rad)

    @property
    def reach_m(self) -> float:
        """An upper bound of the distance from the base to any frame (m)."""
        return float(np.sum(np.hypot(self.a_m, self.d_m)))

    @classmethod
    def from_config(cls, robot: Robot) -> "ArmModel":
        n = robot.n
        if robot.kind == "planar":
            alpha = np.zeros(n)
            a = np.asarray(robot.links_m, float)
            d = np.zeros(n)
            off = np.zeros(n)
        else:
            alpha = np.radians([r.alpha_deg for r in robot.dh])
            a = np.array([r.a_m for r in robot.dh], float)
            d = np.array([r.d_m for r in robot.dh], float)
            off = np.radians([r.theta_offset_deg for r in robot.dh])
        lims = np.radians([j.position_limits_deg for j in robot.joints])
        ca, sa = np.cos(alpha), np.sin(alpha)
        ca[np.abs(ca) < 1e-15] = 0.0  # cos(90 deg) is 6e-17 in floating point; make it exact
        sa[np.abs(sa) < 1e-15] = 0.0
        segs = robot.specified_points.links
        base = cls(
            name=robot.name, kind=robot.kind, m=robot.m,
            cos_alpha=ca, sin_alpha=sa, a_m=a, d_m=d, offset_rad=off,
            lower_rad=lims[:, 0].copy(), upper_rad=lims[:, 1].copy(),
            vmax_rad_s=np.array([j.velocity_limit_rad_s for j in robot.joints], float),
            joint_names=tuple(j.name for j in robot.joints),
            amsi_frames=np.asarray(robot.amsi_points, np.int64),
            ranks=np.zeros(len(robot.amsi_points), np.int64),
            c_p=np.zeros(len(robot.amsi_points)),
            seg_from=np.array([s.from_frame for s in segs], np.int64),
            seg_to=np.array([s.to_frame for s in segs], np.int64),
            seg_pen_only=np.array([s.penetration_only for s in segs], bool),
            per_link=robot.specified_points.per_link,
        )
        ranks = structural_ranks(base)
        keep = ranks > 0
        object.__setattr__(base, "amsi_frames", base.amsi_frames[keep].copy())
        object.__setattr__(base, "ranks", ranks[keep].copy())
        object.__setattr__(base, "c_p", np.array([ball_volume(int(p)) for p in ranks[keep]]))
        for arr in (ca, sa, a, d, off, base.lower_rad, base.upper_rad, base.vmax_rad_s):
            arr.setflags(write=False)
        return base

    @functools.cached_property
    def continuous(self) -> np.ndarray:
        """(n,) bool, read-only: joints whose limits span the whole circle turn without a stop
        (as URDF's continuous joints); their angles wrap to [-pi, pi). Computed once (the
        control thread asks every cycle)."""
        c = (self.upper_rad - self.lower_rad) >= 2 * math.pi - 1e-9
        c.setflags(write=False)
        return c

    def joint_diff(self, q_to, q_from) -> np.ndarray:
        """q_to - q_from (rad), the short way round on continuous joints."""
        d = np.asarray(q_to, float) - np.asarray(q_from, float)
        return np.where(self.continuous, (d + math.pi) % (2 * math.pi) - math.pi, d)

    def integrate(self, q, qdot_rad_s, dt_s: float) -> np.ndarray:
        """q + qdot dt: continuous joints wrapped, the others clamped to their limits."""
        q = np.asarray(q, float) + np.asarray(qdot_rad_s, float) * dt_s
        wrapped = (q + math.pi) % (2 * math.pi) - math.pi
        return np.where(self.continuous, wrapped, np.clip(q, self.lower_rad, self.upper_rad))

    def random_q(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Uniform random configurations within the joint limits, (count, n) rad."""
        return rng.uniform(self.lower_rad, self.upper_rad, size=(count, self.n))


def structural_ranks(arm: ArmModel, samples: int = 8, seed: int = 12345) -> np.ndarray:
    """p_i: the generic rank of M_i = J_i N (eq. 6) for each AMSI point, computed once per arm as
    the largest numerical rank over a few random configurations."""
    from .kinematics import jacobian  # local: kinematics needs this module

    rng = np.random.default_rng(seed)
    q = arm.random_q(rng, samples)
    Jn = jacobian(arm, q, arm.n)
    N = np.eye(arm.n) - np.linalg.pinv(Jn) @ Jn
    ranks = np.zeros(len(arm.amsi_frames), np.int64)
    for i, f in enumerate(arm.amsi_frames):
        s = np.linalg.svd(jacobian(arm, q, int(f)) @ N, compute_uv=False)
        ranks[i] = int(np.max(np.sum(s > 1e-9 * max(1.0, s.max()), axis=-1)))
    return ranks


@dataclass(frozen=True, eq=False)
class HandPath:
    """The desired hand trajectory r_d(t) (m) and its velocity (m/s): a polyline at constant speed
    or a straight line r_d = start + velocity t (eq. 26)."""

    vertices_m: np.ndarray  # (V, m) polyline vertices (a line: its two ends)
    cum_s_m: np.ndarray  # (V,) arclength at each vertex
    speed_m_s: float
    duration_s: float

    @classmethod
    def from_config(cls, p: PathConfig) -> "HandPath":
        if p.kind == "polyline":
            v = np.asarray(p.points_m, float)
            speed = p.speed_m_s
        else:
            start = np.asarray(p.start_m, float)
            vel = np.asarray(p.velocity_m_s, float)
            v = np.stack([start, start + vel * p.duration_s])
            speed = float(np.linalg.norm(vel))
        seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        duration = p.duration_s if p.kind == "line" else float(cum[-1] / speed)
        return cls(v, cum, speed, duration)

    @property
    def length_m(self) -> float:
        return float(self.cum_s_m[-1])

    def at_arclength(self, s_m) -> np.ndarray:
        """Point(s) at arclength s (m), clamped to the path: (...,) -> (..., m)."""
        s = np.asarray(s_m, float)
        flat = np.ascontiguousarray(s.reshape(-1))
        out = np.empty((flat.shape[0], self.vertices_m.shape[1]))
        K.polyline_points(self.cum_s_m, self.vertices_m, flat, out)
        return out.reshape(*s.shape, self.vertices_m.shape[1])

    def position(self, t_s) -> np.ndarray:
        """r_d(t) (m); held at the end after the path's duration."""
        return self.at_arclength(np.asarray(t_s, float) * self.speed_m_s)

    def velocity(self, t_s) -> np.ndarray:
        """rdot_d(t) (m/s); zero before 0 and after the end."""
        t = np.asarray(t_s, float)
        s = t * self.speed_m_s
        k = np.clip(np.searchsorted(self.cum_s_m, s, side="right") - 1, 0, len(self.cum_s_m) - 2)
        d = self.vertices_m[k + 1] - self.vertices_m[k]
        v = d / np.linalg.norm(d, axis=-1, keepdims=True) * self.speed_m_s
        moving = ((t >= 0) & (s < self.length_m))[..., None]
        return np.where(moving, v, 0.0)


@dataclass(frozen=True, eq=False)
class SceneModel:
    """The object (polygon or boxes), the potential bands (eqs. 9-10), the path and preview time."""

    name: str
    polygon_m: np.ndarray  # (P, 2); (1, 2) zeros when the object is boxes
    boxes_m: np.ndarray  # (B, 2, 3) min/max corners; (1, 2, 3) when the object is a polygon
    v0: float
    v: np.ndarray  # (nk,) v_1..v_nk
    dh_m: float
    path: HandPath
    preview_s: float
    grid: np.ndarray = field(repr=False)  # band codes of the polygon (polygon_band_grid)
    grid_origin_m: tuple[float, float] = (0.0, 0.0)
    grid_h_m: float = 0.0  # 0: no grid (exact distance everywhere)

    @classmethod
    def from_config(cls, scene: Scene, grid_h_m: float = 0.004) -> "SceneModel":
        pot = scene.potential
        path = HandPath.from_config(scene.path)
        if scene.object.polygon_m is not None:
            poly = np.asarray(scene.object.polygon_m, float)
            boxes = np.zeros((1, 2, 3))
            grid, origin, h = polygon_band_grid(poly, pot.dh_m, len(pot.v), grid_h_m)
        else:
            poly = np.zeros((1, 2))
            boxes = np.array([[b.min_m, b.max_m] for b in scene.object.boxes], float)
            grid, origin, h = np.full((1, 1), -1, np.int8), (0.0, 0.0), 0.0
        return cls(scene.name, poly, boxes, float(pot.v0), np.asarray(pot.v, float), pot.dh_m, path,
                   scene.preview_s, grid, origin, h)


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

    def code(dist):
        k = np.floor(dist / dh_m).astype(np.int64) + 1
        return np.where(dist < 0, 0, np.minimum(k, nk + 1))

    lo_code, hi_code = code(d - r), code(d + r)
    grid = np.where(lo_code == hi_code, lo_code, -1).astype(np.int8)
    return grid, (float(lo[0]), float(lo[1])), h_m


@dataclass(frozen=True, eq=False)
class World:
    """What one scene file gives: the validated config, the arm and the scene models."""

    config: LoadedScene
    arm: ArmModel
    scene: SceneModel


def load_world(name: str) -> World:
    """Load a scene by name or path and build its models."""
    cfg = load_scene(name)
    return World(cfg, ArmModel.from_config(cfg.robot), SceneModel.from_config(cfg.scene))
