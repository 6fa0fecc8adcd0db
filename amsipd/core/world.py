"""Building the numeric models from validated configuration: the arm with its structural ranks
(a numeric analysis, run once per arm), the scene, and the :class:`World` of one scene file."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..schema.loading import LoadedScene, load_scene
from ..schema.robot_scene import Robot
from .chain import chain_arrays, named_frames
from .model import ArmModel, SceneModel, ball_volume
from .rotations import rpy_matrix
from .task import check_redundant, task_jacobian, task_shape


def build_arm(robot: Robot, tool=None, task: str = "position") -> ArmModel:
    """The :class:`ArmModel` of a validated robot: DH arrays (a planar chain: alpha = d = 0) or
    a URDF's general chain (:mod:`amsipd.core.chain`), limits in rad, and the AMSI points with
    their structural ranks p_i in the null space of the ``task``'s rows (points with p_i = 0
    dropped, docs/spec.md section 1; :mod:`amsipd.core.task`).

    ``tool`` (the scene's ``tool``: ``xyz_m``, ``rpy_deg``, or a pair of them; None: the tip)
    is folded into the chain, so that frame n is the TCP: a URDF's last origin takes it, a DH
    or planar arm becomes a general chain (its DH arrays stay, describing the arm without the
    tool). No tool (or a zero one) leaves today's arrays. ValueError for a task with m >= n."""
    arm = _urdf_arm(robot) if robot.kind == "urdf" else _dh_arm(robot)
    task_shape(task, arm.m)
    check_redundant(arm.name, arm.n, task, arm.m)
    folded = _with_tool(arm, tool)
    return _with_ranks(dataclasses.replace(folded, task_kind=task))


def _tool_pair(tool) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """((x, y, z) m, (roll, pitch, yaw) deg) of a tool (schema Tool or a pair), None if zero."""
    if tool is None:
        return None
    xyz, rpy = (tool.xyz_m, tool.rpy_deg) if hasattr(tool, "xyz_m") else tool
    xyz, rpy = tuple(float(x) for x in xyz), tuple(float(x) for x in rpy)
    if len(xyz) != 3 or len(rpy) != 3 or not np.all(np.isfinite(xyz + rpy)):
        raise ValueError(f"tool {xyz}, {rpy}: needs xyz_m [x, y, z] and rpy_deg [r, p, y], finite")
    return None if not any(xyz + rpy) else (xyz, rpy)


def dh_chain_arrays(arm: ArmModel) -> tuple[np.ndarray, np.ndarray]:
    """A DH (or planar) arm as a general chain: O_0 = I, O_k = Tz(d) Tx(a) Rx(alpha) of row k
    (k = 1..n; the joint's Rz(theta) the chain's own), so its frames are the DH frames."""
    n = arm.n
    rot = np.zeros((n + 1, 3, 3))
    trans = np.zeros((n + 1, 3))
    rot[0] = np.eye(3)
    for k in range(n):
        ca, sa = arm.cos_alpha[k], arm.sin_alpha[k]
        rot[k + 1] = [[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]]
        trans[k + 1] = (arm.a_m[k], 0.0, arm.d_m[k])
    return rot, trans


def _with_tool(arm: ArmModel, tool) -> ArmModel:
    """The arm with its tool folded into frame n (the TCP); the arm itself for no tool."""
    pair = _tool_pair(tool)
    if pair is None:
        return arm
    xyz, rpy = pair
    if arm.kind == "planar" and (rpy[0] or rpy[1]):
        raise ValueError(f"tool rpy_deg {list(rpy)} of the planar {arm.name}: a planar tool turns "
                         f"about z only (allowed: roll = pitch = 0)")
    if arm.origin_rot is not None:
        rot, trans = arm.origin_rot.copy(), arm.origin_trans.copy()
    else:
        rot, trans = dh_chain_arrays(arm)
    R_t = rpy_matrix(np.radians(rpy))
    R_t[np.abs(R_t) < 1e-15] = 0.0  # cos(90 deg) is 6e-17 in floating point: make it exact
    trans[-1] = trans[-1] + rot[-1] @ np.asarray(xyz)
    rot[-1] = rot[-1] @ R_t
    # frame n is the TCP now, not the tip link: its names give way to "tcp"
    names = tuple((name, k) for name, k in arm.named_frames if k != arm.n) + (("tcp", arm.n),)
    return dataclasses.replace(arm, origin_rot=rot, origin_trans=trans, tool=pair,
                               offset_rad=arm.offset_rad.copy(), named_frames=names)


def _dh_arm(robot: Robot) -> ArmModel:
    """The DH (or planar) arm of a validated robot, ranks not yet computed."""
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
    return ArmModel(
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
        named_frames=tuple((f"frame {k}", k) for k in range(n + 1)),
    )


def _urdf_arm(robot: Robot) -> ArmModel:
    """The general chain of a urdf robot (its chain read by load_robot)."""
    chain = robot.urdf_chain
    n = chain.n
    rot, trans = chain_arrays(chain)
    zeros = np.zeros(n)
    frame = chain.link_frames
    segs = robot.specified_points.links
    return ArmModel(
        name=robot.name, kind="urdf", m=3,
        cos_alpha=zeros, sin_alpha=zeros, a_m=zeros, d_m=zeros, offset_rad=zeros,
        lower_rad=np.array([j.lower_rad for j in chain.joints]),
        upper_rad=np.array([j.upper_rad for j in chain.joints]),
        vmax_rad_s=np.array([j.velocity_rad_s for j in chain.joints]),
        joint_names=tuple(j.name for j in chain.joints),
        amsi_frames=np.array([frame[p] for p in robot.amsi_points], np.int64),
        ranks=np.zeros(len(robot.amsi_points), np.int64),
        c_p=np.zeros(len(robot.amsi_points)),
        seg_from=np.array([frame[s.from_link] for s in segs], np.int64),
        seg_to=np.array([frame[s.to_link] for s in segs], np.int64),
        seg_pen_only=np.array([s.penetration_only for s in segs], bool),
        per_link=robot.specified_points.per_link,
        origin_rot=rot, origin_trans=trans, named_frames=named_frames(chain),
    )


def _with_ranks(base: ArmModel) -> ArmModel:
    """The arm with its AMSI points' structural ranks (rank-0 points dropped), read-only."""
    # read-only before the ranks are computed: the kernels they call (the task's rows, the
    # Jacobians) then compile and load for the same chain type as every later call (numba
    # specializes a read-only array apart from a writable one: twice the compile otherwise)
    for arr in (*base.chain, base.cos_alpha, base.sin_alpha, base.a_m, base.d_m,
                base.lower_rad, base.upper_rad, base.vmax_rad_s):
        arr.setflags(write=False)
    ranks = structural_ranks(base)
    keep = ranks > 0
    object.__setattr__(base, "amsi_frames", base.amsi_frames[keep].copy())
    object.__setattr__(base, "ranks", ranks[keep].copy())
    object.__setattr__(base, "c_p", np.array([ball_volume(int(p)) for p in ranks[keep]]))
    return base


def structural_ranks(arm: ArmModel, samples: int = 8, seed: int = 12345) -> np.ndarray:
    """p_i: the generic rank of M_i = J_i N (eq. 6; N the null space of the task's rows J_t) for
    each AMSI point, computed once per arm as the largest numerical rank over a few random
    configurations."""
    from .kinematics import jacobian

    rng = np.random.default_rng(seed)
    q = arm.random_q(rng, samples)
    Jn = task_jacobian(arm, q)
    N = np.eye(arm.n) - np.linalg.pinv(Jn) @ Jn
    ranks = np.zeros(len(arm.amsi_frames), np.int64)
    for i, f in enumerate(arm.amsi_frames):
        s = np.linalg.svd(jacobian(arm, q, int(f)) @ N, compute_uv=False)
        ranks[i] = int(np.max(np.sum(s > 1e-9 * max(1.0, s.max()), axis=-1)))
    return ranks


@dataclass(frozen=True, eq=False)
class World:
    """What one scene file gives: the validated config, the arm and the scene models."""

    config: LoadedScene
    arm: ArmModel
    scene: SceneModel


def load_world(name: str) -> World:
    """Load a scene by name or path and build its models (the arm with the scene's tool and
    task)."""
    cfg = load_scene(name)
    sc = cfg.scene
    arm = build_arm(cfg.robot, getattr(sc, "tool", None), getattr(sc, "task", "position"))
    return World(cfg, arm, SceneModel.from_config(sc))
