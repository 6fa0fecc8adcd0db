"""The MuJoCo simulation driver (``mujoco_sim``): the arm in MuJoCo's physics, stepped
in real time on the driver's own thread, with MuJoCo's contacts between the links and the
workpiece as the driver's truth. Needs the ``mujoco`` extra (``pip install 'amsipd[mujoco]'``)."""

from .driver import MujocoArm

__all__ = ["MujocoArm"]
