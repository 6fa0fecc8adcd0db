"""The ros2_control driver's rmw_zenoh backend: a Zenoh client session of the ROS 2 host's router
(rmw_zenohd) through :mod:`ros2_zenoh`'s wire code, no ROS 2 install. The ROS graph is the
routers' liveliness tokens (rmw_zenoh's design.md, "Graph Cache"): the tokens of the publishers
of the two topics are kept here, each with its node's name and its GID (the XXH3-128 of the
token, which every sample's attachment repeats), so that a participant that does not belong is
named by its node."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


import ros2_zenoh as R
from hal import CommunicationTimeout, DriverFault

from .link import client_config

SUBSCRIPTION_ID, PUBLISHER_ID = 1, 2  # entity ids in the driver's node (the node is 0)
NO_ATTACHMENT = b""  # the GID of a sample without an rmw_zenoh attachment (no rmw_zenoh publisher)


def _demangle(part: str) -> str:
    return part.replace("%", "/")


def publisher_of(token: str) -> tuple[str, str, bytes] | None:
    """(topic, fully qualified node name, GID) of a publisher's liveliness token, else None."""
    parts = token.split("/")
    if len(parts) < 13 or parts[0] != R.ADMIN_SPACE or parts[5] != R.PUBLISHER:
        return None
    ns, node = _demangle(parts[7]), _demangle(parts[8])
    return _demangle(parts[9]), ns.rstrip("/") + "/" + node, R.entity_gid(token)


class ZenohLink:
    """The driver's node on rmw_zenoh. ``on_state(stamp_ns, names, pos, vel, gid)`` gets every
    JointState; ``on_graph()`` is called (on Zenoh's thread) whenever a publisher of either
    topic appears or goes; ``on_command_sample(gid)`` for every sample on the command topic
    (its GID from the attachment, ``NO_ATTACHMENT`` without one): the driver's own come back
    to it, anyone else's are an intruder's, even without a token in the graph."""

    def __init__(self, name: str, router: str, domain_id: int, node_name: str,
                 joint_states_topic: str, command_topic: str, n_command: int,
                 on_state: Callable, on_graph: Callable[[], None],
                 on_command_sample: Callable[[bytes], None]):
        self.name, self.router, self.domain_id, self.node_name = name, router, domain_id, node_name
        self.joint_states_topic, self.command_topic = joint_states_topic, command_topic
        self.where = f"the router at {router}"
        self._on_state, self._on_graph, self._on_command_sample = on_state, on_graph, on_command_sample
        self._writer = R.Float64MultiArrayWriter(n_command)
        self.data = self._writer.data  # write the command here, then send()
        self._session = None
        self._pub = None
        self._attachment: R.AttachmentWriter | None = None
        self._declared: list = []
        self._tokens: dict[str, tuple[str, str, bytes]] = {}  # token -> (topic, node, gid)
        self._tokens_lock = threading.Lock()
        self.own_gid = b""

    def open(self) -> None:
        import zenoh

        try:
            self._session = zenoh.open(client_config(self.router))
        except Exception as e:
            raise CommunicationTimeout(self.name, f"the router at {self.router} "
                                       f"(driver.config.router) did not answer: {e}",
                                       "start rmw_zenohd (or amsipd-zenoh-router) there first") from None
        s = self._session
        node = R.NodeInfo(self.domain_id, str(s.zid()), 0, self.node_name)
        sub_token = R.entity_token(node, SUBSCRIPTION_ID, R.SUBSCRIPTION, self.joint_states_topic,
                                   R.JOINT_STATE, R.Qos())
        pub_token = R.entity_token(node, PUBLISHER_ID, R.PUBLISHER, self.command_topic,
                                   R.FLOAT64_MULTI_ARRAY, R.Qos())
        self.own_gid = R.entity_gid(pub_token)
        # any type hash: a robot on a ROS 2 without type hashes (Humble) or another release
        states_key = R.topic_keyexpr(self.domain_id, self.joint_states_topic, R.JOINT_STATE, "*")
        command_key = R.topic_keyexpr(self.domain_id, self.command_topic, R.FLOAT64_MULTI_ARRAY, "*")
        self._declared = [
            s.liveliness().declare_subscriber(f"{R.ADMIN_SPACE}/{self.domain_id}/**", self._on_token,
                                              history=True),
            s.liveliness().declare_token(R.node_token(node)),
            s.declare_subscriber(states_key, self._on_sample),
            s.declare_subscriber(command_key, self._on_command),
            s.liveliness().declare_token(sub_token)]
        self._pub = s.declare_publisher(
            R.topic_keyexpr(self.domain_id, self.command_topic, R.FLOAT64_MULTI_ARRAY),
            congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE,
            express=True)
        self._declared += [self._pub, s.liveliness().declare_token(pub_token)]
        self._attachment = R.AttachmentWriter(self.own_gid)

    # ------------------------------------------------------------------ the graph

    def _on_token(self, sample) -> None:
        import zenoh

        key = str(sample.key_expr)
        pub = publisher_of(key)
        if pub is None or pub[0] not in (self.joint_states_topic, self.command_topic):
            return
        with self._tokens_lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._tokens.pop(key, None)
            else:
                self._tokens[key] = pub
        self._on_graph()

    def publishers(self, topic: str) -> list[tuple[str, bytes]]:
        """(node, GID) of each publisher of ``topic`` that the graph lists."""
        with self._tokens_lock:
            return [(node, gid) for t, node, gid in self._tokens.values() if t == topic]

    # ------------------------------------------------------------------ samples

    @staticmethod
    def _gid(sample) -> bytes:
        att = sample.attachment
        if att is None:
            return NO_ATTACHMENT
        try:
            return R.decode_attachment(att.to_bytes())[2]
        except ValueError:
            return NO_ATTACHMENT

    def _on_sample(self, sample) -> None:
        """Zenoh's callback: a JointState; never raises (a malformed one goes as None)."""
        gid = self._gid(sample)
        try:
            stamp, _, names, pos, vel, _ = R.read_joint_state(sample.payload.to_bytes())
        except Exception:  # noqa: BLE001 - a malformed sample is counted, never raised
            self._on_state(None, None, None, None, gid)
            return
        self._on_state(stamp, names, pos, vel, gid)

    def _on_command(self, sample) -> None:
        self._on_command_sample(self._gid(sample))

    def send(self) -> None:
        try:
            self._pub.put(self._writer.buf, attachment=self._attachment.next(time.time_ns()))
        except Exception as e:
            raise DriverFault(self.name, f"sending on {self.command_topic} failed: {e}",
                              f"check the router at {self.router}") from None

    @property
    def is_open(self) -> bool:
        return self._pub is not None

    def close(self) -> None:
        declared, self._declared, self._pub = self._declared, [], None
        for obj in reversed(declared):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - the session is closed next anyway
                pass
        session, self._session = self._session, None
        if session is not None:
            session.close()
