"""``amsipd-ros2-robot``: a ros2_control robot played on rmw_zenoh or real rclpy, for tests and demos. It takes
``std_msgs/msg/Float64MultiArray`` velocity commands on the controller's topic (in the
controller's joint order) as a JointGroupVelocityController does (the last command is kept
forever), follows each with a first-order servo lag, and publishes ``sensor_msgs/msg/JointState``
at a fixed rate with the joints in its own order (the arm's reversed, with a gripper joint among
them), as a joint_state_broadcaster does. :class:`StandInRobot` (rmw_zenoh) and
:class:`RclpyStandInRobot` (rclpy) for tests in one process;
:func:`main` runs it on the driver section of a daemon YAML.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import ros2_zenoh as R

from .link import DEFAULT_ROUTER, client_config, router_problem, topic_problem

DEFAULT_ROBOT = Path("config") / "robots" / "pa10.yaml"  # where the daemon's robot names resolve
GRIPPER = "gripper_finger_joint"


class StandInRobot:
    """The robot: ``joints`` (the arm's names) with limits ``lower``/``upper`` (rad), starting at
    ``q0``; commands in ``command_joints`` order; states in :attr:`order` (the arm's joints
    reversed, the gripper joint third) every ``1 / rate_hz`` s.

    :meth:`mute` stops the states (commands are still taken); ``commands`` holds every command
    taken as ``(monotonic s, values in command_joints order)``.
    """

    def __init__(self, joints: Sequence[str], lower, upper, q0, *, router: str = DEFAULT_ROUTER,
                 domain_id: int = 0, joint_states_topic: str = "/joint_states",
                 command_topic: str = "/forward_velocity_controller/commands",
                 command_joints: Sequence[str] | None = None, time_constant_s: float = 0.01,
                 rate_hz: float = 100.0, node_name: str = "ros2_control_stand_in"):
        self.joints = list(joints)
        n = len(self.joints)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.q = np.array(q0, dtype=float).reshape(n)
        self.v = np.zeros(n)
        self.cmd = np.zeros(n)
        self.command_joints = list(command_joints or self.joints)
        self._from_cmd = [self.command_joints.index(j) for j in self.joints]
        order = self.joints[::-1]
        self.order = order[:2] + [GRIPPER] + order[2:]
        self._to_order = [self.joints.index(j) if j in self.joints else -1 for j in self.order]
        self.tau, self.period = float(time_constant_s), 1.0 / float(rate_hz)
        self.router, self.domain_id, self.node_name = router, domain_id, node_name
        self.joint_states_topic, self.command_topic = joint_states_topic, command_topic
        self.commands: list[tuple[float, np.ndarray]] = []
        self.malformed = 0
        self.published = 0
        self.muted = False
        self._t = time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session = None
        self._declared: list = []

    # ------------------------------------------------------------------ the servo

    def _advance(self, now: float) -> None:
        """Integrate to ``now`` exactly for the command held: v -> cmd with time constant tau."""
        dt = now - self._t
        if dt <= 0:
            return
        self._t = now
        a = math.exp(-dt / self.tau) if self.tau > 0 else 0.0
        self.q += self.cmd * dt + (self.v - self.cmd) * self.tau * (1.0 - a)
        self.v = self.cmd + (self.v - self.cmd) * a
        hit = (self.q < self.lower) | (self.q > self.upper)
        if hit.any():
            np.clip(self.q, self.lower, self.upper, out=self.q)
            self.v[hit] = 0.0

    def _on_command(self, sample) -> None:
        self._take(sample.payload.to_bytes())

    def _take(self, data: bytes) -> None:
        """A command as CDR: kept (the last one holds), or counted as malformed."""
        try:
            values = R.read_float64_multi_array(data)
        except Exception:  # noqa: BLE001 - counted
            self.malformed += 1
            return
        if values.size != len(self.command_joints) or not np.isfinite(values).all():
            self.malformed += 1  # a JointGroupVelocityController ignores it too
            return
        now = time.monotonic()
        with self._lock:
            self._advance(now)
            self.cmd = values[self._from_cmd].copy()
            self.commands.append((now, values.copy()))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            self._advance(time.monotonic())
            return self.q.copy(), self.v.copy()

    # ------------------------------------------------------------------ rmw_zenoh

    def start(self) -> None:
        import zenoh

        s = self._session = zenoh.open(client_config(self.router))
        node = R.NodeInfo(self.domain_id, str(s.zid()), 0, self.node_name)
        pub_token = R.entity_token(node, 1, R.PUBLISHER, self.joint_states_topic, R.JOINT_STATE, R.Qos())
        sub_token = R.entity_token(node, 2, R.SUBSCRIPTION, self.command_topic,
                                   R.FLOAT64_MULTI_ARRAY, R.Qos())
        pub = s.declare_publisher(R.topic_keyexpr(self.domain_id, self.joint_states_topic, R.JOINT_STATE),
                                  congestion_control=zenoh.CongestionControl.DROP)
        self._declared = [s.liveliness().declare_token(R.node_token(node)), pub,
                          s.liveliness().declare_token(pub_token),
                          s.declare_subscriber(R.topic_keyexpr(self.domain_id, self.command_topic,
                                                               R.FLOAT64_MULTI_ARRAY, "*"),
                                               self._on_command),
                          s.liveliness().declare_token(sub_token)]
        self._pub, self._attachment = pub, R.AttachmentWriter(R.entity_gid(pub_token))
        self._start_thread()

    def _start_thread(self) -> None:
        self._t = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="stand-in joint states", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            nxt += self.period
            delay = nxt - time.monotonic()
            if delay < -self.period:  # behind (a stall): no burst of catch-up states
                nxt = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)
            if self.muted or self._stop.is_set():
                continue
            q, v = self.state()
            pos = np.array([q[i] if i >= 0 else 0.0 for i in self._to_order])
            vel = np.array([v[i] if i >= 0 else 0.0 for i in self._to_order])
            now_ns = time.time_ns()
            try:
                self._send_state(now_ns, R.cdr_joint_state(now_ns, "base_link", self.order, pos, vel))
                self.published += 1
            except Exception:  # noqa: BLE001 - the session is closing
                return

    def _send_state(self, now_ns: int, payload: bytes) -> None:
        self._pub.put(payload, attachment=bytes(self._attachment.next(now_ns)))

    def mute(self) -> None:
        """Stop publishing joint states (commands are still taken)."""
        self.muted = True

    def close(self) -> None:
        self._stop_thread()
        for obj in reversed(self._declared):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001
                pass
        self._declared = []
        if self._session is not None:
            self._session.close()
            self._session = None

    def _stop_thread(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def summary(self) -> dict:
        q, _ = self.state()
        times = [t for t, _ in self.commands]
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0
        return {"commands": len(self.commands), "command_rate_hz": rate,
                "last_command": self.commands[-1][1].tolist() if self.commands else None,
                "malformed": self.malformed, "published": self.published, "q": q.tolist(),
                "order": self.order}


class RclpyStandInRobot(StandInRobot):
    """:class:`StandInRobot` as a real rclpy node, on the RMW of ``RMW_IMPLEMENTATION`` (Fast
    DDS when unset): what ``--backend rclpy`` runs, and the tests' robot for the driver's rclpy
    backend. ``domain_id``, ``discovery_range`` (as the driver's) and its node's name
    ``node_name``. Its QoS are ros2_control's: the broadcaster publishes and the controller
    subscribes reliable, keep-last 10, volatile (rclcpp's SystemDefaultsQoS)."""

    def __init__(self, *args, discovery_range: str = "LOCALHOST", **kw):
        kw.pop("router", None)
        super().__init__(*args, **kw)
        self.discovery_range, self.router = discovery_range, None
        self.ros = None  # a RosNode once started

    def start(self) -> None:
        from sensor_msgs.msg import JointState

        from .rclpy_backend import RosNode, qos
        from std_msgs.msg import Float64MultiArray

        self.ros = ros = RosNode(self.node_name, self.domain_id, self.discovery_range)
        self._pub = ros.node.create_publisher(JointState, self.joint_states_topic,
                                              qos(reliable=True, depth=10))
        ros.node.create_subscription(Float64MultiArray, self.command_topic, self._take,
                                     qos(reliable=True, depth=10), raw=True)
        ros.start()
        self._start_thread()

    def _send_state(self, now_ns: int, payload: bytes) -> None:
        self._pub.publish(payload)  # the CDR as rmw serializes it (encapsulation header first)

    def close(self) -> None:
        self._stop_thread()
        ros, self.ros = self.ros, None
        if ros is not None:
            ros.close()


# --------------------------------------------------------------------------- console script


def _robot_file(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(joint names, lower, upper rad) of a robot YAML: ``joints: [{name, position_limits_deg}]``,
    or ``kind: urdf`` (its ``urdf`` file, the chain ``base_link`` -> ``tip_link``, each moving
    joint's ``<limit>``; a continuous joint +-pi)."""
    import yaml

    data = yaml.safe_load(path.read_text())
    if data.get("kind") == "urdf":
        return _urdf_chain(path.parent / data["urdf"], data["base_link"], data["tip_link"])
    joints = data["joints"]
    lim = np.radians([j["position_limits_deg"] for j in joints])
    return [str(j["name"]) for j in joints], lim[:, 0], lim[:, 1]


def _urdf_chain(urdf: Path, base: str, tip: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    import xml.etree.ElementTree as ET

    by_child = {j.find("child").get("link"): j for j in ET.parse(urdf).getroot().iter("joint")}
    chain, link = [], tip
    while link != base:
        j = by_child[link]  # KeyError: the tip is not below the base
        if j.get("type") in ("revolute", "continuous", "prismatic"):
            lim = j.find("limit")
            lo, hi = ((-math.pi, math.pi) if j.get("type") == "continuous" or lim is None else
                      (float(lim.get("lower")), float(lim.get("upper"))))
            chain.append((j.get("name"), lo, hi))
        link = j.find("parent").get("link")
    chain.reverse()
    return [c[0] for c in chain], np.array([c[1] for c in chain]), np.array([c[2] for c in chain])


def from_config(config: Path, robot: Path, rate_hz: float, backend: str | None = None) -> StandInRobot:
    """The stand-in for the ``driver.config`` of a daemon YAML: its backend (``backend`` when
    given), router, domain, discovery range, topics and command joints, and ``sim``
    (``initial_q_rad``, ``time_constant_s``). Raises ValueError naming the key."""
    import yaml

    dcfg = dict((yaml.safe_load(config.read_text()).get("driver") or {}).get("config") or {})
    sim = dict(dcfg.get("sim") or {})
    names, lower, upper = _robot_file(robot)
    backend = backend or dcfg.get("backend", "zenoh")
    if backend not in ("zenoh", "rclpy"):
        raise ValueError(f"driver.config.backend: {backend!r} (allowed: zenoh, rclpy)")
    router = dcfg.get("router", DEFAULT_ROUTER)
    for key, why in (("router", router_problem(router) if backend == "zenoh" else None),
                     ("joint_states_topic", topic_problem(dcfg.get("joint_states_topic", "/joint_states"))),
                     ("command_topic", topic_problem(dcfg.get("command_topic",
                                                              "/forward_velocity_controller/commands")))):
        if why is not None:
            raise ValueError(f"driver.config.{key}: {why}")
    q0 = sim.get("initial_q_rad", [0.0] * len(names))
    if np.shape(q0) != (len(names),):
        raise ValueError(f"driver.config.sim.initial_q_rad: need {len(names)} numbers, one per "
                         f"joint of {robot}")
    kw = {k: dcfg[k] for k in ("domain_id", "joint_states_topic", "command_topic", "command_joints")
          if k in dcfg}
    tau = float(sim.get("time_constant_s", 0.01))
    env_domain = os.environ.get("ROS_DOMAIN_ID", "").strip()  # as the driver: the config's, else this
    kw.setdefault("domain_id", int(env_domain) if env_domain.isdigit() else 0)
    if backend == "rclpy":
        from .rclpy_backend import RANGES, missing, requested_range

        why = missing()
        if why is not None:
            raise ValueError(f"driver.config.backend: rclpy: {why}")
        rng = requested_range(dcfg.get("discovery_range"))
        if rng not in RANGES:
            raise ValueError(f"driver.config.discovery_range: {rng!r} (allowed: {', '.join(RANGES)})")
        return RclpyStandInRobot(names, lower, upper, q0, rate_hz=rate_hz, time_constant_s=tau,
                                 discovery_range=rng, **kw)
    return StandInRobot(names, lower, upper, q0, router=router, rate_hz=rate_hz,
                        time_constant_s=tau, **kw)


def main(argv: list[str] | None = None) -> int:
    """Run until SIGTERM/SIGINT (then ``--drain-s`` more; exit 0) or --duration; SIGUSR1 mutes
    the joint states. Prints
    one JSON line on exit (commands taken and their rate, the last command, q). A bad config
    exits 2, a router that does not answer 3."""
    ap = argparse.ArgumentParser(prog="amsipd-ros2-robot", description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, type=Path,
                    help="the daemon YAML: driver.config gives the router, domain, topics and "
                         "command joints, driver.config.sim the start shape (initial_q_rad) and "
                         "the servo lag (time_constant_s)")
    ap.add_argument("--backend", choices=("zenoh", "rclpy"),
                    help="rmw_zenoh through the router, or real rclpy on the RMW of "
                         "RMW_IMPLEMENTATION (default: the config's driver.config.backend, else zenoh)")
    ap.add_argument("--robot", type=Path, default=DEFAULT_ROBOT,
                    help=f"robot YAML for the joint names and limits (default {DEFAULT_ROBOT})")
    ap.add_argument("--rate", type=float, default=100.0, help="joint states per second (default 100)")
    ap.add_argument("--node-name", default="ros2_control_stand_in",
                    help="its ROS node's name (default ros2_control_stand_in)")
    ap.add_argument("--mute-after", type=float, metavar="S", help="stop publishing S s after start")
    ap.add_argument("--duration", type=float, metavar="S", help="exit after S s")
    ap.add_argument("--drain-s", type=float, default=0.5, metavar="S",
                    help="after SIGTERM, go on taking commands for S s (default 0.5): the last "
                         "zeros of a daemon stopped by the same signal are taken")
    ap.add_argument("--command-log", type=Path, metavar="FILE",
                    help="on exit, one CSV line per command taken: monotonic s, then the values")
    args = ap.parse_args(argv)
    try:
        robot = from_config(args.config, args.robot, args.rate, args.backend)
        robot.node_name = args.node_name
    except (OSError, KeyError, TypeError, ValueError) as e:
        print(f"amsipd-ros2-robot: {args.config}: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    signal.signal(signal.SIGUSR1, lambda *_: robot.mute())
    try:
        robot.start()
    except Exception as e:  # noqa: BLE001 - one line
        where = "rclpy did not start" if robot.router is None else f"the router at {robot.router} did not answer"
        print(f"amsipd-ros2-robot: {where}: {e}", file=sys.stderr)
        robot.close()
        return 3
    where = (f"router {robot.router}" if robot.router is not None else
             f"rclpy, ROS domain {robot.domain_id}, {os.environ.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'}")
    print(f"amsipd-ros2-robot: {len(robot.joints)} joints + {GRIPPER} on {robot.joint_states_topic} "
          f"at {args.rate:g} Hz, commands on {robot.command_topic}, {where}",
          file=sys.stderr, flush=True)
    t0 = time.monotonic()
    while not done.wait(0.01):
        now = time.monotonic() - t0
        if args.mute_after is not None and now >= args.mute_after and not robot.muted:
            robot.mute()
        if args.duration is not None and now >= args.duration:
            break
    if done.is_set():
        time.sleep(max(0.0, args.drain_s))
    robot.close()
    if args.command_log is not None:
        with args.command_log.open("w") as f:
            for t, v in robot.commands:
                f.write(f"{t:.6f}," + ",".join(f"{x:.9g}" for x in v) + "\n")
    print(json.dumps(robot.summary()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
