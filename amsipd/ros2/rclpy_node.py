"""The daemon's ROS 2 topics as an rclpy node (``telemetry.ros2.backend: rclpy``): the same
topics as :mod:`.publisher` (:mod:`.topics`) on whatever RMW the environment names
(``RMW_IMPLEMENTATION``; Fast DDS when unset), so the daemon is one ROS 2 node among the lab's.

- rclpy comes from the environment (a sourced ROS 2, or the ``ros2-rclpy`` extra's wheels) and
  is imported only here, when the stage opens: without it, a ConfigError naming
  ``telemetry.ros2.backend`` and the extra.
- The environment is read as ROS 2 reads it: ``ROS_DOMAIN_ID`` (when ``domain_id`` is null),
  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (``discovery_range`` where it is unset; LOCALHOST in the
  shipped configs), and Fast DDS's profile with the shared-memory transport off
  (:mod:`.rclpy_env`): a daemon killed with SIGKILL leaves nothing in /dev/shm.
- One context of the daemon process's own (the control side's driver, if rclpy too, has its
  own in its process), no signal handlers (the daemon keeps its own), no rosout, no parameter
  services: the node has the four topics only.
- :meth:`publish` runs in the caller's thread (the viewing thread: rclpy's timers reach about
  27 Hz of 100 here, docs/viewing.md); a thread of this stage spins a SingleThreadedExecutor for
  the Path subscription, whose callback only hands the Path to the intake.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Sequence

import numpy as np

from ..errors import AmsipError
from ..schema.job import MAX_WAYPOINTS
from .base import StageBase
from .path_job import PathIntake
from .rclpy_env import RCL_ARGS, import_rclpy, prepare
from .topics import hand_pose_topic, job_state_topic, joint_states_topic, path_topic

log = logging.getLogger("amsipd.ros2")

QOS_DEPTH = 10  # reliable, volatile, keep last 10: rclpy's default profile (and our zenoh one)
SPIN_TIMEOUT_S = 0.1  # the executor's wait, so that close() is seen within it


class RclpyStage(StageBase):
    """An rclpy node with the daemon's topics. Arguments as :class:`.publisher.Ros2Publisher`'s;
    ``domain_id`` None: the environment's ROS_DOMAIN_ID; ``discovery_range``: the
    ROS_AUTOMATIC_DISCOVERY_RANGE to set where the environment has none (None: leave it).
    Raises ConfigError (no rclpy; a bad name or domain), AmsipError (the RMW refused)."""

    def __init__(self, robot_id: str, joint_names: Sequence[str], *, domain_id: int | None = 0,
                 discovery_range: str | None = "localhost", node_name: str = "amsipd",
                 frame_id: str = "world", intake: PathIntake | None = None):
        self.env = prepare(domain_id, discovery_range)
        rclpy = import_rclpy()
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self._types = (JointState, PoseStamped, String)
        self.joint_names = [str(j) for j in joint_names]
        self.frame_id = frame_id
        super().__init__(intake)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.context = rclpy.context.Context()
        self.node = self.executor = None
        try:
            rclpy.init(args=RCL_ARGS, context=self.context, domain_id=self.env.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.node.Node(node_name, context=self.context, enable_rosout=False,
                                        start_parameter_services=False)
            qos = QoSProfile(depth=QOS_DEPTH)
            self.topics = {"joint_states": joint_states_topic(robot_id),
                           "hand_pose": hand_pose_topic(robot_id),
                           "job_state": job_state_topic(robot_id)}
            self.pubs = {"joint_states": self.node.create_publisher(
                             JointState, self.topics["joint_states"], qos),
                         "hand_pose": self.node.create_publisher(
                             PoseStamped, self.topics["hand_pose"], qos),
                         "job_state": self.node.create_publisher(
                             String, self.topics["job_state"], qos)}
            if intake is not None:
                self.topics["path"] = path_topic(robot_id)
                self.node.create_subscription(Path, self.topics["path"], self._on_path, qos)
                self.executor = SingleThreadedExecutor(context=self.context)
                self.executor.add_node(self.node)
                self._thread = threading.Thread(target=self._spin, name="ros2-rclpy",
                                                daemon=True)
                self._thread.start()
        except Exception as e:
            self.close()
            if isinstance(e, AmsipError):
                raise
            raise AmsipError(f"ros2: the rclpy node {node_name!r} did not start on "
                             f"{self.env.rmw} (domain {self.env.domain_id}): "
                             f"{type(e).__name__}: {e}") from None
        log.info("ros2: rclpy node %s on %s, domain %d, discovery %s%s", node_name, self.env.rmw,
                 self.env.domain_id, self.env.discovery_range,
                 f" (Fast DDS profile {self.env.profile})" if self.env.profile else "")

    # -- the subscription ---------------------------------------------------------------------
    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
            except Exception as e:  # the context shut down under us, or a bug: the spin ends
                if not self._stop.is_set():
                    self._error(f"executor: {type(e).__name__}: {e}")
                    time.sleep(SPIN_TIMEOUT_S)
                if not self.context.ok():
                    return

    def _on_path(self, msg) -> None:  # the executor's thread: hand over, never raise
        try:
            poses = msg.poses
            if len(poses) > MAX_WAYPOINTS:  # refused before a long loop over them
                return self.intake.too_many(len(poses))
            stamps = [p.header.stamp.sec * 1_000_000_000 + p.header.stamp.nanosec for p in poses]
            pos = [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses]
            quat = [(p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                     p.pose.orientation.w) for p in poses]
            self.intake.take(np.asarray(stamps, np.int64).reshape(-1),
                             np.asarray(pos, float).reshape(-1, 3),
                             np.asarray(quat, float).reshape(-1, 4), msg.header.frame_id,
                             tuple(p.header.frame_id for p in poses))
        except Exception as e:
            self._error(f"path: {type(e).__name__}: {e}")

    # -- publishing ---------------------------------------------------------------------------
    def _header(self, msg, stamp_ns: int) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        msg.header.frame_id = self.frame_id

    def answer(self, text: str) -> None:
        """One ``std_msgs/msg/String`` on job_state (a Path's answer); never raises."""
        if self.closed:
            return
        try:
            self.pubs["job_state"].publish(self._types[2](data=text))
        except Exception as e:
            self._error(f"job_state: {type(e).__name__}: {e}")

    def publish(self, q, qdot, hand_m, hand_orientation_xyzw=(0.0, 0.0, 0.0, 1.0),
                stamp_ns: int | None = None, job=None) -> None:
        """As :meth:`.publisher.Ros2Publisher.publish`; never raises (errors are counted)."""
        if self.closed:
            return
        JointState, PoseStamped, String = self._types
        try:
            now = time.time_ns() if stamp_ns is None else int(stamp_ns)
            js = JointState()
            self._header(js, now)
            js.name = self.joint_names
            js.position = np.asarray(q, float).tolist()
            js.velocity = np.asarray(qdot, float).tolist()
            pose = PoseStamped()
            self._header(pose, now)
            p = np.zeros(3)
            h = np.asarray(hand_m, float).ravel()
            p[:h.size] = h[:3]
            o = np.asarray(hand_orientation_xyzw, float).ravel()
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p.tolist()
            (pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z,
             pose.pose.orientation.w) = o[:4].tolist()
            self.pubs["joint_states"].publish(js)
            self.pubs["hand_pose"].publish(pose)
            for text in self.feed.frame(job):
                self.pubs["job_state"].publish(String(data=text))
        except Exception as e:
            self._error(f"publish: {type(e).__name__}: {e}")

    def close(self) -> None:
        """The spin ended, the node destroyed, the context shut down; idempotent."""
        if self.closed:
            return
        self.closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2 * SPIN_TIMEOUT_S + 1.0)
        for step in (lambda: self.executor is not None and self.executor.shutdown(1.0),
                     lambda: self.node is not None and self.node.destroy_node(),
                     lambda: self.context.try_shutdown()):
            try:
                step()
            except Exception as e:
                log.debug("ros2: closing the rclpy node: %s", e)
