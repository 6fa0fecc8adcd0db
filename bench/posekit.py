"""What the pose benches share (bench/scene_margins.py, bench/bench_peer_neo.py): a scene file
read with its tool, task and orientation, the TCP's pose and 6-row Jacobian by Pinocchio (or, for
a planar arm, in closed form), the task's rows (position, axis, pose, planar pose) and the exact
distance of the arm's chain of joint origins to the scene's boxes.

The kinematics here are the measuring code's, not amsipd's: Pinocchio on the project's URDF is
the field's reference (tests/urdf checks amsipd's own against it), so one code measures amsipd
and its peer alike.

    arm = posekit.load("panda-box-pose")     # the scene, its robot, tool, task and path
    p, R = arm.kin.pose(q)                   # TCP position (m) and rotation (3 x 3), base frame
    e, J = arm.task_rows(q, t_s)             # the task's error and Jacobian at the path's time
"""

from __future__ import annotations

import inspect
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "config" / "scenes"
ROBOTS = ROOT / "config" / "robots"
POSE_KEYS = ("tool", "task")  # the scene keys of issue 28
PATH_KEYS = ("orientation", "axis")


def rpy_matrix(rpy_deg) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw (deg): R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = np.radians(np.asarray(rpy_deg, float))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rotvec(R: np.ndarray) -> np.ndarray:
    """The rotation vector (rad) of R (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """The rotation angle between R_a and R_b (..., 3, 3), deg."""
    c = (np.trace(np.swapaxes(R_a, -1, -2) @ R_b, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


# ---------------------------------------------------------------- kinematics of the TCP

class PinKin:
    """Pinocchio's model of a robot's URDF with a frame ``tcp`` at the tool (the tip link's
    frame times the tool transform)."""

    def __init__(self, urdf: Path, tip: str, tool_T: np.ndarray):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf))
        tip_id = self.model.getFrameId(tip)
        tipf = self.model.frames[tip_id]
        place = tipf.placement * pin.SE3(tool_T[:3, :3].copy(), tool_T[:3, 3].copy())
        self.tcp = self.model.addFrame(pin.Frame("tcp", tipf.parentJoint, tip_id, place,
                                                 pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        self.n = self.model.nq
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    def _fk(self, q):
        self.pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))

    def pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) m and rotation (3, 3) in the base frame."""
        self._fk(q)
        M = self.data.oMf[self.tcp]
        return M.translation.copy(), M.rotation.copy()

    def jac6(self, q) -> np.ndarray:
        """(6, n): the TCP's linear rows, then angular, base frame (LOCAL_WORLD_ALIGNED)."""
        pin = self.pin
        pin.computeJointJacobians(self.model, self.data, np.asarray(q, float))
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, self.tcp, pin.LOCAL_WORLD_ALIGNED).copy()

    def chain(self, q) -> np.ndarray:
        """The points of the arm's chain (k, 3): every joint origin from joint 2 to the last,
        then the TCP (the segments between them are the links the measure guards)."""
        self._fk(q)
        pts = [self.data.oMi[j].translation.copy() for j in range(2, self.model.njoints)]
        pts.append(self.data.oMf[self.tcp].translation.copy())
        return np.array(pts)


class PlanarKin:
    """A planar chain of links (m) in closed form: the TCP is the hand (no tool), its rotation
    the one about z by the hand's angle phi = q1 + ... + qn."""

    def __init__(self, links_m, lower, upper):
        self.L = np.asarray(links_m, float)
        self.n = len(self.L)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)

    def pose(self, q):
        phi = np.cumsum(q)
        p = np.array([np.sum(self.L * np.cos(phi)), np.sum(self.L * np.sin(phi)), 0.0])
        c, s = math.cos(phi[-1]), math.sin(phi[-1])
        return p, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def jac6(self, q):
        phi = np.cumsum(q)
        x, y = self.L * np.cos(phi), self.L * np.sin(phi)
        J = np.zeros((6, self.n))
        J[0] = -np.cumsum(y[::-1])[::-1]
        J[1] = np.cumsum(x[::-1])[::-1]
        J[5] = 1.0
        return J

    def chain(self, q):
        phi = np.cumsum(q)
        pts = np.cumsum(np.stack([self.L * np.cos(phi), self.L * np.sin(phi)], 1), 0)
        return np.c_[pts, np.zeros(self.n)]


# ---------------------------------------------------------------- the scene with its task

def read_scene(name: str) -> tuple[dict, Path]:
    path = Path(name) if Path(name).suffix in (".yaml", ".yml") else SCENES / f"{name}.yaml"
    return yaml.safe_load(path.read_text()), path


def core_world(scene_path: Path):
    """amsipd's World of the scene: the scene as it is where the schema takes the pose keys,
    else (before issue 28's schema) the scene without them (position only, the tip link)."""
    from amsipd.core import world as W
    from amsipd.errors import ConfigError
    from amsipd.schema.loading import load_scene

    try:
        cfg = load_scene(str(scene_path))
        pose_schema = True
    except ConfigError:
        raw = yaml.safe_load(scene_path.read_text())
        for k in POSE_KEYS:
            raw.pop(k, None)
        for k in PATH_KEYS:
            raw["path"].pop(k, None)
        raw["robot"] = str((scene_path.parent.parent / "robots" / f"{raw['robot']}.yaml").resolve())
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
            yaml.safe_dump(raw, fh)
        cfg = load_scene(fh.name)
        pose_schema = False
    params = inspect.signature(W.build_arm).parameters
    if pose_schema and "task" in params:
        arm = W.build_arm(cfg.robot, tool=cfg.scene.tool, task=cfg.scene.task)
    else:
        arm = W.build_arm(cfg.robot)
    return W.World(cfg, arm, W.SceneModel.from_config(cfg.scene)), pose_schema and "task" in params


@dataclass
class PoseScene:
    """A scene with its TCP kinematics, task and desired pose along the path."""

    name: str
    raw: dict
    kin: object  # PinKin | PlanarKin
    task: str  # position | axis | pose
    planar: bool
    path: object  # amsipd.core.model.HandPath
    R_d: np.ndarray | None  # the held orientation (3, 3), or None
    axis_d: np.ndarray | None  # the held tool axis (3,), or None
    boxes: np.ndarray  # (B, 2, 3) m, or empty for a polygon
    clearance_m: float
    world: object  # amsipd's World (the index on the same shapes)
    core_has_task: bool  # True: amsipd's arm carries the task (issue 28's core)

    @property
    def m(self) -> int:
        return {"position": 2 if self.planar else 3, "axis": 5,
                "pose": 3 if self.planar else 6}[self.task]

    def target(self, t_s: float) -> tuple[np.ndarray, np.ndarray | None]:
        p = np.zeros(3)
        pos = self.path.position(t_s)
        p[: len(pos)] = pos
        return p, self.R_d

    def task_rows(self, q, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The task's error e (m,) and Jacobian J (m, n) at q and the path's time t_s:
        position rows p_d - p; pose rows the rotation vector of R_d R^T (base frame); axis rows
        the small rotation taking the tool's z axis to a_d, in the 2-D basis normal to it;
        planar pose wrap(phi_d - phi)."""
        p_d, _ = self.target(t_s)
        p, R = self.kin.pose(q)
        J6 = self.kin.jac6(q)
        if self.planar:
            rows_e, rows_J = [(p_d - p)[:2]], [J6[:2]]
            if self.task == "pose":
                phi_d = math.atan2(self.R_d[1, 0], self.R_d[0, 0])
                phi = math.atan2(R[1, 0], R[0, 0])
                rows_e.append([(phi_d - phi + math.pi) % (2 * math.pi) - math.pi])
                rows_J.append(J6[5:6])
            return np.concatenate(rows_e), np.vstack(rows_J)
        e, J = [p_d - p], [J6[:3]]
        if self.task == "pose":
            e.append(rotvec(self.R_d @ R.T))
            J.append(J6[3:])
        elif self.task == "axis":
            z = R[:, 2]
            basis = np.linalg.svd(z[None, :])[2][1:]  # (2, 3): orthonormal, normal to z
            w = np.cross(z, self.axis_d)  # sin(angle) times the rotation's axis
            e.append(basis @ w)
            J.append(basis @ J6[3:])
        return np.concatenate(e), np.vstack(J)

    def orientation_error_deg(self, q, t_s: float) -> float:
        _, R = self.kin.pose(q)
        if self.task == "axis":
            return float(np.degrees(np.arccos(np.clip(R[:, 2] @ self.axis_d, -1, 1))))
        if self.R_d is None:
            return float("nan")
        return float(angle_deg(R, self.R_d))


def load(name: str, tool: dict | None = None) -> PoseScene:
    """The scene ``name`` (a name or a path); ``tool`` ({xyz_m, rpy_deg}) instead of its own."""
    from amsipd.core.model import HandPath

    raw, path = read_scene(name)
    if tool is not None:
        raw["tool"] = tool
    world, core_task = core_world(path)
    robot_raw = yaml.safe_load((ROBOTS / f"{raw['robot']}.yaml").read_text())
    tool = raw.get("tool") or {}
    tool_T = np.eye(4)
    tool_T[:3, :3] = rpy_matrix(tool.get("rpy_deg", [0, 0, 0]))
    tool_T[:3, 3] = tool.get("xyz_m", [0, 0, 0])
    arm = world.arm
    planar = robot_raw["kind"] == "planar"
    if planar:
        kin = PlanarKin(robot_raw["links_m"], arm.lower_rad, arm.upper_rad)
    elif robot_raw["kind"] == "urdf":
        kin = PinKin(ROBOTS / robot_raw["urdf"], robot_raw["tip_link"], tool_T)
    else:  # the PA10: its URDF writes the DH table (config/robots/pa10.urdf)
        kin = PinKin(ROBOTS / f"{raw['robot']}.urdf", "hand", tool_T)
    pth = raw["path"]
    R_d = axis_d = None
    if "orientation" in pth:
        o = pth["orientation"]
        if "rpy_deg" in o:
            R_d = rpy_matrix(o["rpy_deg"])
        elif "quat_xyzw" in o:
            from scipy.spatial.transform import Rotation

            R_d = Rotation.from_quat(o["quat_xyzw"]).as_matrix()
        else:
            R_d = rpy_matrix([0, 0, o["angle_deg"]])
    if "axis" in pth:
        axis_d = np.asarray(pth["axis"], float) / np.linalg.norm(pth["axis"])
    boxes = np.array([[b["min_m"], b["max_m"]] for b in raw["object"].get("boxes", [])], float)
    return PoseScene(raw.get("name", path.stem), raw, kin, raw.get("task", "position"), planar,
                     HandPath.from_config(world.config.scene.path), R_d, axis_d,
                     boxes.reshape(-1, 2, 3), float(raw.get("control", {}).get("clearance_m", 0.0)),
                     world, core_task)


# ---------------------------------------------------------------- distances

def segment_box(a: np.ndarray, b: np.ndarray, boxes: np.ndarray, iters: int = 60):
    """The smallest distance (m) of segments a-b (S, 3) to the boxes (B, 2, 3), and where on
    each segment (t in [0, 1]) it is: (S,), (S,). The distance of a segment's point to one box
    is convex along the segment: golden-section search per segment and box, exact to ~1e-12 of
    the length; the nearest box wins."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    S, B = len(a), len(boxes)
    lo, hi = np.zeros((S, B)), np.ones((S, B))
    lo_b, hi_b = boxes[None, :, 0], boxes[None, :, 1]

    def f(t):  # (S, B) -> (S, B): each segment's point t to its box
        p = a[:, None, :] + t[..., None] * (b - a)[:, None, :]
        return np.linalg.norm(np.maximum(np.maximum(lo_b - p, p - hi_b), 0.0), axis=-1)

    for _ in range(iters):
        t1, t2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = f(t1) <= f(t2)
        hi = np.where(left, t2, hi)
        lo = np.where(left, lo, t1)
    t = (lo + hi) / 2
    d = f(t)
    k = np.argmin(d, axis=1)
    return d[np.arange(S), k], t[np.arange(S), k]
