"""The configuration models of robots and scenes (pydantic v2).

Unknown keys are rejected everywhere; values are immutable. Units are in the field names
(``_m``, ``_deg``, ``_rad_s``, ``_s``). Reading files and reporting problems is
:mod:`amsipd.schema.loading`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

# Every model is strict (Strict below): YAML's true/on/yes, 1 for true, or a quoted "1.0" is not a
# number or a flag (an integer still is a number); and every number is finite unless said so.
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
# YAML gives lists: a fixed-length pair or triple is a tuple validated from a list
Vec2 = Annotated[tuple[FiniteFloat, FiniteFloat], Field(strict=False)]
Vec3 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat], Field(strict=False)]


def number(**bounds) -> Any:
    """A finite float field with bounds (gt, ge, lt, le)."""
    return Annotated[float, Field(allow_inf_nan=False, **bounds)]


class FieldProblem(ValueError):
    """Raised by a model-level check to blame one field (a dotted path below the model)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


class Strict(BaseModel):
    """Base of every configuration model: unknown keys are errors, values are immutable, types
    are strict (no bool for a number, no string for a number or a flag)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


# --------------------------------------------------------------------------- robot


class Joint(Strict):
    name: str = Field(description="the joint's name (S1, E1, ...; the driver's and the telemetry's)")
    position_limits_deg: Vec2 = Field(description="[low, high]: the joint's range; a span of "
                                      "the whole circle makes the joint continuous")
    velocity_limit_rad_s: PositiveFloat = Field(description="the joint's speed limit; a command "
                                                "is scaled down uniformly to keep every joint within")

    @field_validator("position_limits_deg")
    @classmethod
    def _low_le_high(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"low {v[0]} > high {v[1]} (allowed: [low, high] with low <= high)")
        return v


class DHLink(Strict):
    """One row of a standard Denavit-Hartenberg table: T = Rz(theta) Tz(d) Tx(a) Rx(alpha)."""

    alpha_deg: FiniteFloat = Field(description="link twist alpha (rotation about x)")
    a_m: FiniteFloat = Field(description="link length a (along x)")
    d_m: FiniteFloat = Field(description="link offset d (along z)")
    theta_offset_deg: FiniteFloat = Field(0.0, description="added to the joint angle theta")


class Segment(Strict):
    """A link carrying specified points s_ij: from the origin of one frame to that of another
    (planar and dh robots: frame indices; urdf robots: link names, ``from_link``/``to_link``)."""

    from_frame: Annotated[int, Field(ge=0)] | None = Field(
        None, description="the link starts at this frame's origin (0: the base; planar and dh robots)")
    to_frame: Annotated[int, Field(ge=0)] | None = Field(
        None, description="... and ends at this frame's origin (planar and dh robots)")
    from_link: str | None = Field(None, description="the link starts at this URDF link's origin "
                                  "(urdf robots)")
    to_link: str | None = Field(None, description="... and ends at this URDF link's origin "
                                "(urdf robots)")
    penetration_only: bool = Field(False, description="only entering the object counts (v_0), not "
                                   "the bands: the hand link, which touches the surface by design")


class SpecifiedPoints(Strict):
    per_link: Annotated[int, Field(ge=1, le=1000)] = Field(
        description="n_pts: points per link, at fractions (j - 0.5)/n_pts along it")
    links: Annotated[list[Segment], Field(min_length=1)] = Field(
        description="the links that carry specified points s_ij")


class JointLimits(Strict):
    """A urdf robot's joint limits where the YAML overrides the URDF's ``<limit>``."""

    position_limits_deg: Vec2 | None = None
    velocity_limit_rad_s: PositiveFloat | None = None

    @field_validator("position_limits_deg")
    @classmethod
    def _low_le_high(cls, v):
        return Joint._low_le_high(v) if v is not None else v


KINDS_FIELDS = {"planar": ("links_m", "joints"), "dh": ("dh", "joints"),
                "urdf": ("urdf", "base_link", "tip_link")}
KIND_ONLY = ("links_m", "dh", "joints", "urdf", "base_link", "tip_link", "limits")


class Robot(Strict):
    """A serial arm of revolute joints: a planar chain (link lengths), a DH chain, or the chain
    of a URDF between two of its links (docs/robots.md).

    Frame k is the end of link k (planar) or the origin of DH frame k; frame 0 is the base and
    frame n the hand. ``amsi_points`` are frame indices (docs/spec.md, section 1), link names for
    a urdf robot. A urdf robot's chain is read by :func:`amsipd.schema.loading.load_robot`
    (:mod:`amsipd.schema.urdf`); the model alone checks only the YAML.
    """

    name: str = Field(description="the robot's name")
    kind: Literal["planar", "dh", "urdf"] = Field(
        description="planar: a chain in the plane given by links_m; dh: a spatial chain given by "
                    "standard DH rows; urdf: the chain of a URDF between base_link and tip_link")
    links_m: list[PositiveFloat] | None = Field(None, description="link lengths, base to hand "
                                                "(kind planar only)")
    dh: list[DHLink] | None = Field(None, description="one standard DH row per joint "
                                    "(kind dh only)")
    joints: Annotated[list[Joint], Field(min_length=2)] | None = Field(
        None, description="one per link, base to hand; more joints than the hand's 2 or 3 "
                          "coordinates (planar and dh; a urdf robot's come from its URDF)")
    urdf: str | None = Field(None, description="the URDF file, relative to the robot's YAML file "
                             "(kind urdf only)")
    base_link: str | None = Field(None, description="the URDF link the chain starts at (kind urdf)")
    tip_link: str | None = Field(None, description="the hand point: this URDF link's origin "
                                 "(kind urdf)")
    limits: dict[str, JointLimits] | None = Field(
        None, description="per URDF joint name, limits over the URDF's own (kind urdf)")
    amsi_points: Annotated[list[Annotated[int, Field(ge=1)] | str], Field(min_length=1)] = Field(
        description="frames (or, for a urdf robot, links) whose origins are the AMSI points r_i "
                    "(eq. 6), not the hand")
    specified_points: SpecifiedPoints = Field(
        description="the points s_ij on the links where the potential U is summed (eqs. 9-10)")
    _chain: Any = PrivateAttr(default=None)  # a urdf robot's UrdfChain, set by load_robot

    @model_validator(mode="after")
    def _consistent(self) -> "Robot":
        own = KINDS_FIELDS[self.kind] + (("limits",) if self.kind == "urdf" else ())
        if self.kind == "planar" and (self.links_m is None or self.dh is not None):
            raise FieldProblem("links_m", "a planar robot needs links_m and no dh (allowed: links_m)")
        if self.kind == "dh" and (self.dh is None or self.links_m is not None):
            raise FieldProblem("dh", "a dh robot needs dh and no links_m (allowed: dh)")
        for f in KINDS_FIELDS[self.kind]:
            if getattr(self, f) is None:
                raise FieldProblem(f, f"required field is missing for a {self.kind} robot "
                                   f"(allowed: {', '.join(KINDS_FIELDS[self.kind])})")
        for f in KIND_ONLY:
            if f not in own and getattr(self, f) is not None:
                raise FieldProblem(f, f"does not belong to a {self.kind} robot (allowed: "
                                   f"{', '.join(own)})")
        if self.kind == "urdf":
            return self._urdf_names()
        n_links = len(self.links_m if self.kind == "planar" else self.dh)
        if len(self.joints) != n_links:
            raise FieldProblem(
                "joints", f"{len(self.joints)} joints for {n_links} links (allowed: one joint per link)"
            )
        m = 2 if self.kind == "planar" else 3
        if n_links <= m:
            raise FieldProblem(
                "joints", f"{n_links} joints: not redundant for a {m}D hand position (allowed: at "
                f"least {m + 1} joints for a {self.kind} robot)")
        for i, k in enumerate(self.amsi_points):
            if not isinstance(k, int):
                raise FieldProblem(f"amsi_points.{i}", f"{k!r} is not a frame index (allowed: "
                                   f"1..{n_links - 1}; link names are for urdf robots)")
            if k >= n_links:
                raise FieldProblem(
                    f"amsi_points.{i}", f"frame {k} is the hand or beyond (allowed: 1..{n_links - 1})"
                )
        for i, s in enumerate(self.specified_points.links):
            where = f"specified_points.links.{i}"
            if s.from_frame is None or s.to_frame is None or s.from_link or s.to_link:
                raise FieldProblem(where, "a segment of a planar or dh robot is from_frame, "
                                   "to_frame (allowed: from_frame, to_frame, penetration_only)")
            if not (s.from_frame < s.to_frame <= n_links):
                raise FieldProblem(
                    where,
                    f"segment {s.from_frame}->{s.to_frame} "
                    f"(allowed: 0 <= from_frame < to_frame <= {n_links})",
                )
        return self

    def _urdf_names(self) -> "Robot":
        """A urdf robot names links (whether they are links of the chain is the URDF's to say)."""
        for i, k in enumerate(self.amsi_points):
            if not isinstance(k, str):
                raise FieldProblem(f"amsi_points.{i}", f"{k!r} is a frame index (allowed: link "
                                   f"names of the chain from base_link to tip_link)")
        for i, s in enumerate(self.specified_points.links):
            if s.from_link is None or s.to_link is None or s.from_frame is not None \
                    or s.to_frame is not None:
                raise FieldProblem(f"specified_points.links.{i}", "a segment of a urdf robot is "
                                   "from_link, to_link (allowed: from_link, to_link, penetration_only)")
        return self

    @property
    def n(self) -> int:
        """Number of joints."""
        if self.kind == "urdf":
            return len(self.urdf_chain.joints)
        return len(self.joints)

    @property
    def m(self) -> int:
        """Task dimension: hand position only (2 planar, 3 spatial)."""
        return 2 if self.kind == "planar" else 3

    @property
    def urdf_chain(self):
        """The chain read from the URDF (:class:`amsipd.schema.urdf.UrdfChain`), for a urdf
        robot loaded by :func:`amsipd.schema.loading.load_robot`."""
        chain = self._chain
        if chain is None:
            raise ValueError(f"robot {self.name}: its URDF was not read (load it with "
                             "amsipd.schema.loading.load_robot)")
        return chain

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.urdf_chain.joints] if self.kind == "urdf" else \
            [j.name for j in self.joints]


# --------------------------------------------------------------------------- scene


class Box(Strict):
    min_m: Vec3 = Field(description="the box's lowest corner [x, y, z]")
    max_m: Vec3 = Field(description="its highest corner, above min_m on every axis")

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        if any(lo >= hi for lo, hi in zip(self.min_m, self.max_m)):
            raise ValueError(f"min_m {self.min_m} not below max_m {self.max_m} (allowed: min < max)")
        return self


def polygon_problem(points: list[tuple[float, float]]) -> str | None:
    """Why a closed outline is not a simple polygon (a repeated vertex, zero area, two edges that
    cross or touch away from their shared vertex), or None. O(P^2), P is small."""
    p = [tuple(map(float, v)) for v in points]
    k = len(p)
    for i in range(k):
        if p[i] == p[(i + 1) % k]:
            return f"vertex {i} repeats the next one"
    def orient(a, b, c):
        v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        return (v > 1e-15) - (v < -1e-15)

    def on(a, b, c):  # c on segment a-b, given collinear
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    for i in range(k):
        a, b = p[i], p[(i + 1) % k]
        for j in range(i + 1, k):
            if j == i or (j + 1) % k == i or j == (i + 1) % k:
                continue  # neighbouring edges share a vertex
            c, d = p[j], p[(j + 1) % k]
            o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
            if (o1 != o2 and o3 != o4) or (o1 == 0 and on(a, b, c)) or (o2 == 0 and on(a, b, d)) \
                    or (o3 == 0 and on(c, d, a)) or (o4 == 0 and on(c, d, b)):
                return f"edges {i} and {j} intersect"
    area = sum(p[i][0] * p[(i + 1) % k][1] - p[(i + 1) % k][0] * p[i][1] for i in range(k)) / 2
    if abs(area) < 1e-12:
        return "the polygon has no area"
    return None


class SceneObject(Strict):
    """The workpiece: a 2D polygon (planar scenes) or axis-aligned boxes (spatial scenes)."""

    polygon_m: Annotated[list[Vec2], Field(min_length=3)] | None = Field(
        None, description="a simple polygon [[x, y], ...] (planar scenes); give it or boxes")
    boxes: Annotated[list[Box], Field(min_length=1)] | None = Field(
        None, description="axis-aligned boxes (spatial scenes); give them or polygon_m")

    @model_validator(mode="after")
    def _one_kind(self) -> "SceneObject":
        if (self.polygon_m is None) == (self.boxes is None):
            raise ValueError("give exactly one of polygon_m, boxes (allowed: polygon_m | boxes)")
        if self.polygon_m is not None:
            why = polygon_problem(self.polygon_m)
            if why is not None:
                raise FieldProblem("polygon_m", f"{why} (allowed: a simple polygon: at least 3 "
                                   "distinct vertices, edges meeting only at shared vertices)")
        return self

    @property
    def dim(self) -> int:
        return 2 if self.polygon_m is not None else 3


class Potential(Strict):
    """Potential bands of eqs. 9-10: band u_0 is inside, u_k is (k-1) dh <= d < k dh."""

    dh_m: PositiveFloat = Field(description="the width dh of each band")
    v0: FiniteFloat = Field(description="a(x) inside the object (band u_0)")
    v: Annotated[list[FiniteFloat], Field(min_length=1)] = Field(
        description="v_1..v_nk, a(x) in bands u_1..u_nk: v0 < v1 < ... < vk < 0")

    @field_validator("v")
    @classmethod
    def _increasing_to_zero(cls, v: list[float], info) -> list[float]:
        v0 = info.data.get("v0")
        seq = ([v0] if v0 is not None else []) + list(v)
        if any(a >= b for a, b in zip(seq, seq[1:])) or seq[-1] >= 0:
            raise ValueError(
                f"v0, v = {seq} is not increasing towards 0 (allowed: v0 < v1 < ... < vk < 0)"
            )
        return v


Vec4 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat], Field(strict=False)]
QUAT_UNIT_TOL = 1e-6  # |q| of a unit quaternion within this of 1
TASKS = ("position", "axis", "pose")
# the keys that give a TCP orientation (a path's orientation, or a waypoint's)
ROTATION_KEYS = ("rpy_deg", "quat_xyzw", "angle_deg")


def task_rows(task: str, m: int) -> int:
    """The task's rows for a hand in m = 2 (planar) or 3 (spatial) coordinates: position m, axis
    5 (position and the tool's z axis), pose 6 (planar: 3, the position and the hand's angle)."""
    if task == "position":
        return m
    if task == "axis":
        return 5
    return 6 if m == 3 else 3


def _axis_problem(v) -> str | None:
    if math.hypot(*v) < 1e-9:
        return f"{list(v)} has zero length (allowed: a direction [x, y, z] of non-zero length)"
    return None


def _quat_problem(q) -> str | None:
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUAT_UNIT_TOL:
        return (f"{list(q)} has norm {norm:.9g}, not a rotation (allowed: a unit quaternion "
                f"[x, y, z, w], norm within {QUAT_UNIT_TOL:g} of 1)")
    return None


def _one_rotation(obj, keys) -> str | None:
    """The one rotation key given among ``keys`` of ``obj`` (None: none); FieldProblem for two,
    a quaternion that is not a unit one, or an axis of zero length."""
    given = [k for k in keys if getattr(obj, k) is not None]
    if len(given) > 1:
        raise FieldProblem(given[1], f"both {given[0]} and {given[1]} (allowed: one of "
                           f"{', '.join(keys)})")
    why = None
    if given and given[0] == "quat_xyzw":
        why = _quat_problem(obj.quat_xyzw)
    elif given and given[0] == "axis":
        why = _axis_problem(obj.axis)
    if why:
        raise FieldProblem(given[0], why)
    return given[0] if given else None


class Tool(Strict):
    """The tool centre point (TCP) relative to the robot's tip (the hand frame: frame n, a URDF
    robot's tip_link): the hand point everywhere (path, log, telemetry, safety layer)."""

    xyz_m: Vec3 = Field((0.0, 0.0, 0.0), description="the TCP's position in the tip's frame "
                        "[x, y, z] (planar robots: z = 0)")
    rpy_deg: Vec3 = Field((0.0, 0.0, 0.0), description="the TCP's frame in the tip's: fixed-axis "
                          "roll, pitch, yaw as URDF's rpy, R = Rz(yaw) Ry(pitch) Rx(roll) (planar "
                          "robots: roll = pitch = 0)")


class Orientation(Strict):
    """The TCP's orientation in the base frame, held along the path: one of roll-pitch-yaw, a
    unit quaternion or (planar robots) the hand's angle."""

    rpy_deg: Vec3 | None = Field(None, description="fixed-axis roll, pitch, yaw (URDF's rpy, R = "
                                 "Rz(yaw) Ry(pitch) Rx(roll)) of the TCP's frame (spatial robots)")
    quat_xyzw: Vec4 | None = Field(None, description="the same as a unit quaternion [x, y, z, w] "
                                   "(spatial robots)")
    angle_deg: FiniteFloat | None = Field(None, description="the hand's angle in the plane, from "
                                          "the base's x axis (planar robots)")

    @model_validator(mode="after")
    def _exactly_one(self) -> "Orientation":
        if _one_rotation(self, ROTATION_KEYS) is None:
            raise ValueError(f"no orientation given (allowed: one of {', '.join(ROTATION_KEYS)})")
        return self

    @property
    def key(self) -> str:
        return next(k for k in ROTATION_KEYS if getattr(self, k) is not None)


class Waypoint(Strict):
    """A point of a waypoint path: the TCP's position, optionally its orientation (or tool axis),
    and optionally the time it is reached."""

    position_m: Annotated[list[FiniteFloat], Field(min_length=2, max_length=3)] = Field(
        description="the TCP's position, 2 or 3 coordinates")
    rpy_deg: Vec3 | None = Field(None, description="the TCP's orientation there (as "
                                 "orientation.rpy_deg)")
    quat_xyzw: Vec4 | None = Field(None, description="... or as a unit quaternion [x, y, z, w]")
    angle_deg: FiniteFloat | None = Field(None, description="... or the planar hand's angle")
    axis: Vec3 | None = Field(None, description="... or the tool's z axis there (task axis)")
    t_s: number(ge=0, le=1e6) | None = Field(None, description="path time at this waypoint (give "
                                             "it at every waypoint, or speed_m_s)")

    @model_validator(mode="after")
    def _one(self) -> "Waypoint":
        _one_rotation(self, ROTATION_KEYS + ("axis",))
        return self

    @property
    def orientation_key(self) -> str | None:
        return next((k for k in ROTATION_KEYS + ("axis",) if getattr(self, k) is not None), None)


class PathConfig(Strict):
    """The hand (TCP) path: a polyline at a constant speed, a straight line (eq. 26), or
    waypoints reached at given times or at a constant speed; each optionally with the TCP's
    orientation (held, or interpolated by slerp between waypoints) or tool axis."""

    kind: Literal["polyline", "line", "waypoints"] = Field(
        description="polyline: points_m at speed_m_s; line: start_m + velocity_m_s t for "
                    "duration_s; waypoints: waypoints at their t_s or at speed_m_s")
    points_m: Annotated[list[list[FiniteFloat]], Field(min_length=2)] | None = Field(
        None, description="the polyline's vertices, 2 or 3 coordinates each (kind polyline)")
    speed_m_s: PositiveFloat | None = Field(None, description="the hand's speed along the "
                                            "polyline (kind polyline; kind waypoints without t_s)")
    start_m: list[FiniteFloat] | None = Field(None, description="the line's start (kind line)")
    velocity_m_s: list[FiniteFloat] | None = Field(None, description="the hand's velocity on the "
                                                   "line, as many coordinates (kind line)")
    duration_s: PositiveFloat | None = Field(None, description="how long the line runs "
                                             "(kind line)")
    waypoints: Annotated[list[Waypoint], Field(min_length=2)] | None = Field(
        None, description="the waypoints, in order (kind waypoints): positions interpolated "
        "linearly, orientations by slerp (planar angles linearly)")
    orientation: Orientation | None = Field(None, description="the TCP's orientation, held along "
                                            "the whole path (tasks pose and axis)")
    axis: Vec3 | None = Field(None, description="the tool's z axis in the base frame, held "
                              "along the whole path (task axis)")

    @model_validator(mode="after")
    def _fields_for_kind(self) -> "PathConfig":
        need = {"polyline": ("points_m", "speed_m_s"), "line": ("start_m", "velocity_m_s", "duration_s"),
                "waypoints": ("waypoints",)}
        timed = self.kind == "waypoints" and bool(self.waypoints) and self.waypoints[0].t_s is not None
        own = need[self.kind] + (("speed_m_s",) if self.kind == "waypoints" and not timed else ())
        for k, fields in need.items():
            for f in fields:
                present = getattr(self, f) is not None
                if k == self.kind and not present:
                    raise FieldProblem(f, f"kind {k} needs it (allowed: {', '.join(fields)})")
                if f not in own and present:
                    raise FieldProblem(
                        f, f"does not belong to kind {self.kind}"
                        f"{' with t_s' if timed else ''} (allowed: {', '.join(own)})")
        if self.kind == "polyline":
            dims = {len(p) for p in self.points_m}
            if len(dims) != 1 or dims - {2, 3}:
                raise FieldProblem("points_m", "every point needs the same 2 or 3 coordinates (allowed: 2 or 3)")
            for a, b in zip(self.points_m, self.points_m[1:]):
                if math.dist(a, b) == 0:
                    raise FieldProblem("points_m", f"repeated point {a} (allowed: distinct consecutive points)")
        elif self.kind == "waypoints":
            if not timed and self.speed_m_s is None:
                raise FieldProblem("speed_m_s", "kind waypoints without t_s needs it (allowed: "
                                   "speed_m_s, or t_s at every waypoint)")
            self._check_waypoints(timed)
        elif len(self.start_m) != len(self.velocity_m_s) or len(self.start_m) not in (2, 3):
            raise FieldProblem("velocity_m_s", "start_m and velocity_m_s need the same 2 or 3 coordinates (allowed: 2 or 3)")
        if self.orientation is not None and self.axis is not None:
            raise FieldProblem("axis", "both orientation and axis (allowed: one of orientation, axis)")
        if self.axis is not None and (why := _axis_problem(self.axis)):
            raise FieldProblem("axis", why)
        return self

    def _check_waypoints(self, timed: bool) -> None:
        w = self.waypoints
        dims = {len(p.position_m) for p in w}
        if len(dims) != 1:
            raise FieldProblem("waypoints", "every position_m needs the same 2 or 3 coordinates "
                               "(allowed: 2 or 3)")
        for i, (a, b) in enumerate(zip(w, w[1:])):
            if math.dist(a.position_m, b.position_m) == 0:
                raise FieldProblem(f"waypoints.{i + 1}.position_m", f"repeats waypoint {i}'s "
                                   f"{a.position_m} (allowed: distinct consecutive positions)")
        for i, p in enumerate(w):
            if (p.t_s is not None) != timed:
                raise FieldProblem(f"waypoints.{i}.t_s", "given at some waypoints only (allowed: "
                                   "t_s at every waypoint, or at none and speed_m_s)")
        if timed:
            if w[0].t_s != 0:
                raise FieldProblem("waypoints.0.t_s", f"{w[0].t_s!r}: the path starts at t = 0 "
                                   "(allowed: 0 at the first waypoint)")
            for i, (a, b) in enumerate(zip(w, w[1:])):
                if not b.t_s > a.t_s:
                    raise FieldProblem(f"waypoints.{i + 1}.t_s", f"{b.t_s!r} not after waypoint "
                                       f"{i}'s {a.t_s!r} (allowed: increasing times)")
        keys = [p.orientation_key for p in w]
        for i, k in enumerate(keys):
            if k != keys[0]:
                raise FieldProblem(f"waypoints.{i}", f"orientation {k or 'none'} where waypoint 0 "
                                   f"has {keys[0] or 'none'} (allowed: the same one of "
                                   f"{', '.join(ROTATION_KEYS + ('axis',))} at every waypoint, "
                                   "or none)")
        if keys[0] is not None and (self.orientation is not None or self.axis is not None):
            raise FieldProblem("orientation" if self.orientation is not None else "axis",
                               "given with orientations at the waypoints (allowed: one of path."
                               "orientation, path.axis, an orientation at every waypoint)")

    @property
    def dim(self) -> int:
        if self.kind == "polyline":
            return len(self.points_m[0])
        if self.kind == "waypoints":
            return len(self.waypoints[0].position_m)
        return len(self.start_m)

    @property
    def orientation_key(self) -> str | None:
        """How the path gives the TCP's orientation: rpy_deg, quat_xyzw, angle_deg, axis, or None
        (a position-only path)."""
        if self.orientation is not None:
            return self.orientation.key
        if self.axis is not None:
            return "axis"
        if self.kind == "waypoints":
            return self.waypoints[0].orientation_key
        return None


PLANNER_PEAKS = 3  # individuals that optimizer.planner_immigrant brings in per re-plan


class GAConfig(Strict):
    """The 1-step GA (section 6.2). Defaults chosen by measurement (docs/method.md, "GA parameters")."""

    population: Annotated[int, Field(ge=2, le=100000)] = Field(
        200, description="individuals, kept from frame to frame")
    elite: Annotated[int, Field(ge=1)] = Field(4, description="the best individuals carried over "
                                               "unchanged")
    tournament: Annotated[int, Field(ge=1, le=16)] = Field(
        2, description="individuals drawn per tournament selection")
    crossover_rate: number(ge=0, le=1) = Field(0.7, description="fraction of children made by "
                                               "blend crossover")
    blend_alpha: number(ge=0, le=2) = Field(0.25, description="BLX-alpha: how far beyond its "
                                            "parents a child's gene may fall")
    mutation_rate: number(ge=0, le=1) = Field(0.5, description="probability that a child is "
                                              "mutated")
    mutation_sigma_rad: number(gt=0, le=3.2) = Field(0.02, description="the small mutation's "
                                                     "standard deviation")
    mutation_sigma_large_rad: number(gt=0, le=6.3) = Field(0.5, description="the large "
                                                           "mutation's standard deviation")
    large_mutation_fraction: number(ge=0, le=1) = Field(0.2, description="fraction of mutations "
                                                        "at the large scale")
    random_immigrants: Annotated[int, Field(ge=0)] = Field(
        20, description="random individuals brought in each generation (they keep the GA "
        "from sitting on a peak after the maximum moved)")
    actual_immigrant: bool = Field(True, description="the actual arm's shape joins the "
                                   "population each generation")
    dls_iters: Annotated[int, Field(ge=1, le=100)] = Field(
        4, description="damped-least-squares steps projecting a chain individual onto r_d(t*)")
    selector_min_S: number(ge=0, le=1000) = Field(
        0.0, description="chains: S that the actual arm's way to a peak keeps, checked at "
        "r_d(t) (its freedom to dodge; 0: out of the object and bands only; docs/tune.md)")
    niches: Annotated[int, Field(ge=0, le=64)] = Field(
        0, description="the best individuals of up to this many separate peaks carried over "
        "unchanged, each with one small-step climber (clearing: a second peak stays in the "
        "population for the frame it becomes the best; 0: off; docs/method.md)")
    niche_radius_rad: number(gt=0, le=10) = Field(
        0.5, description="two individuals further apart than this (rad, over the angle genes) "
        "are on separate peaks (a planar arm's elbow branches always are)")
    seed_count: Annotated[int, Field(ge=1, le=100000)] = Field(
        1, description="the best shapes of the start-up exploration at the first preview point "
        "that the first population starts from")
    seed_starts: Annotated[int, Field(ge=1, le=200000)] | None = Field(
        None, description="the size of that start-up exploration: grid points per free joint "
        "(planar arms) or random starts (chains); null: the start shape's quick one (181)")
    planner_immigrant: bool = Field(
        False, description="planar arms: the planner's 3 best peaks at r_d(t*), refined, join "
        "the generation of each re-planning frame (the planner evaluates the whole grid then)")

    @model_validator(mode="after")
    def _fits(self) -> "GAConfig":
        extra = 2 * self.niches + PLANNER_PEAKS * int(self.planner_immigrant)
        if self.elite + self.random_immigrants + extra + 1 > self.population:
            raise FieldProblem("elite", f"elite {self.elite} + random_immigrants "
                               f"{self.random_immigrants} + 2 x niches {self.niches} + "
                               f"{PLANNER_PEAKS} x planner_immigrant {int(self.planner_immigrant)} + 1 exceed "
                               f"population {self.population} (allowed: elite + random_immigrants"
                               f" + 2 x niches + {PLANNER_PEAKS} x planner_immigrant < population)")
        if self.seed_count > self.population:
            raise FieldProblem("seed_count", f"{self.seed_count} exceeds population "
                               f"{self.population} (allowed: 1..population)")
        return self


class ControlConfig(Strict):
    """The preview control law (eqs. 11-12 plus task feedback) and the safety layer (docs/spec.md,
    section 2)."""

    kp_per_s: number(ge=0, le=1000) = Field(30.0, description="K_p: task-space feedback gain "
                                            "on the hand's error")
    kp_rot_per_s: number(ge=0, le=1000) = Field(30.0, description="task-space feedback gain on "
                                                "the TCP's orientation error (axis and pose "
                                                "tasks)")
    kv_per_s: number(ge=0, le=100) = Field(2.0, description="K_v: null-space gain pulling the "
                                           "joints towards the optimizer's q_d(t*) (eq. 12)")
    safety: bool = Field(True, description="the safety layer (false: the paper's law as "
                         "written, which can drag the arm through the object)")
    clearance_m: number(ge=0, le=10) | None = Field(
        None, description="no body point is brought nearer the object by the null-space motion "
        "(null: outside all bands, n_k dh)")
    clearance_margin_m: number(ge=0, le=0.1) = Field(
        0.005, description="kept beyond clearance_m, so that the servo's lag and one control "
        "period cannot carry a body point into the outermost band")
    hand_clearance_m: number(ge=0, le=0.05) = Field(
        0.0, description="the hand link's specified points keep this far from the object as the "
        "controller sees it (0: they only must not enter it; with an object map keep about half "
        "a cell)")
    lookahead_s: number(ge=0, le=0.1) = Field(
        0.01, description="the safety layer judges each command this far ahead at least: one "
        "control period, or this when it is longer (at 500 Hz one period is shorter than the "
        "servo's lag and a machine's stall)")


class Obstacle(Strict):
    """An obstacle of the scene (ground truth, as the workpiece is): a simple polygon that is
    there from path time ``appear_at_s`` on, moving at ``velocity_m_s`` from then (planar
    scenes). What a camera sees of it is the camera's business; the offline figures and the
    daemon's report judge the arm against it."""

    polygon_m: Annotated[list[Vec2], Field(min_length=3)] = Field(
        description="the obstacle's outline, a simple polygon")
    appear_at_s: number(ge=0, le=1e6) = Field(0.0, description="path time from which it is there")
    velocity_m_s: Vec2 = Field((0.0, 0.0), description="its velocity from then on")

    @model_validator(mode="after")
    def _simple(self) -> "Obstacle":
        why = polygon_problem(self.polygon_m)
        if why is not None:
            raise FieldProblem("polygon_m", f"{why} (allowed: a simple polygon)")
        return self


class Scene(Strict):
    name: str = Field(description="the scene's name")
    robot: str = Field(description="a robot name (config/robots/NAME.yaml, beside the scene "
                       "first) or a path")
    object: SceneObject = Field(description="the workpiece")
    potential: Potential = Field(description="the potential bands around it (eqs. 9-10)")
    path: PathConfig = Field(description="the hand (TCP) path r_d(t)")
    tool: Tool | None = Field(None, description="the tool centre point relative to the robot's "
                              "tip (null: the tip itself)")
    task: Literal["position", "axis", "pose"] = Field(
        "position", description="what the arm tracks: position (the TCP's point), axis (and the "
        "tool's z axis: 5 rows, the roll about it free), pose (and its whole orientation: 6 "
        "rows; planar: the point and the hand's angle, 3)")
    preview_s: number(ge=0, le=3600) = Field(description="t* - t: how far ahead the imaginary "
                                             "arm sits on the path")
    optimizer: GAConfig = Field(GAConfig(), description="the 1-step GA")
    control: ControlConfig = Field(ControlConfig(), description="the control law and the "
                                   "safety layer")
    obstacles: list[Obstacle] = Field([], description="obstacles that appear on the way "
                                      "(planar scenes; ground truth)")

    @model_validator(mode="after")
    def _task_has_its_orientation(self) -> "Scene":
        key = self.path.orientation_key
        if self.task == "pose" and key in (None, "axis"):
            raise FieldProblem("path.orientation", f"task pose needs the TCP's whole orientation "
                               f"along the path{', not only an axis' if key else ''} (allowed: "
                               "path.orientation {rpy_deg | quat_xyzw | angle_deg}, or one of "
                               "them at every waypoint)")
        if self.task == "axis" and key is None:
            raise FieldProblem("path.axis", "task axis needs the tool's axis along the path "
                               "(allowed: path.axis [x, y, z], path.orientation, or an axis or "
                               "orientation at every waypoint)")
        if self.task == "position" and key is not None:
            where = "path.axis" if self.path.axis is not None else (
                "path.orientation" if self.path.orientation is not None else "path.waypoints")
            raise FieldProblem(where, f"an orientation ({key}) for task position, which would not "
                               "track it (allowed: task: pose or axis with it, or no orientation)")
        return self

    @property
    def tool_or_default(self) -> Tool:
        """The tool (the tip itself when the scene gives none)."""
        return self.tool if self.tool is not None else Tool()
