"""The ``ros2_control`` arm driver: any ros2_control robot with a JointGroupVelocityController,
over rmw_zenoh, with no ROS 2 install (:mod:`.driver`); a stand-in robot
(``amsipd-ros2-robot``, :mod:`.robot`) and a loopback Zenoh router standing in for rmw_zenohd
(``amsipd-zenoh-router``, :mod:`.router`) for tests and demos. README.md says how to run them."""

from .driver import Ros2ControlDriver

__all__ = ["Ros2ControlDriver"]
