"""The simulated PA10 (any arm model from config) and the scene camera (perception stand-in)."""

from .arm import SimArm
from .camera import SceneCamera

__all__ = ["SimArm", "SceneCamera"]
