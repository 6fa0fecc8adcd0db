"""The ROS 2 names of amsipd's topics: ``sensor_msgs/msg/JointState`` on
``/amsip/<robot>/joint_states`` and ``geometry_msgs/msg/PoseStamped`` on
``/amsip/<robot>/hand_pose``, ``std_msgs/msg/String`` on ``/amsip/<robot>/job_state`` and
``nav_msgs/msg/Path`` taken on ``/amsip/<robot>/path``, the robot id made one ROS name token."""

from __future__ import annotations

import ros2_zenoh as R

from ..errors import ConfigError


def ros_token(robot_id: str) -> str:
    """``robot_id`` as one ROS name token (:func:`ros2_zenoh.ros_token`: ``-`` becomes ``_``, a
    leading digit gets a ``_``); ConfigError naming ``telemetry.ros2`` for one that cannot be."""
    try:
        return R.ros_token(robot_id)
    except ValueError:
        raise ConfigError([f"<telemetry.ros2>: robot_id: {robot_id!r} cannot be a ROS name token "
                           f"(allowed: letters, digits, _ and -)"]) from None


def joint_states_topic(robot_id: str) -> str:
    return f"/amsip/{ros_token(robot_id)}/joint_states"


def hand_pose_topic(robot_id: str) -> str:
    return f"/amsip/{ros_token(robot_id)}/hand_pose"


def path_topic(robot_id: str) -> str:
    """``nav_msgs/msg/Path``: a hand path submitted as a job."""
    return f"/amsip/{ros_token(robot_id)}/path"


def job_state_topic(robot_id: str) -> str:
    """``std_msgs/msg/String``: the job topic's JSON every frame, and each Path's answer."""
    return f"/amsip/{ros_token(robot_id)}/job_state"
