"""The configuration models of robots and scenes (pydantic v2).

Unknown keys are rejected everywhere; values are immutable. Units are in the field names
(``_m``, ``_deg``, ``_rad_s``, ``_s``). Reading files and reporting problems is
:mod:`amsipd.schema.loading`; the scene's path and the tool's pose along it are
:mod:`amsipd.schema.paths` (re-exported here), the building blocks :mod:`amsipd.schema.fields`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, PrivateAttr, field_validator, model_validator

from .fields import FieldProblem, FiniteFloat, PositiveFloat, Strict, Vec2, Vec3, number  # noqa: F401
from .paths import (  # noqa: F401  the path's models, re-exported: a scene file's part
    QUAT_UNIT_TOL, ROTATION_KEYS, TASKS, Orientation, PathConfig, Tool, Waypoint, task_rows)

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
