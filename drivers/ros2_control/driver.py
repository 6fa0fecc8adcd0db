"""The ``ros2_control`` arm driver: a ros2_control robot driven through a
``JointGroupVelocityController``, over rmw_zenoh (``backend: zenoh``, the default: a Zenoh
client of the ROS 2 host's router through :mod:`ros2_zenoh`'s wire code, :mod:`.zenoh_link`) or
real rclpy (``backend: rclpy``: the RMW of ``RMW_IMPLEMENTATION``, Fast DDS when unset,
:mod:`.rclpy_backend`). It reads ``sensor_msgs/msg/JointState`` on ``joint_states_topic`` (the
robot's ``joint_state_broadcaster``), matched by joint name, and writes
``std_msgs/msg/Float64MultiArray`` on ``command_topic`` in the controller's joint order
(``command_joints``), one per write(). The contract is hal's.

A JointGroupVelocityController keeps its last command forever: every stop, deactivation and
fault sends zeros first. Participants that do not belong are faults: a second publisher of the
joint states (its samples are never used: each sample's publisher GID must be the robot's), or
any publisher of the commands but this driver; the driver will not activate while another node
publishes the commands.
"""

from __future__ import annotations

import logging
import math
import os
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

from . import rclpy_backend
from .link import DEFAULT_ROUTER, LOOPBACK_FORMS, router_problem, topic_problem
from .zenoh_link import ZenohLink

log = logging.getLogger("amsipd.drivers.ros2_control")

BACKENDS = ("zenoh", "rclpy")
NAME_WAIT_S = 0.15  # how long a publisher that the graph lists without its node's name waits for it
# (rmw_fastrtps names a node 15-115 ms after its endpoints, measured; rmw_zenoh's token has it)

ALLOWED = {
    "router": f"backend zenoh only: the rmw_zenohd endpoint to connect to, on the loopback "
              f"({LOOPBACK_FORMS}); default {DEFAULT_ROUTER}",
    "domain_id": "ROS_DOMAIN_ID, an integer 0 .. 232; default the ROS_DOMAIN_ID of the environment, "
                 "else 0",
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
    "backend": "zenoh (rmw_zenoh through the router, no ROS 2 install) or rclpy (real rclpy on the "
               "RMW that RMW_IMPLEMENTATION names, Fast DDS when unset); default zenoh",
    "discovery_range": "backend rclpy only: ROS_AUTOMATIC_DISCOVERY_RANGE when the environment "
                       f"sets none, one of {', '.join(rclpy_backend.RANGES)} (any case); default "
                       "LOCALHOST",
    "sim": "a mapping for amsipd-ros2-robot, the stand-in robot (ignored by the driver)",
}


class Ros2ControlDriver(ArmDriver):
    """A ros2_control robot over rmw_zenoh or rclpy.

    configure(): opens the backend's node (zenoh: a client session of ``router`` with rmw_zenoh's
    liveliness tokens; rclpy: one context and node, a SingleThreadedExecutor on a thread of its
    own) with a JointState subscription and a Float64MultiArray publisher, and waits up to
    ``configure_timeout_s`` for a joint state that lists every arm joint from the one publisher
    of the topic that the ROS graph lists (the robot); fails naming the joints the robot does not
    list (and those it does), or the other publishers. activate(): refused while another node
    publishes the commands; sends zeros, then write() sends each command. read(): the newest
    joint state (``t_s`` its receive time on the monotonic clock); one older than
    ``state_timeout_s`` is a CommunicationTimeout. A state without velocities gets them from the
    difference of the last two positions. Faults (then zeros): a stale state, a participant that
    does not belong (a second joint-state publisher, any other command publisher: named from the
    graph), a command above 1.05 x a joint's velocity limit (LimitFault; one below it is clamped),
    a state that is not finite (the base class). read() and write() touch latest-value slots only.

    Raises: DriverConfigError naming the key and the allowed values.
    """

    conformance = "drivers.ros2_control.conformance:arm_rig"  # its rig for hal.testing

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any], name: str | None = None):
        super().__init__(arm, config, name or f"ros2_control[{getattr(arm, 'name', '?')}]")
        check_keys(self.name, self.config, ALLOWED)
        self.backend = self.config.get("backend", "zenoh")
        if self.backend not in BACKENDS:
            raise self._bad("backend", f"{self.backend!r}")
        if self.backend == "rclpy":
            why = rclpy_backend.missing()
            if why is not None:
                raise self._bad("backend", f"rclpy: {why}")
            if "router" in self.config:
                raise self._bad("router", "not used by backend rclpy (the RMW finds its peers)")
            rng = self.config.get("discovery_range")
            if rng is not None and (not isinstance(rng, str) or rng.upper() not in rclpy_backend.RANGES):
                raise self._bad("discovery_range", f"{rng!r}")
            rng = rclpy_backend.requested_range(rng)
            if rng not in rclpy_backend.RANGES:
                raise self._bad("discovery_range", f"ROS_AUTOMATIC_DISCOVERY_RANGE={rng!r} in the "
                                "environment")
            self.discovery_range = rng
        elif "discovery_range" in self.config:
            raise self._bad("discovery_range", "not used by backend zenoh (rmw_zenoh reaches its router)")
        self.router = self.config.get("router", DEFAULT_ROUTER)
        why = router_problem(self.router)
        if why is not None:
            raise self._bad("router", why)
        env_domain = os.environ.get("ROS_DOMAIN_ID", "").strip()
        domain = self.config.get("domain_id", int(env_domain) if env_domain.isdigit() else 0)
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
        self._vtol = VELOCITY_TOLERANCE * self.vmax_rad_s
        self._clamped = np.zeros(arm.n)  # write()'s buffers: the control path allocates nothing
        self._over = np.zeros(arm.n, dtype=bool)
        self._link = None
        self._latest: tuple[float, np.ndarray, np.ndarray] | None = None  # replaced whole
        self._previous: tuple[int, float, np.ndarray] | None = None  # (stamp ns, t, q): velocity
        self._index: dict[tuple[str, ...], np.ndarray | None] = {}
        self._listed: tuple[str, ...] | None = None  # the joints of the newest incomplete state
        self._complete = threading.Event()
        self._source: bytes | None = None  # the GID of the newest complete state's publisher
        self._robot: tuple[str, bytes] | None = None  # the robot's (node, GID), from configure on
        self._intruder: str | None = None  # the fault's text, once a participant does not belong
        self._unnamed: dict[bytes, float] = {}  # GID -> first seen (monotonic s), not yet named
        self._intruder_lock = threading.Lock()
        self.counters = dict.fromkeys(("states", "incomplete", "malformed", "commands", "zeros",
                                       "foreign"), 0)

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

    def _make_link(self):
        common = dict(node_name=self.node_name, joint_states_topic=self.joint_states_topic,
                      command_topic=self.command_topic, n_command=len(self.command_joints),
                      on_state=self._on_state, on_graph=self._graph_changed)
        if self.backend == "rclpy":
            return rclpy_backend.RclpyLink(self.name, self.domain_id, self.discovery_range, **common)
        return ZenohLink(self.name, self.router, self.domain_id, on_command_sample=self._on_command_sample,
                         **common)

    def _on_configure(self) -> None:
        self._link = link = self._make_link()
        link.open()
        log.info("%s: node %s (%s backend) on %s (domain %d): states %s, commands %s [%s]",
                 self.name, self.node_name, self.backend, link.where, self.domain_id,
                 self.joint_states_topic, self.command_topic, ", ".join(self.command_joints))
        deadline = time.monotonic() + self.configure_timeout_s
        where = (f"on {self.joint_states_topic} (domain {self.domain_id}) through {link.where} "
                 f"within configure_timeout_s = {self.configure_timeout_s:g} s")
        if not self._complete.wait(self.configure_timeout_s):
            listed = self._listed
            if listed is None:
                raise CommunicationTimeout(self.name, f"no sensor_msgs/msg/JointState {where}",
                                           "check that the robot (its joint_state_broadcaster) "
                                           "runs, on this domain, reachable from this host")
            missing = [j for j in self.arm.joint_names if j not in listed]
            raise DriverConfigError(self.name, f"the joint states {where} never list the arm "
                                    f"joint(s) {', '.join(missing) or '?'} (they list: "
                                    f"{', '.join(listed)})",
                                    "name the arm's joints as the robot does (the robot file's "
                                    "joint names), or fix driver.config.joint_states_topic")
        # the robot: the publisher of that state, once the graph lists it (a wait on the graph)
        named_by = None  # every publisher listed and named, or NAME_WAIT_S since the robot was
        while True:
            pubs = link.publishers(self.joint_states_topic)
            robot = [p for p in pubs if p[1] == self._source]
            if robot and named_by is None:
                named_by = time.monotonic() + NAME_WAIT_S
            if robot and (all(n != rclpy_backend.UNKNOWN_NODE for n, _ in pubs)
                          or time.monotonic() > named_by) or time.monotonic() > deadline:
                break
            time.sleep(0.005)
        others = [n for n, g in pubs if g != self._source]
        if not robot or others:
            raise DriverFault(self.name, f"{len(pubs)} publisher(s) of {self.joint_states_topic} "
                              f"in the ROS graph ({', '.join(n for n, _ in pubs) or 'none'}), "
                              + ("and the joint states come from none of them" if not robot else
                                 f"not one: the robot is {robot[0][0]}, {', '.join(others)} "
                                 "does not belong"),
                              "stop every other publisher of the joint states")
        self._robot = robot[0]
        self._graph_changed()

    def _on_activate(self) -> None:
        others = self._other_commanders()
        if others:
            raise DriverFault(self.name, f"refusing to activate: {', '.join(n for n, _ in others)} "
                              f"already publishes on {self.command_topic} (only this driver, "
                              f"node /{self.node_name}, may command the robot)",
                              "stop the other node that commands the controller")
        self._send_zeros()

    def _on_shutdown(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            link.close()

    # ------------------------------------------------------------------ participants

    def _other_commanders(self) -> list[tuple[str, bytes]]:
        link = self._link
        own = link.own_gid
        return [(n, g) for n, g in link.publishers(self.command_topic)
                if g != own and not (not own and n == "/" + self.node_name)]

    def _graph_changed(self) -> bool:
        """A publisher of either topic appeared or went (the backend's thread): one that does not
        belong is the fault. Returns True while one waits for its node's name (ask again)."""
        robot, link = self._robot, self._link
        if robot is None or link is None or self._intruder is not None:
            return False
        found = [(self.joint_states_topic, n, g) for n, g in link.publishers(self.joint_states_topic)
                 if g != robot[1]] + [(self.command_topic, n, g) for n, g in self._other_commanders()]
        for topic, node, gid in found:
            if node == rclpy_backend.UNKNOWN_NODE and self._first_seen(gid) > time.monotonic() - NAME_WAIT_S:
                return True
            self._set_intruder(topic, node, gid)
            return False
        return False

    def _first_seen(self, gid: bytes) -> float:
        with self._intruder_lock:
            return self._unnamed.setdefault(gid, time.monotonic())

    def _name_of(self, topic: str, gid: bytes) -> str:
        link = self._link
        for n, g in (link.publishers(topic) if link is not None else []):
            if g == gid:
                return n
        return rclpy_backend.UNKNOWN_NODE

    def _foreign_sample(self, topic: str, gid: bytes) -> None:
        """A sample on ``topic`` from a publisher that does not belong (never used)."""
        self.counters["foreign"] += 1
        if self._intruder is not None:
            return
        node = self._name_of(topic, gid)
        if node == rclpy_backend.UNKNOWN_NODE and self._first_seen(gid) > time.monotonic() - NAME_WAIT_S:
            return  # read() faults at NAME_WAIT_S, named or not
        self._set_intruder(topic, node, gid)

    def _set_intruder(self, topic: str, node: str, gid: bytes) -> None:
        who = (f"node {node}" if node != rclpy_backend.UNKNOWN_NODE else
               "a publisher that no node of the ROS graph owns" if gid else
               "a publisher without rmw_zenoh's attachment (not a ROS node)")
        if topic == self.joint_states_topic:
            text = (f"a second publisher of {topic}: {who} (GID {gid.hex() or '-'}; the robot is "
                    f"{self._robot[0]}); none of its samples was used; zeros were sent")
        else:
            text = (f"another publisher of {topic}: {who} (GID {gid.hex() or '-'}; only this "
                    f"driver, node /{self.node_name}, may command the robot); zeros were sent")
        with self._intruder_lock:
            if self._intruder is None:
                self._intruder = text
                log.error("%s: %s", self.name, text)

    def _on_command_sample(self, gid: bytes) -> None:
        """zenoh: a sample on the command topic (the driver's own come back to it)."""
        link = self._link
        if link is not None and gid != link.own_gid and self._robot is not None:
            self._foreign_sample(self.command_topic, gid)

    def _check_participants(self) -> None:
        text = self._intruder
        if text is None and self._unnamed:
            with self._intruder_lock:
                late = [g for g, t in self._unnamed.items() if time.monotonic() - t > NAME_WAIT_S]
            if late:
                topic = (self.joint_states_topic if any(g == late[0] for _, g in
                         self._link.publishers(self.joint_states_topic)) else self.command_topic)
                self._set_intruder(topic, self._name_of(topic, late[0]), late[0])
                text = self._intruder
        if text is not None:
            raise DriverFault(self.name, text, "find and stop the other node (ros2 node list, "
                              "ros2 topic info -v), then restart")

    # ------------------------------------------------------------------ the robot's states

    def _on_state(self, stamp, names, pos, vel, gid) -> None:
        """The backend's callback: a JointState, matched by name; never raises."""
        if names is None:
            self.counters["malformed"] += 1
            return
        robot = self._robot
        if robot is not None and gid != robot[1]:
            self._foreign_sample(self.joint_states_topic, gid)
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
        self._source = gid
        self._latest = (t, q, qdot)
        self.counters["states"] += 1
        self._complete.set()

    def _read(self):
        self._check_participants()
        latest = self._latest
        if latest is None:
            raise CommunicationTimeout(self.name, f"no joint state on {self.joint_states_topic}")
        t, q, qdot = latest
        age = time.monotonic() - t
        if age > self.state_timeout_s and self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            raise CommunicationTimeout(
                self.name, f"the newest joint state on {self.joint_states_topic} is {age:.3f} s "
                f"old (state_timeout_s = {self.state_timeout_s:g} s); zeros were sent",
                f"check the robot's joint_state_broadcaster and {self._link.where}")
        return t, q, qdot, 0

    # ------------------------------------------------------------------ commands

    def _write(self, qdot: np.ndarray) -> None:
        self._check_participants()
        over = np.greater(np.abs(qdot, out=self._clamped), self._vtol, out=self._over)
        if over.any():
            j = int(np.argmax(over))
            raise LimitFault(self.name, f"joint {self.arm.joint_names[j]}: command "
                             f"{qdot[j]:.3f} rad/s above its limit {self.vmax_rad_s[j]:g} rad/s; "
                             "zeros were sent", joint=self.arm.joint_names[j],
                             status=STATUS_VELOCITY_LIMIT)
        np.clip(qdot, -self.vmax_rad_s, self.vmax_rad_s, out=self._clamped)
        self._link.data[self._slots] = self._clamped
        self._link.send()
        self.counters["commands"] += 1

    def _stop(self) -> None:
        self._send_zeros()

    def _send_zeros(self) -> None:
        link = self._link
        if link is None or not link.is_open:
            return
        link.data[:] = 0.0
        link.send()
        self.counters["zeros"] += 1
