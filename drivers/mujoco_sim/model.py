"""The MuJoCo model of an arm and its scene, built from amsipd's own description of both.

- **The arm.** A URDF arm is loaded from its file by MuJoCo's own URDF reader (so that MuJoCo,
  not amsipd, reads the joints' origins and axes: the hand's position from MuJoCo checks our
  reading of the file); a DH or planar arm gets its bodies generated from the DH rows (a
  planar chain: alpha = d = 0). Either way every link gets a capsule of ``radius_m`` from its
  joint to the next joint (a sphere where two joints coincide), since the shipped URDFs are
  kinematic (no collision geometry), and its mass from the capsule (``density_kg_m3``); each
  joint the reflected inertia of a geared motor (``armature_kg_m2``). The
  hand link's capsule stops ``tool_length_m`` short of the hand point: the tool, which touches
  the workpiece by design (docs/spec.md section 1: only penetration counts on the hand link).
- **The scene.** The workpiece's boxes become box geoms; its polygon (a planar scene) is cut
  into convex pieces (ear clipping, then Hertel-Mehlhorn merging) extruded along z, as
  mesh geoms (MuJoCo collides convex shapes); each timed obstacle is a mocap body of such
  pieces, parked far away until it appears.
- **Contacts** are possible between an arm geom and a scene geom only (contype/conaffinity
  bits): never between two links, nor with the base (the geoms fixed to the world).
- **Servos.** A joint-velocity servo on every joint (:class:`Servo`): each step the joint
  torques ``M(q) (qdot_cmd - qdot) / tau``, with MuJoCo's inertia matrix at the arm's shape, so
  that every joint follows its command as a first-order lag of ``servo_time_constant_s``,
  uncoupled from the others whatever the shape; every moving body has gravity compensation
  (``gravcomp``), so the command is what the joint does. (Velocity actuators of fixed gains
  were tried first: the planar arm's coupled inertia made their slowest mode six times slower
  than their nominal lag.) Joints are limited to the arm's position limits (continuous joints:
  unlimited). Implicit-fast integration at ``physics_rate_hz``.

Planar arms move in the x-y plane with gravity along -y (the paper's workpiece is overhead);
spatial arms with gravity along -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from amsipd.core import angles

ARM_BITS, SCENE_BITS = 2, 1  # contype = ARM_BITS, conaffinity = SCENE_BITS on the arm; reversed on the scene
PARK_M = np.array([0.0, 0.0, -1000.0])  # where an obstacle waits until it appears
EXTRUDE_M = 0.5  # a planar scene's polygons extend this far either side of the arm's plane
MIN_SEGMENT_M = 1e-6  # joints closer than this share a sphere instead of a capsule
GRAVITY = 9.81


class ModelError(ValueError):
    """The model could not be built or does not load (the message names the file or the part)."""


@dataclass
class Obstacle:
    """A timed obstacle: its mocap index, when it appears (path time, s), its velocity (3,) m/s."""

    mocap: int
    appear_at_s: float
    velocity_m_s: np.ndarray
    label: str


@dataclass
class BuiltModel:
    """The compiled model and what the driver needs of it: the arm's joints in the arm's order
    (qpos and dof addresses), the hand site, the arm's and the scene's geoms
    (id, label), the obstacles, and the MJCF text of the whole (``xml``)."""

    model: mujoco.MjModel
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    hand_site: int
    arm_geoms: list[tuple[int, str]]
    scene_geoms: list[tuple[int, str]]
    obstacles: list[Obstacle] = field(default_factory=list)
    xml: str = ""
    source: str = ""  # the URDF file, or "generated from the DH rows"

    def label(self, geom: int) -> str:
        for g, text in self.arm_geoms + self.scene_geoms:
            if g == geom:
                return text
        return f"geom {geom}"


# --------------------------------------------------------------------------- geometry


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, float).reshape(9))
    return q


def _rz(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def convex_pieces(polygon_m) -> list[np.ndarray]:
    """A simple polygon (P, 2) as convex polygons (k, 2) counter-clockwise that tile it: ear
    clipping into triangles, then Hertel-Mehlhorn (drop every diagonal whose two sides make a
    convex polygon together). At most four times the optimal count; a convex polygon is itself."""
    p = [tuple(map(float, v)) for v in np.asarray(polygon_m, float)]
    area = sum(p[i][0] * p[i - 1][1] - p[i - 1][0] * p[i][1] for i in range(len(p)))
    if area > 0:  # the sum above is minus twice the area: positive means clockwise
        p.reverse()
    idx = list(range(len(p)))
    tris: list[list[int]] = []
    guard = 0
    while len(idx) > 3 and guard < 10000:
        guard += 1
        for k in range(len(idx)):
            i, j, l = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            if _cross(p[i], p[j], p[l]) <= 1e-15:
                continue  # reflex or flat: not an ear
            if any(_inside(p[m], p[i], p[j], p[l]) for m in idx if m not in (i, j, l)):
                continue
            tris.append([i, j, l])
            del idx[k]
            break
        else:
            raise ModelError("the polygon could not be cut into triangles (is it simple?)")
    tris.append(idx)
    pieces = [list(t) for t in tris]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            for b in range(a + 1, len(pieces)):
                joined = _join(pieces[a], pieces[b])
                if joined is not None and _convex([p[i] for i in joined]):
                    pieces[a] = joined
                    del pieces[b]
                    merged = True
                    break
            if merged:
                break
    return [np.array([p[i] for i in piece]) for piece in pieces]


def _inside(q, a, b, c) -> bool:
    return _cross(a, b, q) >= 0 and _cross(b, c, q) >= 0 and _cross(c, a, q) >= 0


def _join(u: list[int], v: list[int]) -> list[int] | None:
    """Two counter-clockwise polygons sharing an edge (i, j) in u and (j, i) in v, as one."""
    for k in range(len(u)):
        i, j = u[k], u[(k + 1) % len(u)]
        for m in range(len(v)):
            if v[m] == j and v[(m + 1) % len(v)] == i:
                # u from j round to i, then v's vertices strictly between i and j
                out = [u[(k + 1 + s) % len(u)] for s in range(len(u))]
                out += [v[(m + 2 + s) % len(v)] for s in range(len(v) - 2)]
                return out
    return None


def _convex(pts) -> bool:
    n = len(pts)
    return all(_cross(pts[k - 1], pts[k], pts[(k + 1) % n]) > -1e-12 for k in range(n))


# --------------------------------------------------------------------------- the arm


def _dh_spec(arm) -> tuple[mujoco.MjSpec, list[str], list[np.ndarray], str]:
    """A DH or planar chain as bodies: body k (joint k) sits in body k-1 at the previous row's
    Tz(d) Tx(a) Rx(alpha), turned by Rz(theta offset), its hinge about z; the hand site at the
    last row's point. Returns the spec, the body names base first ("world"), the next joint's
    point in each body's frame, and the hand body."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    ca, sa, a, d, off = (np.asarray(x, float) for x in (arm.cos_alpha, arm.sin_alpha, arm.a_m,
                                                         arm.d_m, arm.offset_rad))
    parent = spec.worldbody
    names, points = ["world"], [np.zeros(3)]
    pos, rot = np.zeros(3), np.eye(3)
    for k in range(arm.n):
        name = f"link{k + 1}"
        body = parent.add_body(name=name, pos=pos, quat=_quat(rot @ _rz(off[k])))
        body.add_joint(name=arm.joint_names[k], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        alpha = math.atan2(sa[k], ca[k])
        pos, rot = np.array([a[k], 0.0, d[k]]), _rx(alpha)
        names.append(name)
        points.append(pos.copy())
        parent = body
    return spec, names, points, names[-1]


def _urdf_spec(arm, chain) -> tuple[mujoco.MjSpec, list[str], list[np.ndarray], str]:
    """The URDF read by MuJoCo; the chain's points from amsipd's reading of the same file (the
    next moving joint's origin in each moving joint's child link; the tip for the last)."""
    path = Path(chain.file)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as e:  # noqa: BLE001 - MuJoCo's parser raises ValueError with its text
        raise ModelError(f"{path}: MuJoCo cannot read the URDF: {_first_line(e)}") from None
    joints = {j.name: j for j in spec.joints}
    missing = [name for name in arm.joint_names if name not in joints]
    if missing:
        raise ModelError(f"{path}: MuJoCo's reading has no joint {', '.join(missing)} of the chain "
                         f"{chain.base_link} -> {chain.tip_link}")
    extra = [j.name for j in spec.joints if j.name not in arm.joint_names]
    if extra:
        raise ModelError(f"{path}: moving joints outside the chain {chain.base_link} -> "
                         f"{chain.tip_link}: {', '.join(extra)} (allowed: a URDF whose moving "
                         "joints are the chain's; cut the others out of the file)")
    names = [chain.base_link] + [j.child for j in chain.joints]
    points = [chain.joints[0].origin[:3, 3]] + [j.origin[:3, 3] for j in chain.joints[1:]] + \
        [chain.tip[:3, 3]]
    for j in spec.joints:
        j.limited = mujoco.mjtLimited.mjLIMITED_FALSE  # set from the arm below, as for DH arms
    return spec, names, [np.asarray(p, float) for p in points], chain.tip_link


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return " ".join(text.splitlines()[:2]) if text else type(e).__name__


# --------------------------------------------------------------------------- the whole


def build(world, *, radius_m: float, tool_length_m: float = 0.0, physics_rate_hz: float = 500.0,
          density_kg_m3: float = 1000.0, armature_kg_m2: float = 0.0) -> BuiltModel:
    """The MuJoCo model of ``world`` (amsipd.core.world.World: its arm and its scene).

    Raises: ModelError naming the file or the part that does not build or load.
    """
    arm, scene = world.arm, world.scene
    robot = world.config.robot
    if arm.kind == "urdf":
        spec, names, points, hand_body = _urdf_spec(arm, robot.urdf_chain)
        source = str(robot.urdf_chain.file)
    else:
        spec, names, points, hand_body = _dh_spec(arm)
        source = f"generated from the {arm.kind} description of {arm.name}"
    planar = arm.m == 2
    spec.compiler.degree = False
    spec.compiler.discardvisual = True
    spec.modelname = f"amsipd-{arm.name}-{scene.name}"
    opt = spec.option
    opt.timestep = 1.0 / physics_rate_hz
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.gravity = [0.0, -GRAVITY, 0.0] if planar else [0.0, 0.0, -GRAVITY]

    # joints: the arm's limits (continuous joints unlimited), the motors' reflected inertia
    cont = angles.continuous(arm.lower_rad, arm.upper_rad)
    for k, jname in enumerate(arm.joint_names):
        j = spec.joint(jname)
        if cont[k]:
            j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        else:
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.range = [float(arm.lower_rad[k]), float(arm.upper_rad[k])]
        j.armature = armature_kg_m2

    # links: capsules joint to joint, gravity compensated (the base, fixed to the world, has
    # none: it collides with nothing)
    arm_geoms: list[str] = []
    for k in range(1, len(names)):
        body = spec.body(names[k])
        if body is None:
            raise ModelError(f"{source}: no body {names[k]} in MuJoCo's model")
        end = np.asarray(points[k], float)
        length = float(np.linalg.norm(end))
        if k == arm.n and tool_length_m > 0:  # the tool: the hand link's end that touches by design
            end = end * max(0.0, 1.0 - tool_length_m / max(length, 1e-12))
            length = float(np.linalg.norm(end))
        gname = f"link {names[k]}" if arm.kind == "urdf" else f"link {k} (joint {arm.joint_names[k - 1]})"
        shape = dict(type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[0, 0, 0]) if length < MIN_SEGMENT_M \
            else dict(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end])
        body.add_geom(name=gname, size=[radius_m, 0, 0], density=density_kg_m3,
                      rgba=[0.85, 0.55, 0.2, 1], contype=ARM_BITS, conaffinity=SCENE_BITS,
                      margin=0.0, **shape)
        body.gravcomp = 1.0
        arm_geoms.append(gname)
    hand = spec.body(hand_body)
    if hand is None:
        raise ModelError(f"{source}: no body {hand_body} (the hand) in MuJoCo's model")
    hand.add_site(name="hand", pos=points[-1] if arm.kind != "urdf" else [0, 0, 0])

    # the scene: boxes, or the polygon's convex pieces; the obstacles on mocap bodies
    scene_geoms: list[str] = []
    wp = scene.workpiece
    if planar:
        for i, piece in enumerate(convex_pieces(wp.polygon_m)):
            scene_geoms.append(_prism(spec, spec.worldbody, f"workpiece piece {i + 1}", piece))
    else:
        for i, (lo, hi) in enumerate(np.asarray(wp.boxes_m, float)):
            name = f"workpiece box {i + 1}"
            spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=(lo + hi) / 2,
                                    size=(hi - lo) / 2, contype=SCENE_BITS, conaffinity=ARM_BITS,
                                    margin=0.0, rgba=[0.4, 0.5, 0.7, 1])
            scene_geoms.append(name)
    obstacle_bodies = []
    for i, (poly, t0, vel) in enumerate(scene.obstacles):
        body = spec.worldbody.add_body(name=f"obstacle {i + 1}", mocap=True, pos=PARK_M)
        for kk, piece in enumerate(convex_pieces(poly)):
            scene_geoms.append(_prism(spec, body, f"obstacle {i + 1} piece {kk + 1}", piece))
        v3 = np.zeros(3)
        v3[:2] = np.asarray(vel, float)
        obstacle_bodies.append((body.name, float(t0), v3))

    try:
        model = spec.compile()
    except Exception as e:  # noqa: BLE001 - the compiler's ValueError names the element
        raise ModelError(f"{source}: the MuJoCo model does not compile: {_first_line(e)}") from None
    try:
        xml = spec.to_xml()
    except Exception:  # noqa: BLE001 - only a record for the user: never a reason to fail
        xml = ""
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in arm.joint_names]
    gid = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(model.ngeom)}
    obstacles = [Obstacle(int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)]),
                          t0, v, b) for b, t0, v in obstacle_bodies]
    return BuiltModel(
        model=model,
        qpos_adr=np.array([model.jnt_qposadr[j] for j in jid], np.int64),
        dof_adr=np.array([model.jnt_dofadr[j] for j in jid], np.int64),
        hand_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand"),
        arm_geoms=[(gid[g], g) for g in arm_geoms],
        scene_geoms=[(gid[g], g) for g in scene_geoms],
        obstacles=obstacles, xml=xml, source=source)


def _prism(spec, body, name: str, piece: np.ndarray) -> str:
    """A convex polygon (k, 2) extruded along z by +-EXTRUDE_M as a mesh geom of ``body``."""
    top = np.column_stack([piece, np.full(len(piece), EXTRUDE_M)])
    bottom = np.column_stack([piece, np.full(len(piece), -EXTRUDE_M)])
    spec.add_mesh(name=f"{name} mesh", uservert=np.concatenate([top, bottom]).reshape(-1).tolist())
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name} mesh",
                  contype=SCENE_BITS, conaffinity=ARM_BITS, margin=0.0, rgba=[0.4, 0.5, 0.7, 1])
    return name


class Servo:
    """The joints' velocity servo: ``torque = M(q) (qdot_cmd - qdot) / tau`` into
    ``qfrc_applied`` before each step (M from MuJoCo's last forward pass: the step's start),
    buffers allocated once. ``command`` (nv,) is the velocity command in MuJoCo's dof order."""

    def __init__(self, built: BuiltModel, time_constant_s: float):
        nv = built.model.nv
        self.model, self.gain = built.model, 1.0 / time_constant_s
        self.dof = built.dof_adr
        self.command = np.zeros(nv)
        self._dv = np.zeros(nv)
        self._torque = np.zeros(nv)

    def set(self, qdot_rad_s: np.ndarray) -> None:
        """The arm's command (n,) in the arm's joint order."""
        self.command[self.dof] = qdot_rad_s

    def apply(self, data: mujoco.MjData) -> None:
        np.subtract(self.command, data.qvel, out=self._dv)
        self._dv *= self.gain
        mujoco.mj_mulM(self.model, data, self._torque, self._dv)
        data.qfrc_applied[:] = self._torque
