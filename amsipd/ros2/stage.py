"""The daemon's ROS 2 stage opened as ``telemetry.ros2`` says: the backend (``zenoh``:
:class:`.publisher.Ros2Publisher`; ``rclpy``: :class:`.rclpy_node.RclpyStage`), the robot's
joint names (the arm's: its URDF's or robot file's, the names its driver commands), and the
Path intake that turns a ``nav_msgs/msg/Path`` into a job (:mod:`.path_job`). Both backends
have ``publish(q, qdot, hand_m, quat, stamp_ns=, job=)``, ``answer(text)``,
``use_jobs(submit)`` and ``close()``."""

from __future__ import annotations

from typing import Any

from ..core.model import ArmModel
from ..errors import AmsipError
from ..schema.daemon import DaemonConfig
from .path_job import PathIntake
from .topics import path_topic


def open_stage(cfg: DaemonConfig, arm: ArmModel, session: Any = None):
    """The ROS 2 stage of ``cfg.telemetry.ros2`` for ``arm`` (``session``: the daemon's Zenoh
    session, backend zenoh without a router). Raises ConfigError or AmsipError."""
    r = cfg.telemetry.ros2
    names = list(arm.joint_names)
    stage = None

    def answer(text: str) -> None:
        if stage is not None:
            stage.answer(text)

    intake = PathIntake(path_topic(cfg.robot_id), arm.task_kind, arm.m, answer) \
        if r.paths else None
    if r.backend == "rclpy":
        from .rclpy_node import RclpyStage

        stage = RclpyStage(cfg.robot_id, names, domain_id=r.domain_id,
                           discovery_range=r.discovery_range, node_name=r.node_name,
                           intake=intake)
        return stage
    if session is None and r.router is None:
        raise AmsipError("telemetry.ros2 (backend zenoh) needs the daemon's Zenoh session "
                         "(telemetry.enabled: true) or a telemetry.ros2.router")
    from .publisher import Ros2Publisher
    from .rclpy_env import domain_from_env

    # with a router, a client session of its own: rmw_zenoh's peers reach it
    stage = Ros2Publisher(session, cfg.robot_id, names,
                          domain_id=domain_from_env() if r.domain_id is None else r.domain_id,
                          node_name=r.node_name, router=r.router, intake=intake)
    return stage
