"""A urdf robot's chain: the serial chain of a URDF between ``base_link`` and ``tip_link``, read
with yourdfpy (docs/robots.md).

What comes out (:class:`UrdfChain`) is plain numbers: for each moving joint its origin from the
previous moving joint's child link (fixed joints folded in), its axis and its limits (the URDF's,
or the robot YAML's ``limits``), the tip's origin from the last moving joint's child link, and
which links of the chain sit at a joint's position (the points an ``amsi_points`` or
``specified_points`` entry may name). :mod:`amsipd.core.chain` turns it into kernel arrays.

Every problem is one line naming the file, the element and the allowed values; a lab meets
these: no chain between base and tip, a missing link, a floating, planar, prismatic or mimic
joint in the chain, a joint without limits, a named point that is not a link of the chain, and
too few joints for the 3D hand (n <= m).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError

MOVING = ("revolute", "continuous")
SAME_POINT_M = 1e-12  # two link origins closer than this are one point of the chain


@dataclass(frozen=True, eq=False)
class UrdfJoint:
    name: str
    kind: str  # revolute | continuous
    origin: np.ndarray  # (4, 4) from the previous moving joint's child link (or base_link)
    axis: np.ndarray  # (3,) unit, in the joint's frame
    lower_rad: float
    upper_rad: float
    velocity_rad_s: float
    child: str


@dataclass(frozen=True, eq=False)
class UrdfChain:
    """The chain base_link -> tip_link of one URDF. Frame k (k < n) is the position of moving
    joint k+1 (the origin of its child link), frame n the tip link's origin (the hand)."""

    file: Path
    base_link: str
    tip_link: str
    links: tuple[str, ...]  # the chain's links, base first
    joints: tuple[UrdfJoint, ...]  # the moving joints, base first
    tip: np.ndarray  # (4, 4) tip link from the last moving joint's child link
    link_frames: dict  # link name -> frame index, for links at a frame's point

    @property
    def n(self) -> int:
        return len(self.joints)

    def frame_of(self, link: str, where: str, yaml_file: Path) -> int:
        """The frame index of a named link, or ConfigError naming ``where`` in the YAML."""
        if link in self.link_frames:
            return self.link_frames[link]
        if link in self.links:
            why = "is a link of the chain, but its origin is at no joint's position nor the tip"
        else:
            why = f"is not a link of the chain {self.base_link} -> {self.tip_link} in {self.file.name}"
        raise ConfigError([f"{yaml_file}: {where}: {link!r} {why} (allowed: "
                           f"{', '.join(self.link_frames)})"])


def read_urdf(path: Path):
    """The URDF's robot (a ``yourdfpy.Robot``), or ConfigError naming the file."""
    if not path.is_file():
        raise ConfigError([f"{path}: <file>: no such URDF file (allowed: a URDF file; urdf is "
                           "relative to the robot's YAML file)"])
    import yourdfpy  # here: it imports trimesh (about 2 s), which planar and dh robots never need
    from lxml import etree

    try:  # strictly first: yourdfpy would recover a broken file silently
        etree.parse(str(path), etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as e:
        raise ConfigError([f"{path}: <document>: not well-formed XML at line {e.lineno}: "
                           f"{e.msg} (allowed: a URDF robot description)"]) from None
    except OSError as e:
        raise ConfigError([f"{path}: <file>: cannot read: {e} (allowed: a readable URDF file)"]) from None

    logging.getLogger("yourdfpy").setLevel(logging.CRITICAL)  # its own lines would repeat ours
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as e:  # noqa: BLE001 - lxml's, yourdfpy's and ValueError alike
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError([f"{path}: <document>: not a readable URDF: {why} (allowed: a URDF "
                           "robot description)"]) from None
    if urdf.robot is None or not urdf.robot.links:
        raise ConfigError([f"{path}: <document>: no <link> in it (allowed: a URDF robot "
                           "description)"])
    return urdf.robot


def load_chain(yaml_file: Path, urdf_rel: str, base_link: str, tip_link: str,
               overrides: dict | None) -> UrdfChain:
    """Read the chain base_link -> tip_link of the URDF ``urdf_rel`` (relative to ``yaml_file``)."""
    path = (yaml_file.parent / urdf_rel) if not Path(urdf_rel).is_absolute() else Path(urdf_rel)
    robot = read_urdf(path)
    link_names = [lk.name for lk in robot.links]
    for field, name in (("base_link", base_link), ("tip_link", tip_link)):
        if name not in link_names:
            raise ConfigError([f"{yaml_file}: {field}: {name!r} is not a link of {path.name} "
                               f"(allowed: {', '.join(link_names)})"])
    parent_joint = {}
    for j in robot.joints:
        if j.child in parent_joint:
            raise ConfigError([f"{path}: joint {j.name}: link {j.child} has two parent joints "
                               f"({parent_joint[j.child].name}, {j.name}) (allowed: a tree)"])
        parent_joint[j.child] = j
    chain = []  # joints from base to tip
    link = tip_link
    seen = {link}
    while link != base_link:
        j = parent_joint.get(link)
        if j is None:
            below = _below(robot, base_link)
            raise ConfigError([f"{yaml_file}: tip_link: no chain of joints from base_link "
                               f"{base_link!r} to tip_link {tip_link!r} in {path.name} (allowed: "
                               f"a link below base_link: {', '.join(below) or 'none'})"])
        chain.append(j)
        link = j.parent
        if link in seen:
            raise ConfigError([f"{path}: joint {j.name}: the joints form a loop (allowed: a tree)"])
        seen.add(link)
    chain.reverse()

    overrides = dict(overrides or {})
    names_in_chain = [j.name for j in chain if j.type in MOVING]
    for name in overrides:
        if name not in names_in_chain:
            raise ConfigError([f"{yaml_file}: limits.{name}: not a moving joint of the chain "
                               f"(allowed: {', '.join(names_in_chain)})"])

    joints: list[UrdfJoint] = []
    acc = np.eye(4)  # from the last moving joint's child link (or base_link)
    at_origin = [base_link]  # links at the origin of the current moving child link (or base)
    at_origin_offsets = {base_link: np.zeros(3)}
    link_frames: dict[str, int] = {}
    links = [base_link]
    for j in chain:
        origin = np.eye(4) if j.origin is None else np.asarray(j.origin, float)
        if j.mimic is not None:
            raise ConfigError([f"{path}: joint {j.name}: a mimic joint in the chain "
                               f"{base_link} -> {tip_link} (allowed: independent revolute, "
                               "continuous or fixed joints)"])
        if j.type == "fixed":
            acc = acc @ origin
            links.append(j.child)
            at_origin_offsets[j.child] = acc[:3, 3].copy()
            continue
        if j.type not in MOVING:
            raise ConfigError([f"{path}: joint {j.name}: type {j.type} in the chain {base_link} -> "
                               f"{tip_link} (allowed: revolute, continuous, fixed)"])
        acc = acc @ origin
        k = len(joints)
        _place(at_origin_offsets, acc[:3, 3], k, link_frames)
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), float)
        norm = float(np.linalg.norm(axis))
        if not norm > 0 or not np.all(np.isfinite(axis)):
            raise ConfigError([f"{path}: joint {j.name}: axis {axis.tolist()} (allowed: a "
                               "non-zero axis xyz)"])
        lower, upper, vel = _limits(j, path, yaml_file, overrides.get(j.name))
        joints.append(UrdfJoint(j.name, j.type, acc.copy(), axis / norm, lower, upper, vel, j.child))
        acc = np.eye(4)
        links.append(j.child)
        at_origin_offsets = {j.child: np.zeros(3)}
    if not joints:
        raise ConfigError([f"{yaml_file}: tip_link: no moving joint between {base_link} and "
                           f"{tip_link} (allowed: a chain of revolute or continuous joints)"])
    n = len(joints)
    _place(at_origin_offsets, acc[:3, 3], n, link_frames, tip=tip_link)
    if n <= 3:
        raise ConfigError([f"{yaml_file}: tip_link: {n} moving joints from {base_link} to "
                           f"{tip_link}: not redundant for a 3D hand position (allowed: at least "
                           "4 joints)"])
    return UrdfChain(path, base_link, tip_link, tuple(links), tuple(joints), acc.copy(),
                     link_frames)


def _place(offsets: dict, next_point, k: int, link_frames: dict, tip: str | None = None) -> None:
    """Links whose origins are at the previous frame's point (k - 1: the last moving joint's
    child link, whose origin that is, and links fixed to it there) or at frame k's point."""
    for name, c in offsets.items():
        if name == tip:
            link_frames[name] = k
        elif k >= 1 and float(np.linalg.norm(c)) < SAME_POINT_M:
            link_frames.setdefault(name, k - 1)
        elif float(np.linalg.norm(c - next_point)) < SAME_POINT_M:
            link_frames.setdefault(name, k)


def _limits(j, path: Path, yaml_file: Path, override) -> tuple[float, float, float]:
    """(lower, upper, velocity) of a moving joint: the YAML's override, else the URDF's."""
    lim = j.limit
    lower = upper = vel = None
    if j.type == "continuous":
        lower, upper = -math.pi, math.pi
    elif lim is not None:
        lower, upper = lim.lower, lim.upper
    if lim is not None:
        vel = lim.velocity
    if override is not None:
        if override.position_limits_deg is not None:
            lower, upper = (math.radians(v) for v in override.position_limits_deg)
        if override.velocity_limit_rad_s is not None:
            vel = override.velocity_limit_rad_s
    missing = [w for w, v in (("lower", lower), ("upper", upper), ("velocity", vel)) if v is None]
    if missing:
        raise ConfigError([f"{path}: joint {j.name}: no {', '.join(missing)} limit (allowed: "
                           f"<limit lower=\"..\" upper=\"..\" velocity=\"..\"/> in the URDF, or "
                           f"limits.{j.name} in {yaml_file.name})"])
    if not (math.isfinite(lower) and math.isfinite(upper) and lower <= upper):
        raise ConfigError([f"{path}: joint {j.name}: limits lower {lower} upper {upper} "
                           "(allowed: finite, lower <= upper)"])
    if not (math.isfinite(vel) and vel > 0):
        raise ConfigError([f"{path}: joint {j.name}: velocity limit {vel} (allowed: > 0 rad/s)"])
    return float(lower), float(upper), float(vel)


def _below(robot, base_link: str) -> list[str]:
    """The links below ``base_link`` in the URDF's tree."""
    children: dict[str, list[str]] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    out, todo = [], list(children.get(base_link, ()))
    while todo:
        c = todo.pop(0)
        out.append(c)
        todo.extend(children.get(c, ()))
    return out
