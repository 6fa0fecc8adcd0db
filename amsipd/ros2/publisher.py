"""ROS 2 topics over rmw_zenoh from an open Zenoh session: a node, a ``sensor_msgs/msg/JointState``
publisher on ``/amsip/<robot>/joint_states``, a ``geometry_msgs/msg/PoseStamped`` publisher on
``/amsip/<robot>/hand_pose``, a ``std_msgs/msg/String`` publisher on ``/amsip/<robot>/job_state``
and, given a :class:`.path_job.PathIntake`, a ``nav_msgs/msg/Path`` subscription on
``/amsip/<robot>/path`` (:mod:`.topics`), in the wire form of :mod:`ros2_zenoh` (key
expressions, liveliness tokens, CDR and the attachment rmw_zenoh subscribers require). The
subscription's callback runs in Zenoh's thread and only hands the payload to the intake (whose
job submission queues it for the job thread).

Where it stands in the rmw_zenoh network (rmw_zenoh's docs/design.md, "Brief overview"): rmw_zenoh's
nodes are peers that learn of each other through the router's gossip and then connect to each
other directly; a peer with gossip off (as every amsipd session is, :mod:`amsipd.schema.network`)
is never reached, though the router holds its tokens. With a ``router`` (rmw_zenohd) the
publisher therefore opens a session of its own, a *client* of the router, which routes its
samples and tokens to the ROS 2 nodes; the session connects to that one loopback endpoint only,
listens nowhere, and is closed by :meth:`Ros2Publisher.close`. Without a router it declares on
the caller's session (the daemon's telemetry session) and leaves it open. Call :meth:`publish`
from the frame loop, never from the control thread.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

import ros2_zenoh as R
from ros2_zenoh import entity_gid

from ..errors import AmsipError, ConfigError
from ..schema.network import ALLOWED_ENDPOINTS, endpoint_problem, session_config
from .base import StageBase
from .path_job import PathIntake
from .topics import hand_pose_topic, job_state_topic, joint_states_topic, path_topic

log = logging.getLogger("amsipd.ros2")



@dataclass(frozen=True)
class Ros2Topic:
    """One declared topic: its data key expression, its liveliness token and its GID."""

    topic: str
    type_name: str
    keyexpr: str
    token: str
    gid: bytes


def open_client_session(router: str):
    """A Zenoh session in client mode of rmw_zenohd at ``router`` (a loopback endpoint; checked
    here again: ConfigError naming ``telemetry.ros2.router``), multicast scouting and gossip off,
    listening nowhere. Raises AmsipError when the router cannot be reached."""
    import zenoh

    why = endpoint_problem(router, listen=False)
    if why is not None:
        raise ConfigError([f"<telemetry.ros2>: router: {why} (allowed: {ALLOWED_ENDPOINTS})"])
    try:
        return zenoh.open(session_config("client", [], [router]))
    except Exception as e:
        raise AmsipError(f"ros2: cannot connect to rmw_zenohd at {router} (telemetry.ros2.router):"
                         f" {e}; start the router first (docs/viewing.md, ROS 2)") from None


class Ros2Publisher(StageBase):
    """A ROS 2 node with the two publishers, on ``session`` (a :class:`zenoh.Session`).

    :param session: an open Zenoh session (shared; not closed here), used when ``router`` is None.
    :param router: rmw_zenohd's endpoint (``tcp/127.0.0.1:PORT``): the publisher's own client
        session connects there (None: declare on ``session``).
    :param robot_id: the daemon's robot id (``-`` becomes ``_`` in the ROS names).
    :param joint_names: the arm's joint names, in order.
    :param domain_id: ``ROS_DOMAIN_ID`` (0..232).
    :param node_name: the ROS node's name (namespace ``/``).
    :param frame_id: ``header.frame_id`` of both messages.
    :param qos: the publishers' QoS as the liveliness token announces it (default: reliable,
        volatile, keep last 10); samples are put with congestion control DROP either way, as
        rmw_zenoh does for KEEP_LAST.
    :param node_id: the node's id within the session (entity ids follow it); unique per session.
    :param intake: takes the Paths of ``/amsip/<robot>/path`` (None: no subscription).
    Raises ConfigError for a bad name or domain, AmsipError if Zenoh refuses a declaration.
    """

    def __init__(self, session: Any, robot_id: str, joint_names: Sequence[str], *,
                 domain_id: int = 0, node_name: str = "amsipd", frame_id: str = "world",
                 qos: R.Qos = R.Qos(), node_id: int = 0, router: str | None = None,
                 intake: PathIntake | None = None):
        import zenoh

        if not isinstance(domain_id, int) or not 0 <= domain_id <= 232:
            raise ConfigError([f"<telemetry.ros2>: domain_id: {domain_id!r} "
                               f"(allowed: an integer 0..232)"])
        if not isinstance(node_name, str) or not R.is_ros_token(node_name):
            raise ConfigError([f"<telemetry.ros2>: node_name: {node_name!r} is not a ROS node "
                               f"name (allowed: letters, digits and _, not starting with a digit)"])
        self.own_session = None
        if router is not None:
            session = self.own_session = open_client_session(router)
        elif session is None:
            raise AmsipError("ros2: no Zenoh session and no telemetry.ros2.router to connect to")
        self.session = session
        self.joint_names = [str(j) for j in joint_names]
        self.frame_id = frame_id
        super().__init__(intake)
        self._lock = threading.Lock()
        self._seq = {}
        self.node = R.NodeInfo(domain_id, str(session.zid()), node_id, node_name)
        self.node_token = R.node_token(self.node)
        self.topics: dict[str, Ros2Topic] = {}
        self._decl: list[Any] = []
        self._pubs: dict[str, Any] = {}
        specs = {"joint_states": (joint_states_topic(robot_id), R.JOINT_STATE),
                 "hand_pose": (hand_pose_topic(robot_id), R.POSE_STAMPED),
                 "job_state": (job_state_topic(robot_id), R.STRING)}
        try:
            self._decl.append(session.liveliness().declare_token(self.node_token))
            for k, (name, (topic, type_name)) in enumerate(specs.items(), start=1):
                token = R.entity_token(self.node, node_id + k, R.PUBLISHER, topic, type_name, qos)
                t = Ros2Topic(topic, type_name, R.topic_keyexpr(domain_id, topic, type_name),
                              token, entity_gid(token))
                reliable = qos.reliability != R.RELIABILITY_BEST_EFFORT
                pub = session.declare_publisher(
                    t.keyexpr, congestion_control=zenoh.CongestionControl.DROP,
                    reliability=(zenoh.Reliability.RELIABLE if reliable
                                 else zenoh.Reliability.BEST_EFFORT))
                self._decl.append(pub)
                self._decl.append(session.liveliness().declare_token(token))
                self.topics[name], self._pubs[name], self._seq[name] = t, pub, 1
            if intake is not None:
                self._subscribe(node_id + len(specs) + 1, path_topic(robot_id), qos)
        except Exception as e:
            self.close()
            raise AmsipError(f"ros2: cannot declare the ROS 2 node {node_name!r} on the Zenoh "
                             f"session: {e}") from None

    def _subscribe(self, entity_id: int, topic: str, qos: R.Qos) -> None:
        token = R.entity_token(self.node, entity_id, R.SUBSCRIPTION, topic, R.PATH, qos)
        t = Ros2Topic(topic, R.PATH, R.topic_keyexpr(self.node.domain_id, topic, R.PATH), token,
                      entity_gid(token))
        intake = self.intake

        def on_path(sample) -> None:  # Zenoh's thread: hand over, never raise
            try:
                intake.take_cdr(sample.payload.to_bytes())
            except Exception as e:
                self._error(f"path: {e}")

        self._decl.append(self.session.declare_subscriber(t.keyexpr, on_path))
        self._decl.append(self.session.liveliness().declare_token(token))
        self.topics["path"] = t

    def answer(self, text: str) -> None:
        """One ``std_msgs/msg/String`` on job_state (a Path's answer); never raises."""
        if self.closed:
            return
        try:
            self._put("job_state", R.cdr_string(text), time.time_ns())
        except Exception as e:
            self._error(f"job_state: {e}")

    def publish(self, q, qdot, hand_m, hand_orientation_xyzw=(0.0, 0.0, 0.0, 1.0),
                stamp_ns: int | None = None, job=None) -> None:
        """Put one JointState (position q rad, velocity qdot rad/s), one PoseStamped (the
        hand, the TCP, at ``hand_m``, 2 or 3 coordinates, turned by the unit quaternion
        ``hand_orientation_xyzw``) and the job topic's JSON (``job``, a JobStatus; None: the
        idle status) on job_state; never raises (errors are counted)."""
        if self.closed:
            return
        try:
            now = time.time_ns() if stamp_ns is None else int(stamp_ns)
            js = R.cdr_joint_state(now, self.frame_id, self.joint_names, np.asarray(q, float),
                                   np.asarray(qdot, float))
            pose = R.cdr_pose_stamped(now, self.frame_id, hand_m, hand_orientation_xyzw)
            self._put("joint_states", js, now)
            self._put("hand_pose", pose, now)
            for text in self.feed.frame(job):
                self._put("job_state", R.cdr_string(text), now)
        except Exception as e:
            self._error(f"publish: {e}")

    def _put(self, name: str, payload: bytes, stamp_ns: int) -> None:
        with self._lock:
            seq = self._seq[name]
            self._seq[name] = seq + 1
        att = R.encode_attachment(seq, stamp_ns, self.topics[name].gid)
        self._pubs[name].put(payload, attachment=att)

    def close(self) -> None:
        """Undeclare the publishers and tokens (the session stays open); idempotent."""
        if self.closed:
            return
        self.closed = True
        decl, self._decl, self._pubs = self._decl, [], {}
        for obj in reversed(decl):
            try:
                obj.undeclare()
            except Exception:
                pass
        own, self.own_session = self.own_session, None
        if own is not None:
            try:
                own.close()
            except Exception:
                pass
