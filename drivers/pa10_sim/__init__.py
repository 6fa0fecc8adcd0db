"""The simulation driver: the simulated arm (any arm description), the scene camera (a stand-in
that sees the workpiece's outline directly) and the simulated hand-mounted camera (images)."""

from .arm import LegacyNameSimArm, SimArm
from .camera import SceneCamera
from .sim_camera import SimCamera

__all__ = ["SimArm", "LegacyNameSimArm", "SceneCamera", "SimCamera"]
