"""The TCP with a tool frame against Pinocchio (issue 28, acceptance 1): its position, its
rotation and its 6 x n Jacobian (linear rows, then angular, base frame) for the Panda and the
iiwa 14 (their URDFs) and the PA10 (a Pinocchio model built here from its DH rows) at 1000
random shapes within the joint limits, within 1e-9. The tool is Pinocchio's own frame on the
tip (its rpy by Pinocchio's rpyToMatrix), so the two sides share no code."""

from __future__ import annotations

import numpy as np
import pytest

from amsipd.core.task import jacobian6, tcp_pose
from amsipd.core.world import build_arm
from amsipd.schema.loading import load_robot
from helpers.urdf import ROBOTS, URDF_ARMS

pin = pytest.importorskip("pinocchio")

TOL = 1e-9
SHAPES = 1000
TOOL = ((0.031, -0.022, 0.107), (15.0, -30.0, 45.0))  # m, deg: off every axis of the tip


def tool_se3(tool):
    xyz, rpy = tool
    return pin.SE3(pin.rpy.rpyToMatrix(*np.radians(rpy)), np.asarray(xyz, float))


class PinTcp:
    """A Pinocchio model with the TCP as a frame of its own: its pose and its Jacobian in the
    base frame (LOCAL_WORLD_ALIGNED), the first n joints from q (the rest, fingers, at 0)."""

    def __init__(self, model, tip_frame: int, tool):
        placement = model.frames[tip_frame].placement
        if tool is not None:
            placement = placement * tool_se3(tool)
        self.model = model
        self.f = model.addFrame(pin.Frame("tcp", model.frames[tip_frame].parentJoint, tip_frame,
                                          placement, pin.FrameType.OP_FRAME))
        self.data = model.createData()

    def at(self, q):
        """(p (N, 3), R (N, 3, 3), J6 (N, 6, n)) at q (N, n)."""
        m, d, n = self.model, self.data, q.shape[1]
        p, R, J = np.empty((len(q), 3)), np.empty((len(q), 3, 3)), np.empty((len(q), 6, n))
        for i, qi in enumerate(q):
            full = np.zeros(m.nq)
            full[:n] = qi
            pin.computeJointJacobians(m, d, full)
            pin.updateFramePlacements(m, d)
            p[i] = d.oMf[self.f].translation
            R[i] = d.oMf[self.f].rotation
            J[i] = pin.getFrameJacobian(m, d, self.f, pin.LOCAL_WORLD_ALIGNED)[:, :n]
        return p, R, J


def urdf_reference(robot, tool) -> PinTcp:
    model = pin.buildModelFromUrdf(str(robot.urdf_chain.file))
    return PinTcp(model, model.getFrameId(robot.tip_link), tool)


def dh_reference(robot, tool) -> PinTcp:
    """The DH rows as a Pinocchio chain: joint k turns about z of DH frame k-1, placed at
    D_{k-1} Rz(offset_k) from joint k-1 (D = Tz(d) Tx(a) Rx(alpha)); the tip at D_n."""
    model = pin.Model()
    parent, placement = 0, pin.SE3.Identity()
    for k, row in enumerate(robot.dh):
        rz = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, np.radians(row.theta_offset_deg)), np.zeros(3))
        parent = model.addJoint(parent, pin.JointModelRZ(), placement * rz, f"joint{k + 1}")
        placement = pin.SE3(pin.rpy.rpyToMatrix(np.radians(row.alpha_deg), 0.0, 0.0),
                            np.array([row.a_m, 0.0, row.d_m]))
    tip = model.addFrame(pin.Frame("tip", parent, 0, placement, pin.FrameType.OP_FRAME))
    return PinTcp(model, tip, tool)


ARMS = (*URDF_ARMS, "pa10")


def reference(robot, tool) -> PinTcp:
    return dh_reference(robot, tool) if robot.kind == "dh" else urdf_reference(robot, tool)


@pytest.mark.parametrize("tool", [TOOL, None], ids=["tool", "tip"])
@pytest.mark.parametrize("name", ARMS)
def test_tcp_rotation_and_jacobian6_match_pinocchio(name, tool):
    robot = load_robot(ROBOTS / f"{name}.yaml")
    arm = build_arm(robot, tool)
    if tool is not None:
        assert arm.origin_rot is not None  # folded into a general chain (a DH arm too)
    q = arm.random_q(np.random.default_rng(28), SHAPES)
    p_ref, R_ref, J_ref = reference(robot, tool).at(q)
    p, R = tcp_pose(arm, q)
    J = jacobian6(arm, q)
    dp, dR, dJ = (np.abs(a - b).max() for a, b in ((p, p_ref), (R, R_ref), (J, J_ref)))
    print(f"{name} {'with' if tool else 'without'} a tool: {SHAPES} shapes, max |diff| TCP "
          f"{dp:.1e} m, rotation {dR:.1e}, jacobian6 {dJ:.1e}")
    assert dp <= TOL and dR <= TOL and dJ <= TOL


def test_the_reference_sees_the_tool():
    """The check above can fail: the tool moves the reference's TCP by its length."""
    robot = load_robot(ROBOTS / "panda.yaml")
    q = build_arm(robot).random_q(np.random.default_rng(1), 5)
    p_tip = urdf_reference(robot, None).at(q)[0]
    p_tool = urdf_reference(robot, TOOL).at(q)[0]
    np.testing.assert_allclose(np.linalg.norm(p_tool - p_tip, axis=1), np.linalg.norm(TOOL[0]))
    p_ours = tcp_pose(build_arm(robot, TOOL), q)[0]
    assert np.abs(p_ours - p_tip).max() > 0.05
