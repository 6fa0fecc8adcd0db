"""What the URDF tests share (tests/urdf): the shipped URDF arms, the manufacturers' URDFs as pip
packages ship them (no download at test time), Pinocchio's kinematics of a URDF, and a robot
file written next to a URDF."""

from __future__ import annotations

import os
from importlib.metadata import distribution
from pathlib import Path

import numpy as np

from helpers import ROOT

ROBOTS = ROOT / "config" / "robots"
URDF_ARMS = ("panda", "iiwa14")  # the shipped kind: urdf robots


def erd_panda() -> Path:
    """Franka's Panda as example-robot-data ships it (franka_description's numbers)."""
    return Path(distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"))


def rtb_iiwa14() -> Path:
    """The LBR iiwa 14 R820 of ROS-Industrial's kuka_experimental, as rtb-data ships it."""
    import rtbdata

    return Path(rtbdata.__file__).parent / "xacro/kuka_description/kuka_lbr_iiwa/urdf/lbr_iiwa_14_r820.urdf"


def pybullet_data(rel: str) -> Path:
    """A URDF of pybullet's data (kuka_iiwa/model.urdf, franka_panda/panda.urdf)."""
    import pybullet_data as pbd

    return Path(pbd.getDataPath()) / rel


class PinArm:
    """Pinocchio's model of a URDF: a frame's position and its position Jacobian in the base
    frame (LOCAL_WORLD_ALIGNED), the first ``n`` joints set from q (the rest, fingers, at 0)."""

    def __init__(self, urdf: Path | str):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()

    def q_full(self, q) -> np.ndarray:
        full = np.zeros(self.model.nq)
        full[: len(q)] = q
        return full

    def position(self, frame: str, q, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Positions (N, 3) of ``point`` (in the frame's own axes) of ``frame`` at q (N, n)."""
        pin, m, d = self.pin, self.model, self.data
        f = m.getFrameId(frame)
        assert f < len(m.frames), f"no frame {frame} in the Pinocchio model"
        out = np.empty((len(q), 3))
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(m, d, self.q_full(qi))
            out[i] = d.oMf[f].act(np.asarray(point, float))
        return out

    def jacobian(self, frame: str, q) -> np.ndarray:
        """Position Jacobians (N, 3, n) of the origin of ``frame``."""
        pin, m, d = self.pin, self.model, self.data
        f = m.getFrameId(frame)
        n = len(q[0])
        out = np.empty((len(q), 3, n))
        for i, qi in enumerate(q):
            pin.computeJointJacobians(m, d, self.q_full(qi))
            pin.updateFramePlacements(m, d)
            out[i] = pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:3, :n]
        return out


def robot_yaml(tmp_path: Path, urdf: Path | str, base: str, tip: str, amsi, segments,
               name: str = "test-arm", extra: str = "") -> Path:
    """A urdf robot file in tmp_path for ``urdf`` (its path absolute); segments as
    (from_link, to_link, penetration_only)."""
    segs = "\n".join(f"    - {{from_link: {a}, to_link: {b}, penetration_only: {str(p).lower()}}}"
                     for a, b, p in segments)
    text = (f"name: {name}\nkind: urdf\nurdf: {os.fspath(urdf)}\nbase_link: {base}\n"
            f"tip_link: {tip}\namsi_points: [{', '.join(amsi)}]\n{extra}"
            f"specified_points:\n  per_link: 10\n  links:\n{segs}\n")
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def pa10_urdf_yaml(tmp_path: Path) -> Path:
    """The PA10's URDF (config/robots/pa10.urdf) with the DH file's points: frame k = link k+1."""
    return robot_yaml(tmp_path, ROBOTS / "pa10.urdf", "base_link", "hand", ["link4", "link6"],
                      [("link2", "link4", False), ("link4", "link6", False), ("link6", "hand", True)],
                      name="pa10-urdf")
