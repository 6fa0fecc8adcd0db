"""Reading configuration: YAML files to validated models, scene and robot names to files, and
pydantic's errors to one line each, ``FILE: dotted.path: what is wrong (allowed: ...)``."""

from __future__ import annotations

import os
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ValidationError

from ..errors import ConfigError, SceneNotFoundError
from .robot_scene import FieldProblem, Robot, Scene, task_rows

def config_roots() -> tuple[Path, ...]:
    """Where names are looked up: ./config of the current directory, then the install's tree."""
    return (Path.cwd() / "config", Path(__file__).resolve().parents[2] / "config")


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


# Limits checked before and while YAML is parsed: a configuration is a few kB with no aliases,
# so these refuse a huge file or an alias bomb in milliseconds instead of minutes and gigabytes.
MAX_YAML_BYTES = 1 << 20
MAX_YAML_ALIASES = 100
MAX_YAML_NODES = 100_000


class _YamlTooBig(Exception):
    pass


class LimitedLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses more than MAX_YAML_ALIASES aliases or MAX_YAML_NODES nodes."""

    def __init__(self, stream):
        super().__init__(stream)
        self._aliases = 0
        self._nodes = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_YAML_ALIASES:
                raise _YamlTooBig(f"more than {MAX_YAML_ALIASES} YAML aliases (allowed: at most "
                                  f"{MAX_YAML_ALIASES}; a configuration needs none)")
        else:
            self._nodes += 1
            if self._nodes > MAX_YAML_NODES:
                raise _YamlTooBig(f"more than {MAX_YAML_NODES} YAML nodes (allowed: at most "
                                  f"{MAX_YAML_NODES})")
        return super().compose_node(parent, index)


def parse_yaml(text: str, where: str) -> Any:
    """YAML text to data under the limits; ConfigError naming ``where`` and the position."""
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError([f"{where}: <document>: {len(text)} bytes (allowed: at most "
                           f"{MAX_YAML_BYTES} bytes)"])
    try:
        return yaml.load(text, Loader=LimitedLoader)  # noqa: S506 - a SafeLoader with limits
    except _YamlTooBig as e:
        raise ConfigError([f"{where}: <document>: {e}"]) from None
    except yaml.YAMLError as e:
        at = ""
        mark = getattr(e, "problem_mark", None)
        if mark is not None:
            at = f" at line {mark.line + 1} column {mark.column + 1}"
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError([f"{where}: <document>: bad YAML{at}: {problem} (allowed: valid YAML)"]) from None


def read_yaml(path: Path) -> dict:
    """Read a YAML mapping, or raise ConfigError naming the file and the position. The size is
    checked before anything is read into memory."""
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > MAX_YAML_BYTES:
                raise ConfigError([f"{path}: <file>: {size} bytes (allowed: at most "
                                   f"{MAX_YAML_BYTES} bytes)"])
            raw = fh.read(MAX_YAML_BYTES + 1)
    except OSError as e:
        raise ConfigError([f"{path}: <file>: cannot read: {e.strerror} (allowed: a readable YAML file)"])
    if len(raw) > MAX_YAML_BYTES:  # grew while read, or not a regular file
        raise ConfigError([f"{path}: <file>: more than {MAX_YAML_BYTES} bytes (allowed: at most "
                           f"{MAX_YAML_BYTES} bytes)"])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError([f"{path}: <file>: not UTF-8 text at byte {e.start} (allowed: a UTF-8 YAML file)"])
    data = parse_yaml(text, str(path))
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
    """A validated robot file; a urdf robot with its chain read from the URDF and its named
    points checked against it (:mod:`amsipd.schema.urdf`)."""
    path = Path(path)
    robot = validate(Robot, read_yaml(path), path)
    if robot.kind == "urdf":
        from .urdf import load_chain

        chain = load_chain(path, robot.urdf, robot.base_link, robot.tip_link, robot.limits)
        for i, name in enumerate(robot.amsi_points):
            if chain.frame_of(name, f"amsi_points.{i}", path) == chain.n:
                raise ConfigError([f"{path}: amsi_points.{i}: {name!r} is the hand (tip_link) "
                                   f"(allowed: a link of the chain before it)"])
        for i, s in enumerate(robot.specified_points.links):
            a = chain.frame_of(s.from_link, f"specified_points.links.{i}.from_link", path)
            b = chain.frame_of(s.to_link, f"specified_points.links.{i}.to_link", path)
            if not a < b:
                raise ConfigError([f"{path}: specified_points.links.{i}: {s.from_link} -> "
                                   f"{s.to_link} does not run towards the tip (allowed: from_link "
                                   f"nearer base_link than to_link)"])
        robot._chain = chain
    return robot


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
    problems += task_problems(scene, robot, scene_file)
    if problems:
        raise ConfigError(problems)
    return LoadedScene(scene, robot, scene_file, robot_file)


def task_problems(scene: Scene, robot: Robot, where: Path | str) -> list[str]:
    """The scene's task, tool and orientations against its robot: one line each. A task needs
    fewer rows than the robot has joints (redundancy left for the index); a planar robot's
    orientation is its hand's angle and its tool lies in the plane; a spatial one's is rpy_deg
    or quat_xyzw."""
    planar = robot.kind == "planar"
    out = []
    rows = task_rows(scene.task, robot.m)
    if scene.task == "axis" and planar:
        out.append(f"{where}: task: axis is for spatial robots, {robot.name} is planar (allowed: "
                   "position | pose)")
    elif rows >= robot.n:
        ok = [t for t in ("position", "axis", "pose") if task_rows(t, robot.m) < robot.n
              and not (planar and t == "axis")]
        out.append(f"{where}: task: {scene.task} has m = {rows} task rows for the n = {robot.n} "
                   f"joints of {robot.name}, no redundancy left (allowed: m < n: "
                   f"{' | '.join(ok) or 'none'})")
    key = scene.path.orientation_key
    if key is not None and key != "axis":
        want = ("angle_deg",) if planar else ("rpy_deg", "quat_xyzw")
        if key not in want:
            at = "path.orientation" if scene.path.orientation is not None else "path.waypoints"
            out.append(f"{where}: {at}: {key} for the {'planar' if planar else 'spatial'} robot "
                       f"{robot.name} (allowed: {' | '.join(want)})")
    if planar and key == "axis":
        out.append(f"{where}: path.axis: a tool axis for the planar robot {robot.name} (allowed: "
                   "orientation.angle_deg with task pose)")
    if planar and scene.tool is not None:
        t = scene.tool
        if t.xyz_m[2] != 0 or t.rpy_deg[0] != 0 or t.rpy_deg[1] != 0:
            out.append(f"{where}: tool: {list(t.xyz_m)}, rpy {list(t.rpy_deg)} leaves the plane "
                       f"of the planar robot {robot.name} (allowed: xyz_m z = 0, rpy_deg roll = "
                       "pitch = 0)")
    return out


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
