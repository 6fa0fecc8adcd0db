"""The hand path of a scene and the tool's pose along it (pydantic v2): the tool frame, the task
kinds, a path's orientation or tool axis, waypoints, and the path itself. Part of the scene file
(:mod:`amsipd.schema.robot_scene`); unknown keys are errors, units in the field names.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from .fields import FieldProblem, FiniteFloat, PositiveFloat, Strict, Vec3, number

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
