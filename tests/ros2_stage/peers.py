"""The other side of the daemon's ROS 2 topics, one per backend: a real rclpy node (its own
context, a SingleThreadedExecutor in a thread) and an rmw_zenoh participant written with the
project's wire code (:mod:`ros2_zenoh`) on a Zenoh session of the test's. Each subscribes to
``joint_states`` and ``job_state``, publishes ``nav_msgs/msg/Path`` on ``path``, and waits on
the graph (a match), never on a sleep."""

from __future__ import annotations

import json
import threading
import time

import numpy as np

import ros2_zenoh as R
from amsipd.ros2 import topics
from helpers.net import wait_for


class Received:
    """What a peer got: joint states as (receipt s, names, positions), job_state payloads as
    (receipt s, dict)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.joints: list[tuple[float, tuple, np.ndarray]] = []
        self.states: list[tuple[float, dict]] = []
        self.poses: list[float] = []  # receipt times of hand_pose

    def joint(self, names, position) -> None:
        with self.lock:
            self.joints.append((time.monotonic(), tuple(names), np.asarray(position, float)))

    def pose(self) -> None:
        with self.lock:
            self.poses.append(time.monotonic())

    def state(self, text: str) -> None:
        with self.lock:
            self.states.append((time.monotonic(), json.loads(text)))

    def answers(self) -> list[dict]:
        """The Paths' answers (a SubmitReply each) among the job_state payloads."""
        with self.lock:
            return [s for _, s in self.states if "accepted" in s]

    def jobs(self) -> list[dict]:
        with self.lock:
            return [s for _, s in self.states if "state" in s]


class RclpyPeer:
    """An rclpy node of the test process (its own context; the environment's domain)."""

    def __init__(self, robot_id: str, name: str = "amsipd_test_peer"):
        from amsipd.ros2.rclpy_env import RCL_ARGS, import_rclpy, prepare

        prepare(None, "localhost")  # the domain from ROS_DOMAIN_ID, Fast DDS without shm
        rclpy = import_rclpy()
        from nav_msgs.msg import Path
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self.got = Received()
        self.topics = {k: getattr(topics, f"{k}_topic")(robot_id)
                       for k in ("joint_states", "hand_pose", "job_state", "path")}
        self.ctx = rclpy.context.Context()
        rclpy.init(args=RCL_ARGS, context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.node.Node(name, context=self.ctx, enable_rosout=False,
                                    start_parameter_services=False)
        qos = QoSProfile(depth=10)
        self.node.create_subscription(JointState, self.topics["joint_states"],
                                      lambda m: self.got.joint(m.name, m.position), qos)
        from geometry_msgs.msg import PoseStamped

        self.node.create_subscription(PoseStamped, self.topics["hand_pose"],
                                      lambda m: self.got.pose(), qos)
        self.node.create_subscription(String, self.topics["job_state"],
                                      lambda m: self.got.state(m.data), qos)
        self.path_pub = self.node.create_publisher(Path, self.topics["path"], qos)
        self._Path = Path
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _spin(self):
        while not self._stop.is_set():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:
                return

    def matched(self) -> bool:
        """The daemon's node is in the graph: it publishes joint_states and job_state, and
        subscribes to path (our publisher's match)."""
        n = self.node
        return (n.count_publishers(self.topics["joint_states"]) >= 1
                and n.count_publishers(self.topics["job_state"]) >= 1
                and self.path_pub.get_subscription_count() >= 1)

    def names_and_types(self) -> dict[str, list[str]]:
        return dict(self.node.get_topic_names_and_types())

    def publish_path(self, stamps_ns, positions, quats, frame_id: str = "world") -> None:
        from geometry_msgs.msg import PoseStamped

        msg = self._Path()
        msg.header.frame_id = frame_id
        for t, p, q in zip(stamps_ns, positions, quats):
            ps = PoseStamped()
            ps.header.stamp.sec, ps.header.stamp.nanosec = divmod(int(t), 1_000_000_000)
            p = [float(v) for v in p] + [0.0] * (3 - len(p))
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = p
            (ps.pose.orientation.x, ps.pose.orientation.y, ps.pose.orientation.z,
             ps.pose.orientation.w) = [float(v) for v in q]
            msg.poses.append(ps)
        self.path_pub.publish(msg)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.ex.shutdown(1.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


class ZenohPeer:
    """An rmw_zenoh participant of the project's wire code: a peer session on ``endpoint``."""

    def __init__(self, endpoint: str, robot_id: str, domain_id: int):
        import zenoh

        from amsipd.schema.network import session_config

        self.got = Received()
        self.session = zenoh.open(session_config("peer", [], [endpoint]))
        self.domain = domain_id
        self.topics = {k: getattr(topics, f"{k}_topic")(robot_id)
                       for k in ("joint_states", "hand_pose", "job_state", "path")}
        self.tokens: set[str] = set()
        self._lock = threading.Lock()
        self._decl = []
        node = R.NodeInfo(domain_id, str(self.session.zid()), 0, "amsipd_test_peer")
        qos = R.Qos()
        self.path_key = R.topic_keyexpr(domain_id, self.topics["path"], R.PATH)
        ptoken = R.entity_token(node, 1, R.PUBLISHER, self.topics["path"], R.PATH, qos)
        self.gid = R.entity_gid(ptoken)
        self.seq = 0
        self._decl.append(self.session.liveliness().declare_subscriber(
            f"@ros2_lv/{domain_id}/**", self._on_token, history=True))
        self._decl.append(self.session.declare_subscriber(
            R.topic_keyexpr(domain_id, self.topics["joint_states"], R.JOINT_STATE),
            lambda s: self.got.joint(*R.read_joint_state(s.payload.to_bytes())[2:4])))
        self._decl.append(self.session.declare_subscriber(
            R.topic_keyexpr(domain_id, self.topics["hand_pose"], R.POSE_STAMPED),
            lambda s: self.got.pose()))
        self._decl.append(self.session.declare_subscriber(
            R.topic_keyexpr(domain_id, self.topics["job_state"], R.STRING),
            lambda s: self.got.state(R.read_string(s.payload.to_bytes()))))
        self.pub = self.session.declare_publisher(self.path_key)
        self._decl.append(self.pub)
        for tok in (R.node_token(node), ptoken):
            self._decl.append(self.session.liveliness().declare_token(tok))

    def _on_token(self, s) -> None:
        with self._lock:
            k = str(s.key_expr)
            if str(s.kind) == "SampleKind.DELETE":
                self.tokens.discard(k)
            else:
                self.tokens.add(k)

    def matched(self) -> bool:
        """The daemon's Path subscription and its joint_states publisher are in the graph
        (their liveliness tokens)."""
        path = R.mangle(self.topics["path"])
        js = R.mangle(self.topics["joint_states"])
        with self._lock:
            toks = list(self.tokens)
        return any("/MS/" in t and f"/{path}/" in t for t in toks) and \
            any("/MP/" in t and f"/{js}/" in t and "amsipd_test_peer" not in t for t in toks)

    def publish_path(self, stamps_ns, positions, quats, frame_id: str = "world") -> None:
        poses = [(int(t), "", (list(p) + [0.0] * 3)[:3], q)
                 for t, p, q in zip(stamps_ns, positions, quats)]
        self.seq += 1
        self.pub.put(R.cdr_path(time.time_ns(), frame_id, poses),
                     attachment=R.encode_attachment(self.seq, time.time_ns(), self.gid))

    def close(self) -> None:
        for d in reversed(self._decl):
            try:
                d.undeclare()
            except Exception:
                pass
        self.session.close()


def wait_matched(peer, timeout_s: float = 30.0) -> bool:
    return wait_for(peer.matched, timeout_s, step_s=0.02)
