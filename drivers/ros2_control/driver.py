"""The ``ros2_control`` arm driver: a ros2_control robot driven through a
``JointGroupVelocityController`` over rmw_zenoh. It reads ``sensor_msgs/msg/JointState`` on
``joint_states_topic`` (the robot's ``joint_state_broadcaster``), matched by joint name, and
writes ``std_msgs/msg/Float64MultiArray`` on ``command_topic`` in the controller's joint order
(``command_joints``), one per write(), on a Zenoh session that is a client of the router
(rmw_zenohd). The wire form is :mod:`ros2_zenoh`'s; the contract is hal's.

A JointGroupVelocityController keeps its last command forever: every stop, deactivation and
fault sends zeros first.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

import ros2_zenoh as R
from hal import (
    STATUS_VELOCITY_LIMIT,
    VELOCITY_TOLERANCE,
    ArmDescription,
    ArmDriver,
    CommunicationTimeout,
    DriverConfigError,
    DriverFault,
    Lifecycle,
    LimitFault,
    check_keys,
)

from .link import DEFAULT_ROUTER, LOOPBACK_FORMS, client_config, router_problem, topic_problem

log = logging.getLogger("amsipd.drivers.ros2_control")

SUBSCRIPTION_ID, PUBLISHER_ID = 1, 2  # entity ids in the driver's node (the node is 0)

ALLOWED = {
    "router": f"the rmw_zenohd endpoint to connect to, on the loopback ({LOOPBACK_FORMS}); "
              f"default {DEFAULT_ROUTER}",
    "domain_id": "ROS_DOMAIN_ID, an integer 0 .. 232; default 0",
    "joint_states_topic": "the robot's sensor_msgs/msg/JointState topic; default /joint_states",
    "command_topic": "the JointGroupVelocityController's std_msgs/msg/Float64MultiArray topic; "
                     "default /forward_velocity_controller/commands",
    "command_joints": "the controller's joints in its order (its `joints` parameter): every arm "
                      "joint once, and any other joint of the controller (sent 0); default the "
                      "arm's joint names in order",
    "state_timeout_s": "a number > 0 (s): a joint state older than this is a fault; default 0.2",
    "configure_timeout_s": "a number > 0 (s): how long configure() waits for a joint state with "
                           "every arm joint; default 5",
    "node_name": "the driver's ROS node name (letters, digits, _); default amsipd_ros2_control",
    "sim": "a mapping for amsipd-ros2-robot, the stand-in robot (ignored by the driver)",
}


class Ros2ControlDriver(ArmDriver):
    """A ros2_control robot over rmw_zenoh.

    configure(): opens a Zenoh client session of ``router``, declares a ROS node with a
    JointState subscription and a Float64MultiArray publisher (their rmw_zenoh liveliness
    tokens, so that ``ros2 node info`` and ``ros2 topic info`` show them), and waits up to
    ``configure_timeout_s`` for a joint state that lists every arm joint; fails naming the
    joints the robot does not list (and those it does). activate(): sends zeros, then write()
    sends each command. read(): the newest joint state (``t_s`` its receive time on the
    monotonic clock); one older than ``state_timeout_s`` is a CommunicationTimeout. A state
    without velocities gets them from the difference of the last two positions.
    Faults (then zeros): a stale state, a command above 1.05 x a joint's velocity limit
    (LimitFault; one below it is clamped), a state that is not finite (the base class).

    Raises: DriverConfigError naming the key and the allowed values.
    """

    conformance = "drivers.ros2_control.conformance:arm_rig"  # its rig for hal.testing

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any], name: str | None = None):
        super().__init__(arm, config, name or f"ros2_control[{getattr(arm, 'name', '?')}]")
        check_keys(self.name, self.config, ALLOWED)
        self.router = self.config.get("router", DEFAULT_ROUTER)
        why = router_problem(self.router)
        if why is not None:
            raise self._bad("router", why)
        domain = self.config.get("domain_id", 0)
        if isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= 232:
            raise self._bad("domain_id", f"{domain!r}")
        self.domain_id = domain
        self.joint_states_topic = self._topic("joint_states_topic", "/joint_states")
        self.command_topic = self._topic("command_topic", "/forward_velocity_controller/commands")
        self.node_name = self.config.get("node_name", "amsipd_ros2_control")
        if not isinstance(self.node_name, str) or not R.is_ros_token(self.node_name):
            raise self._bad("node_name", f"{self.node_name!r}")
        self.command_joints = self._command_joints()
        self.state_timeout_s = self._positive("state_timeout_s", 0.2)
        self.configure_timeout_s = self._positive("configure_timeout_s", 5.0)
        self.vmax_rad_s = np.array(arm.vmax_rad_s, dtype=float)
        self._slots = np.array([self.command_joints.index(j) for j in arm.joint_names], dtype=np.intp)
        self._cmd = R.Float64MultiArrayWriter(len(self.command_joints))  # extra joints stay 0
        self._vtol = VELOCITY_TOLERANCE * self.vmax_rad_s
        self._clamped = np.zeros(arm.n)  # write()'s buffers: the control path allocates nothing
        self._over = np.zeros(arm.n, dtype=bool)
        self._session = None
        self._pub = None
        self._attachment: R.AttachmentWriter | None = None
        self._declared: list[Any] = []
        self._latest: tuple[float, np.ndarray, np.ndarray] | None = None  # replaced whole
        self._previous: tuple[int, float, np.ndarray] | None = None  # (stamp ns, t, q): velocity
        self._index: dict[tuple[str, ...], np.ndarray | None] = {}
        self._listed: tuple[str, ...] | None = None  # the joints of the newest incomplete state
        self._complete = threading.Event()
        self.counters = dict.fromkeys(("states", "incomplete", "malformed", "commands", "zeros"), 0)

    # ------------------------------------------------------------------ config

    def _bad(self, key: str, what: str) -> DriverConfigError:
        return DriverConfigError(self.name, f"{key}: {what} (allowed: {ALLOWED[key]})")

    def _topic(self, key: str, default: str) -> str:
        name = self.config.get(key, default)
        why = topic_problem(name)
        if why is not None:
            raise self._bad(key, why)
        return name

    def _positive(self, key: str, default: float) -> float:
        v = self.config.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise self._bad(key, f"{v!r}")
        return float(v)

    def _command_joints(self) -> tuple[str, ...]:
        joints = self.config.get("command_joints", list(self.arm.joint_names))
        if isinstance(joints, str) or not isinstance(joints, (list, tuple)) or \
                not all(isinstance(j, str) and j for j in joints):
            raise self._bad("command_joints", f"{joints!r} is not a list of joint names")
        twice = sorted({j for j in joints if list(joints).count(j) > 1})
        missing = [j for j in self.arm.joint_names if j not in joints]
        if twice or missing:
            raise self._bad("command_joints", "; ".join(
                ([f"{', '.join(twice)} listed twice"] if twice else [])
                + ([f"arm joint(s) {', '.join(missing)} missing (the arm: "
                    f"{', '.join(self.arm.joint_names)})"] if missing else [])))
        return tuple(joints)

    # ------------------------------------------------------------------ lifecycle hooks

    def _on_configure(self) -> None:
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
        # any type hash: a robot on a ROS 2 without type hashes (Humble) or another release
        states_key = R.topic_keyexpr(self.domain_id, self.joint_states_topic, R.JOINT_STATE, "*")
        self._declared = [s.liveliness().declare_token(R.node_token(node)),
                          s.declare_subscriber(states_key, self._on_state),
                          s.liveliness().declare_token(sub_token)]
        self._pub = s.declare_publisher(
            R.topic_keyexpr(self.domain_id, self.command_topic, R.FLOAT64_MULTI_ARRAY),
            congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE,
            express=True)
        self._declared += [self._pub, s.liveliness().declare_token(pub_token)]
        self._attachment = R.AttachmentWriter(R.entity_gid(pub_token))
        log.info("%s: node %s on the router at %s (domain %d): states %s, commands %s [%s]",
                 self.name, self.node_name, self.router, self.domain_id, self.joint_states_topic,
                 self.command_topic, ", ".join(self.command_joints))
        if self._complete.wait(self.configure_timeout_s):
            return
        where = (f"on {self.joint_states_topic} (domain {self.domain_id}) through the router at "
                 f"{self.router} within configure_timeout_s = {self.configure_timeout_s:g} s")
        listed = self._listed
        if listed is None:
            raise CommunicationTimeout(self.name, f"no sensor_msgs/msg/JointState {where}",
                                       "check that the robot (its joint_state_broadcaster) runs, "
                                       "on this domain, connected to this router")
        missing = [j for j in self.arm.joint_names if j not in listed]
        raise DriverConfigError(self.name, f"the joint states {where} never list the arm joint(s) "
                                f"{', '.join(missing) or '?'} (they list: {', '.join(listed)})",
                                "name the arm's joints as the robot does (the robot file's joint "
                                "names), or fix driver.config.joint_states_topic")

    def _on_activate(self) -> None:
        self._send_zeros()

    def _on_shutdown(self) -> None:
        declared, self._declared, self._pub = self._declared, [], None
        for obj in reversed(declared):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - the session is closed next anyway
                pass
        session, self._session = self._session, None
        if session is not None:
            session.close()

    # ------------------------------------------------------------------ the robot's states

    def _on_state(self, sample) -> None:
        """Zenoh's callback: a JointState, matched by name; never raises."""
        try:
            stamp, _, names, pos, vel, _ = R.read_joint_state(sample.payload.to_bytes())
        except Exception:  # noqa: BLE001 - a malformed sample is counted, never raised
            self.counters["malformed"] += 1
            return
        idx = self._index.get(names, False)
        if idx is False:
            if len(self._index) >= 16:  # a robot sends one list; a changing one is not cached
                self._index.clear()
            idx = self._index[names] = (
                np.array([names.index(j) for j in self.arm.joint_names], dtype=np.intp)
                if all(j in names for j in self.arm.joint_names) and len(set(names)) == len(names)
                else None)
        if idx is None or pos.size != len(names):
            self.counters["incomplete"] += 1
            self._listed = names
            return
        t = time.monotonic()
        q = pos[idx]
        if vel.size == len(names):
            qdot = vel[idx]
        else:
            prev = self._previous
            dt = 0.0 if prev is None else ((stamp - prev[0]) * 1e-9 if stamp != prev[0] else t - prev[1])
            qdot = (q - prev[2]) / dt if prev is not None and dt > 0 else np.zeros(self.arm.n)
        self._previous = (stamp, t, q)
        self._latest = (t, q, qdot)
        self.counters["states"] += 1
        self._complete.set()

    def _read(self):
        latest = self._latest
        if latest is None:
            raise CommunicationTimeout(self.name, f"no joint state on {self.joint_states_topic}")
        t, q, qdot = latest
        age = time.monotonic() - t
        if age > self.state_timeout_s and self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            raise CommunicationTimeout(
                self.name, f"the newest joint state on {self.joint_states_topic} is {age:.3f} s "
                f"old (state_timeout_s = {self.state_timeout_s:g} s); zeros were sent",
                f"check the robot's joint_state_broadcaster and the router at {self.router}")
        return t, q, qdot, 0

    # ------------------------------------------------------------------ commands

    def _write(self, qdot: np.ndarray) -> None:
        over = np.greater(np.abs(qdot, out=self._clamped), self._vtol, out=self._over)
        if over.any():
            j = int(np.argmax(over))
            raise LimitFault(self.name, f"joint {self.arm.joint_names[j]}: command "
                             f"{qdot[j]:.3f} rad/s above its limit {self.vmax_rad_s[j]:g} rad/s; "
                             "zeros were sent", joint=self.arm.joint_names[j],
                             status=STATUS_VELOCITY_LIMIT)
        np.clip(qdot, -self.vmax_rad_s, self.vmax_rad_s, out=self._clamped)
        self._cmd.data[self._slots] = self._clamped
        self._put()
        self.counters["commands"] += 1

    def _stop(self) -> None:
        self._send_zeros()

    def _send_zeros(self) -> None:
        if self._pub is None:
            return
        self._cmd.data[:] = 0.0
        self._put()
        self.counters["zeros"] += 1

    def _put(self) -> None:
        try:
            self._pub.put(self._cmd.buf, attachment=self._attachment.next(time.time_ns()))
        except Exception as e:
            raise DriverFault(self.name, f"sending on {self.command_topic} failed: {e}",
                              f"check the router at {self.router}") from None
