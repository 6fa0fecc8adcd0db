"""Configuration: pydantic v2 models of robots and scenes, loaded from YAML.

Unknown keys are rejected everywhere. A problem is reported as one line
``FILE: dotted.path: what is wrong (allowed: ...)`` through :class:`amsipd.errors.ConfigError`.
Units are in the field names (``_m``, ``_deg``, ``_rad_s``, ``_s``).
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import ConfigError, SceneNotFoundError

# strict: YAML's true/on/yes or a quoted "1.0" is not a number (an integer still is)
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Vec2 = tuple[FiniteFloat, FiniteFloat]
Vec3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]


class FieldProblem(ValueError):
    """Raised by a model-level check to blame one field (a dotted path below the model)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


class Strict(BaseModel):
    """Base of every configuration model: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


# --------------------------------------------------------------------------- robot


class Joint(Strict):
    name: str
    position_limits_deg: tuple[FiniteFloat, FiniteFloat]
    velocity_limit_rad_s: PositiveFloat

    @field_validator("position_limits_deg")
    @classmethod
    def _low_le_high(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"low {v[0]} > high {v[1]} (allowed: [low, high] with low <= high)")
        return v


class DHLink(Strict):
    """One row of a standard Denavit-Hartenberg table: T = Rz(theta) Tz(d) Tx(a) Rx(alpha)."""

    alpha_deg: FiniteFloat
    a_m: FiniteFloat
    d_m: FiniteFloat
    theta_offset_deg: FiniteFloat = 0.0


class Segment(Strict):
    """A link carrying specified points s_ij: from the origin of one frame to that of another."""

    from_frame: Annotated[int, Field(ge=0)]
    to_frame: Annotated[int, Field(ge=0)]
    penetration_only: bool = False


class SpecifiedPoints(Strict):
    per_link: Annotated[int, Field(ge=1, le=1000)]
    links: Annotated[list[Segment], Field(min_length=1)]


class Robot(Strict):
    """A serial arm of revolute joints: a planar chain (link lengths) or a DH chain.

    Frame k is the end of link k (planar) or the origin of DH frame k; frame 0 is the base and
    frame n the hand. ``amsi_points`` are frame indices (SPEC section 1).
    """

    name: str
    kind: Literal["planar", "dh"]
    links_m: list[PositiveFloat] | None = None
    dh: list[DHLink] | None = None
    joints: Annotated[list[Joint], Field(min_length=2)]
    amsi_points: Annotated[list[Annotated[int, Field(ge=1)]], Field(min_length=1)]
    specified_points: SpecifiedPoints

    @model_validator(mode="after")
    def _consistent(self) -> "Robot":
        if self.kind == "planar":
            if self.links_m is None or self.dh is not None:
                raise FieldProblem("links_m", "a planar robot needs links_m and no dh (allowed: links_m)")
            n_links = len(self.links_m)
        else:
            if self.dh is None or self.links_m is not None:
                raise FieldProblem("dh", "a dh robot needs dh and no links_m (allowed: dh)")
            n_links = len(self.dh)
        if len(self.joints) != n_links:
            raise FieldProblem(
                "joints", f"{len(self.joints)} joints for {n_links} links (allowed: one joint per link)"
            )
        for i, k in enumerate(self.amsi_points):
            if k >= n_links:
                raise FieldProblem(
                    f"amsi_points.{i}", f"frame {k} is the hand or beyond (allowed: 1..{n_links - 1})"
                )
        for i, s in enumerate(self.specified_points.links):
            if not (s.from_frame < s.to_frame <= n_links):
                raise FieldProblem(
                    f"specified_points.links.{i}",
                    f"segment {s.from_frame}->{s.to_frame} "
                    f"(allowed: 0 <= from_frame < to_frame <= {n_links})",
                )
        return self

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @property
    def m(self) -> int:
        """Task dimension: hand position only (2 planar, 3 spatial)."""
        return 2 if self.kind == "planar" else 3


# --------------------------------------------------------------------------- scene


class Box(Strict):
    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        if any(lo >= hi for lo, hi in zip(self.min_m, self.max_m)):
            raise ValueError(f"min_m {self.min_m} not below max_m {self.max_m} (allowed: min < max)")
        return self


class SceneObject(Strict):
    """The workpiece: a 2D polygon (planar scenes) or axis-aligned boxes (spatial scenes)."""

    polygon_m: Annotated[list[Vec2], Field(min_length=3)] | None = None
    boxes: Annotated[list[Box], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> "SceneObject":
        if (self.polygon_m is None) == (self.boxes is None):
            raise ValueError("give exactly one of polygon_m, boxes (allowed: polygon_m | boxes)")
        return self

    @property
    def dim(self) -> int:
        return 2 if self.polygon_m is not None else 3


class Potential(Strict):
    """Potential bands of eqs. 9-10: band u_0 is inside, u_k is (k-1) dh <= d < k dh."""

    dh_m: PositiveFloat
    v0: FiniteFloat
    v: Annotated[list[FiniteFloat], Field(min_length=1)]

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


class PathConfig(Strict):
    """The hand path: a polyline at a constant speed, or a straight line (eq. 26)."""

    kind: Literal["polyline", "line"]
    points_m: Annotated[list[list[FiniteFloat]], Field(min_length=2)] | None = None
    speed_m_s: PositiveFloat | None = None
    start_m: list[FiniteFloat] | None = None
    velocity_m_s: list[FiniteFloat] | None = None
    duration_s: PositiveFloat | None = None

    @model_validator(mode="after")
    def _fields_for_kind(self) -> "PathConfig":
        need = {"polyline": ("points_m", "speed_m_s"), "line": ("start_m", "velocity_m_s", "duration_s")}
        for k, fields in need.items():
            for f in fields:
                present = getattr(self, f) is not None
                if k == self.kind and not present:
                    raise FieldProblem(f, f"kind {k} needs it (allowed: {', '.join(fields)})")
                if k != self.kind and present:
                    raise FieldProblem(
                        f, f"does not belong to kind {self.kind} (allowed: {', '.join(need[self.kind])})"
                    )
        if self.kind == "polyline":
            dims = {len(p) for p in self.points_m}
            if len(dims) != 1 or dims - {2, 3}:
                raise FieldProblem("points_m", "every point needs the same 2 or 3 coordinates (allowed: 2 or 3)")
            for a, b in zip(self.points_m, self.points_m[1:]):
                if math.dist(a, b) == 0:
                    raise FieldProblem("points_m", f"repeated point {a} (allowed: distinct consecutive points)")
        elif len(self.start_m) != len(self.velocity_m_s) or len(self.start_m) not in (2, 3):
            raise FieldProblem("velocity_m_s", "start_m and velocity_m_s need the same 2 or 3 coordinates (allowed: 2 or 3)")
        return self

    @property
    def dim(self) -> int:
        return len(self.points_m[0]) if self.kind == "polyline" else len(self.start_m)


class GAConfig(Strict):
    """The 1-step GA (section 6.2). Defaults chosen by measurement (README, "GA parameters")."""

    population: Annotated[int, Field(ge=2, le=100000)] = 200
    elite: Annotated[int, Field(ge=1)] = 4
    tournament: Annotated[int, Field(ge=1, le=16)] = 2
    crossover_rate: Annotated[float, Field(ge=0, le=1)] = 0.7
    blend_alpha: Annotated[float, Field(ge=0, le=2)] = 0.25
    mutation_rate: Annotated[float, Field(ge=0, le=1)] = 0.5
    mutation_sigma_rad: Annotated[float, Field(gt=0, le=3.2)] = 0.02
    mutation_sigma_large_rad: Annotated[float, Field(gt=0, le=6.3)] = 0.5
    large_mutation_fraction: Annotated[float, Field(ge=0, le=1)] = 0.2
    random_immigrants: Annotated[int, Field(ge=0)] = 20
    actual_immigrant: bool = True
    dls_iters: Annotated[int, Field(ge=1, le=100)] = 4

    @model_validator(mode="after")
    def _fits(self) -> "GAConfig":
        if self.elite + self.random_immigrants + 1 > self.population:
            raise FieldProblem("elite", f"elite {self.elite} + random_immigrants "
                               f"{self.random_immigrants} + 1 exceed population {self.population} "
                               f"(allowed: elite + random_immigrants < population)")
        return self


class ControlConfig(Strict):
    """The preview control law (eqs. 11-12 plus task feedback) and the safety layer (SPEC s. 2)."""

    kp_per_s: Annotated[float, Field(ge=0, le=1000)] = 30.0
    kv_per_s: Annotated[float, Field(ge=0, le=100)] = 2.0
    safety: bool = True
    clearance_m: Annotated[float, Field(ge=0)] | None = None  # default: the band width dh


class Scene(Strict):
    name: str
    robot: str
    object: SceneObject
    potential: Potential
    path: PathConfig
    preview_s: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    optimizer: GAConfig = GAConfig()
    control: ControlConfig = ControlConfig()


# --------------------------------------------------------------------------- loading


def config_roots() -> tuple[Path, ...]:
    """Where names are looked up: ./config of the current directory, then the install's tree."""
    return (Path.cwd() / "config", Path(__file__).resolve().parent.parent / "config")


@dataclass(frozen=True)
class LoadedScene:
    """A validated scene with its validated robot and the files they came from."""

    scene: Scene
    robot: Robot
    scene_file: Path
    robot_file: Path


def resolve(name: str, what: str) -> Path:
    """A scene/robot NAME resolves to ``config/<what>s/NAME.yaml`` (cwd first, then the
    install's tree), or is a path."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if p.is_file():
            return p
        raise SceneNotFoundError(what, name, [str(p)])
    tried = [root / f"{what}s" / f"{name}.yaml" for root in config_roots()]
    for t in tried:
        if t.is_file():
            return t
    raise SceneNotFoundError(what, name, [str(t) for t in dict.fromkeys(tried)])


def read_yaml(path: Path) -> dict:
    """Read a YAML mapping, or raise ConfigError naming the file and the position."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError([f"{path}: <file>: cannot read: {e.strerror} (allowed: a readable YAML file)"])
    except UnicodeDecodeError as e:
        raise ConfigError([f"{path}: <file>: not UTF-8 text at byte {e.start} (allowed: a UTF-8 YAML file)"])
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        where = ""
        mark = getattr(e, "problem_mark", None)
        if mark is not None:
            where = f" at line {mark.line + 1} column {mark.column + 1}"
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError([f"{path}: <document>: bad YAML{where}: {problem} (allowed: valid YAML)"])
    if not isinstance(data, dict):
        raise ConfigError(
            [f"{path}: <document>: top level is {type(data).__name__} (allowed: a mapping of fields)"]
        )
    return data


def validate(model: type[BaseModel], data: Any, path: Path | str) -> Any:
    """Validate ``data`` against ``model``; on failure raise ConfigError with one line per problem."""
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise ConfigError([format_error(path, model, err) for err in e.errors()]) from None


def load_robot(path: Path | str) -> Robot:
    path = Path(path)
    return validate(Robot, read_yaml(path), path)


def load_scene(name: str) -> LoadedScene:
    """Load a scene by name or path, with its robot, and check that the two fit together."""
    scene_file = resolve(name, "scene")
    scene = validate(Scene, read_yaml(scene_file), scene_file)
    robot_ref = Path(scene.robot)
    if robot_ref.suffix in (".yaml", ".yml"):
        robot_file = robot_ref if robot_ref.is_absolute() else scene_file.parent / robot_ref
    else:
        robot_file = scene_file.parent.parent / "robots" / f"{scene.robot}.yaml"
    if not robot_file.is_file():
        raise ConfigError(
            [f"{scene_file}: robot: no robot file {robot_file} (allowed: a robot name from "
             f"{scene_file.parent.parent / 'robots'} or a path relative to the scene)"]
        )
    robot = load_robot(robot_file)
    problems = []
    if scene.object.dim != robot.m:
        problems.append(
            f"{scene_file}: object: a {scene.object.dim}D object for the {robot.m}D robot "
            f"{robot.name} (allowed: polygon_m for planar robots, boxes for dh robots)"
        )
    if scene.path.dim != robot.m:
        problems.append(
            f"{scene_file}: path: {scene.path.dim}D points for the {robot.m}D robot {robot.name} "
            f"(allowed: {robot.m} coordinates)"
        )
    if problems:
        raise ConfigError(problems)
    return LoadedScene(scene, robot, scene_file, robot_file)


SCENE_KEYS = {"robot", "object", "potential", "path", "preview_s"}
ROBOT_KEYS = {"kind", "joints", "links_m", "dh", "amsi_points", "specified_points"}


def check_file(path: Path | str) -> list[str]:
    """Problems of one configuration file (robot or scene, told apart by their keys); [] if valid."""
    path = Path(path)
    try:
        data = read_yaml(path)
        if "driver" in data:
            from .daemon_config import DaemonConfig

            cfg = validate(DaemonConfig, data, path)
            load_scene(cfg.scene)
        elif SCENE_KEYS & data.keys():
            load_scene(str(path))
        elif ROBOT_KEYS & data.keys():
            validate(Robot, data, path)
        else:
            return [
                f"{path}: <document>: not a robot, scene or daemon file (allowed: a robot with "
                f"kind and joints, a scene with robot, object, potential, path, preview_s, a "
                f"daemon configuration with robot_id, scene, driver)"
            ]
    except ConfigError as e:
        return e.problems
    return []


# --------------------------------------------------------------------------- error lines


def _unwrap(tp: Any) -> Any:
    """Strip Annotated and Optional from a type annotation."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _type_at(model: type[BaseModel], loc: tuple) -> Any:
    """The annotation at a location path inside ``model`` (None where it cannot be told)."""
    tp: Any = model
    for key in loc:
        tp = _unwrap(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel) and isinstance(key, str):
            field = tp.model_fields.get(key)
            if field is None:
                return None
            tp = field.annotation
        elif isinstance(key, int) and typing.get_origin(tp) in (list, tuple):
            args = typing.get_args(tp)
            tp = args[0] if typing.get_origin(tp) is list else args[min(key, len(args) - 1)]
        else:
            return None
    return _unwrap(tp)


def _describe(tp: Any) -> str:
    """A short human description of what a field accepts."""
    if tp is None:
        return "see the shipped examples in config/"
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "a mapping with " + ", ".join(tp.model_fields)
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(str(a) for a in typing.get_args(tp))
    if origin is list:
        return f"a list, each {_describe(_unwrap(typing.get_args(tp)[0]))}"
    if origin is tuple:
        return f"a list of {len(typing.get_args(tp))} numbers"
    return {float: "a number", int: "an integer", str: "a string", bool: "true | false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


_BOUNDS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}


def format_error(path: Path | str, model: type[BaseModel], err: dict) -> str:
    """One pydantic error as ``FILE: dotted.path: what is wrong (allowed: ...)``."""
    loc = tuple(err["loc"])
    dotted = ".".join(str(k) for k in loc) or "<document>"
    typ, ctx, got = err["type"], err.get("ctx", {}), err.get("input")
    if typ == "extra_forbidden":
        parent = _type_at(model, loc[:-1])
        allowed = ", ".join(parent.model_fields) if isinstance(parent, type) and issubclass(parent, BaseModel) else "?"
        return f"{path}: {dotted}: unknown field (allowed: {allowed})"
    if typ == "missing":
        return f"{path}: {dotted}: required field is missing (allowed: {_describe(_type_at(model, loc))})"
    if typ in _BOUNDS:
        bound = next(iter(ctx.values()))
        return f"{path}: {dotted}: {got!r} is out of range (allowed: {_BOUNDS[typ]} {bound})"
    if typ in ("too_short", "too_long"):
        lo = ctx.get("min_length")
        hi = ctx.get("max_length")
        rng = f"at least {lo}" if typ == "too_short" else f"at most {hi}"
        return f"{path}: {dotted}: {ctx.get('actual_length')} items (allowed: {rng} items)"
    if typ == "literal_error":
        return f"{path}: {dotted}: {got!r} is not a choice (allowed: {ctx.get('expected')})"
    if typ == "value_error":
        exc = ctx.get("error")
        if isinstance(exc, FieldProblem):
            dotted = ".".join([*(str(k) for k in loc), exc.field])
        return f"{path}: {dotted}: {exc if exc is not None else err['msg']}"
    if typ == "finite_number":
        return f"{path}: {dotted}: {got!r} is not finite (allowed: a finite number)"
    return f"{path}: {dotted}: wrong value {got!r} (allowed: {_describe(_type_at(model, loc))})"
