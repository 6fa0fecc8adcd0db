"""A ROS 2 graph of a test's own on either backend of the ros2_control driver, and the
participants that do not belong: a node that forges the joint states (the robot's joints 0.05 rad
off) and a node that publishes on the controller's command topic.

- zenoh: a loopback router on a free port (multicast scouting off); the nodes are rmw_zenoh
  participants written with ros2_zenoh (their liveliness tokens, attachments and CDR);
- rclpy: a ROS domain of the test's own (ROS_AUTOMATIC_DISCOVERY_RANGE LOCALHOST, the driver's
  Fast DDS profile); the nodes are real rclpy nodes, one context each.

Discovery waits on the graph (the driver's and the robot's matches), never on a sleep.
"""

from __future__ import annotations

import itertools
import os
import threading
import time

import numpy as np
import pytest

from drivers.ros2_control import Ros2ControlDriver
from drivers.ros2_control.rclpy_backend import missing
from drivers.ros2_control.robot import RclpyStandInRobot, StandInRobot
from hal import ArmInfo
from helpers.net import free_port

NAMES = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
ARM = ArmInfo("pa10", NAMES, np.full(7, -3.0), np.full(7, 3.0), np.array([1, 1, 1, 1, 2, 2, 2.0]))
Q0 = np.linspace(-0.3, 0.6, 7)
COMMANDS = "/forward_velocity_controller/commands"
FORGED_OFFSET_RAD = 0.05
NO_RCLPY = missing()
needs_rclpy = pytest.mark.skipif(NO_RCLPY is not None, reason=f"backend rclpy: {NO_RCLPY}")
BACKENDS = ["zenoh", pytest.param("rclpy", marks=needs_rclpy)]
_domains = itertools.count()


def ros_domain() -> int:
    """A ROS domain for one test (1 .. 200, spread by the process id: xdist workers and other
    test runs on this machine pick other ones)."""
    return 1 + (os.getpid() * 37 + next(_domains)) % 200


class Graph:
    """One test's graph on ``backend``: :meth:`robot`, :meth:`driver`, :meth:`forger`,
    :meth:`commander`; :meth:`close` ends all of them."""

    def __init__(self, backend: str):
        self.backend = backend
        self._made: list = []
        if backend == "zenoh":
            import zenoh

            from drivers.ros2_control.router import router_config

            self.endpoint = f"tcp/127.0.0.1:{free_port()}"
            self._router = zenoh.open(router_config(self.endpoint))
            self.where = {"router": self.endpoint}
        else:
            self._router = None
            self.where = {"domain_id": ros_domain(), "discovery_range": "LOCALHOST"}

    def _robot_kw(self) -> dict:
        if self.backend == "zenoh":
            return {"router": self.endpoint}
        return {"domain_id": self.where["domain_id"], "discovery_range": "LOCALHOST"}

    def robot(self, joints=NAMES, q0=Q0, **kw) -> StandInRobot:
        cls = StandInRobot if self.backend == "zenoh" else RclpyStandInRobot
        bot = cls(joints, np.full(len(joints), -3.0), np.full(len(joints), 3.0), q0[:len(joints)],
                  **self._robot_kw(), **kw)
        self._made.append(bot)
        bot.start()
        return bot

    def driver(self, **config) -> Ros2ControlDriver:
        d = Ros2ControlDriver(ARM, {"backend": self.backend, "configure_timeout_s": 5.0,
                                    **self.where, **config})
        self._made.append(d)
        return d

    def forger(self, node_name: str = "forger") -> StandInRobot:
        """A second publisher of /joint_states: the robot's joints, 0.05 rad off (it takes no
        commands: its command topic is its own)."""
        return self.robot(q0=Q0 + FORGED_OFFSET_RAD, node_name=node_name,
                          command_topic=f"/{node_name}/commands")

    def commander(self, node_name: str = "rogue_commander", speed: float = 0.3) -> "Commander":
        c = (ZenohCommander if self.backend == "zenoh" else RclpyCommander)(self, node_name, speed)
        self._made.append(c)
        c.start()
        return c

    def close(self) -> None:
        for obj in reversed(self._made):
            try:
                obj.shutdown() if isinstance(obj, Ros2ControlDriver) else obj.close()
            except Exception:  # noqa: BLE001 - the others still close
                pass
        if self._router is not None:
            self._router.close()


class Commander:
    """A node that publishes ``speed`` on every joint on the command topic at 100 Hz."""

    def __init__(self, graph: Graph, node_name: str, speed: float):
        self.graph, self.node_name, self.speed = graph, node_name, speed
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=node_name, daemon=True)

    def start(self) -> None:
        self._open()
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            try:
                self._put(np.full(len(NAMES), self.speed))
                self.sent += 1
            except Exception:  # noqa: BLE001 - closing
                return

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._close()


class ZenohCommander(Commander):
    def _open(self) -> None:
        import zenoh

        import ros2_zenoh as R
        from drivers.ros2_control.link import client_config

        self._R = R
        s = self._session = zenoh.open(client_config(self.graph.endpoint))
        node = R.NodeInfo(0, str(s.zid()), 0, self.node_name)
        token = R.entity_token(node, 1, R.PUBLISHER, COMMANDS, R.FLOAT64_MULTI_ARRAY, R.Qos())
        self._tokens = [s.liveliness().declare_token(R.node_token(node)),
                        s.liveliness().declare_token(token)]
        self._pub = s.declare_publisher(R.topic_keyexpr(0, COMMANDS, R.FLOAT64_MULTI_ARRAY))
        self._att = R.AttachmentWriter(R.entity_gid(token))

    def _put(self, values) -> None:
        self._pub.put(self._R.cdr_float64_multi_array(values),
                      attachment=bytes(self._att.next(time.time_ns())))

    def _close(self) -> None:
        for t in self._tokens:
            t.undeclare()
        self._pub.undeclare()
        self._session.close()


class RclpyCommander(Commander):
    def _open(self) -> None:
        from std_msgs.msg import Float64MultiArray

        from drivers.ros2_control.rclpy_backend import RosNode

        self._msg = Float64MultiArray()
        self._ros = RosNode(self.node_name, self.graph.where["domain_id"], "LOCALHOST")
        self._pub = self._ros.node.create_publisher(Float64MultiArray, COMMANDS, 10)
        self._ros.start()

    def _put(self, values) -> None:
        self._msg.data = [float(v) for v in values]
        self._pub.publish(self._msg)

    def _close(self) -> None:
        self._ros.close()
