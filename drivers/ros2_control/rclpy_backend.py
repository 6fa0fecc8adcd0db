"""The ros2_control driver's rclpy backend: real rclpy (a sourced ROS 2, or the pip wheels of
the ``ros2-rclpy`` extra) on the RMW that ``RMW_IMPLEMENTATION`` names (Fast DDS when unset).

One rclpy context and one node per process (:func:`open_node`); a SingleThreadedExecutor spun
by a thread of its own delivers the subscriptions; commands are published from the caller's
thread (rclpy timers in an executor miss most of a 100 Hz period on a loaded machine). What the
control cycle touches is latest-value slots only: the executor never holds it up.

The environment, prepared once before rclpy is imported (:func:`prepare_env`):

- ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (LOCALHOST when unset). rmw_fastrtps's LOCALHOST adds
  Fast DDS's shared-memory transport itself, whatever a profile says, and a killed process
  leaves its segments in /dev/shm. So on Fast DDS with LOCALHOST and no profile of the lab's
  own, the process gets ``FASTDDS_DEFAULT_PROFILES_FILE`` = :data:`PROFILE` (UDPv4 on
  127.0.0.1 only, no shared memory) and ``SYSTEM_DEFAULT`` (rmw then keeps the profile's
  transports): still the local host only, and such a node talks to nodes on rmw's own
  LOCALHOST;
- lttng-ust (linked into rcl by the wheels) creates two per-user wait files in /dev/shm on
  import and never removes them; no variable of it turns that off. Those it creates here are
  unlinked right after the import (its mapping stays valid), so not even a kill -9 leaves them.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib.util
import os
import tempfile
import threading
from pathlib import Path

PROFILE = Path(__file__).with_name("fastdds_loopback.xml")
EXTRA = "pip install 'amsipd[ros2-rclpy]' (the ros-rclpy[fastrtps] wheels), or source a ROS 2 install"
RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
FASTDDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw_dds_common's name of an endpoint not yet tied to a node
_LTTNG_WAIT = ("lttng-ust-wait-6", f"lttng-ust-wait-6-{os.getuid()}")
_SHM = Path("/dev/shm")
_lock = threading.Lock()
_prepared: dict[str, str] | None = None


def requested_range(configured: str | None = None, environ=os.environ) -> str:
    """The discovery range in force: this process's first (:func:`import_rclpy`), else the
    environment's ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (it wins, as for every ROS 2 node), else
    ``configured``, else LOCALHOST; upper case."""
    if _prepared is not None:
        return _prepared["range"]
    return (environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or configured or "LOCALHOST").upper()


def missing() -> str | None:
    """Why rclpy cannot be used here (with what to install), or None."""
    try:
        if importlib.util.find_spec("rclpy") is None:
            return f"rclpy is not importable ({EXTRA})"
    except (ImportError, ValueError) as e:
        return f"rclpy is not importable: {e} ({EXTRA})"
    return None


def prepare_env(discovery_range: str, environ=os.environ) -> dict[str, str]:
    """Set what rcl and Fast DDS read at init for ``discovery_range`` (one of :data:`RANGES`);
    returns the variables set. See the module's docstring."""
    changes = {"ROS_AUTOMATIC_DISCOVERY_RANGE": discovery_range}
    fastdds = environ.get("RMW_IMPLEMENTATION", "") in FASTDDS_RMWS
    if discovery_range == "LOCALHOST" and fastdds and not environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        changes = {"FASTDDS_DEFAULT_PROFILES_FILE": str(PROFILE),
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}
    environ.update(changes)
    return changes


# The wait files have one name per user, not per process: two processes importing rclpy at once
# (the daemon's stage and the driver in the control process, two test workers) could each see
# the other's files as there before and leave them. The look, the import and the unlink are
# one step across processes (amsipd.ros2.rclpy_env takes the same lock).
IMPORT_LOCK = os.path.join(tempfile.gettempdir(), f"amsipd-rclpy-import-{os.getuid()}.lock")


@contextlib.contextmanager
def _import_lock():
    try:
        fd = os.open(IMPORT_LOCK, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:  # no writable temporary folder: the import unlocked, as before
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def import_rclpy(discovery_range: str):
    """``rclpy``, imported once per process after :func:`prepare_env` (a second call with
    another range is refused: rcl read the first). Raises ImportError, RuntimeError."""
    global _prepared
    with _lock:
        if _prepared is None:
            _prepared = dict(prepare_env(discovery_range), range=discovery_range)
            with _import_lock():  # another process's import between our look and our unlink
                before = {n for n in _LTTNG_WAIT if (_SHM / n).exists()}  # would leave its files
                try:
                    importlib.import_module("rclpy")  # loads rcl, and lttng-ust with it
                finally:
                    for n in set(_LTTNG_WAIT) - before:
                        try:
                            (_SHM / n).unlink()
                        except OSError:
                            pass
        elif discovery_range not in (_prepared["range"], os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")):
            raise RuntimeError(f"this process's rclpy was set up for discovery range "
                               f"{_prepared['range']}, not {discovery_range}")
    import rclpy

    return rclpy


class RosNode:
    """One rclpy context and node (``name``, ``domain_id``), and the thread that spins its
    SingleThreadedExecutor. No signal handlers (the process's owner keeps SIGINT/SIGTERM), no
    /rosout publisher, no parameter services, no log files."""

    def __init__(self, name: str, domain_id: int, discovery_range: str):
        rclpy = import_rclpy(discovery_range)
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(args=["--ros-args", "--disable-external-lib-logs"], context=self.context,
                   domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = rclpy.create_node(name, context=self.context, enable_rosout=False,
                                          start_parameter_services=False)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            self.context.try_shutdown()
            raise
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"rclpy {name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down under it
                if self._stop.is_set() or not self.context.ok():
                    return
                raise

    def publishers(self, topic: str) -> list[tuple[str, bytes]]:
        """(fully qualified node name, 16-byte GID) of each publisher of ``topic`` in the graph."""
        return [(_fqn(i.node_namespace, i.node_name), bytes(i.endpoint_gid)[:16])
                for i in self.node.get_publishers_info_by_topic(topic)]

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for step in (self.executor.shutdown, self.node.destroy_node, self.context.try_shutdown):
            try:
                step()
            except Exception:  # noqa: BLE001 - closing anyway
                pass


def _fqn(namespace: str, name: str) -> str:
    return (namespace.rstrip("/") + "/" + name) if name != UNKNOWN_NODE else UNKNOWN_NODE


def gid_of(info) -> bytes | None:
    """The publisher's 16-byte GID in a subscription callback's message info, or None."""
    try:
        return bytes(info["publisher_gid"]["data"])[:16]
    except (KeyError, TypeError):
        return None


def qos(reliable: bool, depth: int = 1):
    """KEEP_LAST ``depth``, VOLATILE; RELIABLE or BEST_EFFORT."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


class RclpyLink:
    """The driver's node on rclpy, with :class:`~.zenoh_link.ZenohLink`'s interface. The samples
    are taken raw (CDR) and read by :mod:`ros2_zenoh`'s reader, the commands published raw from
    :mod:`ros2_zenoh`'s writer: one wire form for both backends, no message conversion. A
    thread polls the graph every ``graph_period_s`` (the publisher counts of the two topics) and
    calls ``on_graph()`` when they change, or while it returns True (an intruder not yet named:
    rmw_fastrtps names a node some ms after its endpoints)."""

    def __init__(self, name: str, domain_id: int, discovery_range: str, node_name: str,
                 joint_states_topic: str, command_topic: str, n_command: int, on_state, on_graph,
                 graph_period_s: float = 0.005):
        import ros2_zenoh as R

        self._R = R
        self.name, self.domain_id, self.node_name = name, domain_id, node_name
        self.discovery_range = discovery_range
        self.joint_states_topic, self.command_topic = joint_states_topic, command_topic
        self.where = f"ROS domain {domain_id} ({os.environ.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'})"
        self._on_state, self._on_graph = on_state, on_graph
        self._writer = R.Float64MultiArrayWriter(n_command)
        self.data = self._writer.data
        self.graph_period_s = graph_period_s
        self.ros: RosNode | None = None
        self._pub = None
        self.own_gid = b""
        self._stop = threading.Event()
        self._watch: threading.Thread | None = None

    def open(self) -> None:
        from std_msgs.msg import Float64MultiArray
        from sensor_msgs.msg import JointState

        self.ros = ros = RosNode(self.node_name, self.domain_id, self.discovery_range)
        node = ros.node
        node.create_subscription(JointState, self.joint_states_topic, self._on_sample,
                                 qos(reliable=False), raw=True)
        before = {g for _, g in ros.publishers(self.command_topic)}
        self._pub = node.create_publisher(Float64MultiArray, self.command_topic, qos(reliable=True))
        mine = [g for n, g in ros.publishers(self.command_topic)
                if g not in before and n == "/" + self.node_name]
        self.own_gid = mine[0] if len(mine) == 1 else b""
        ros.start()
        self._watch = threading.Thread(target=self._watch_graph, name="rclpy graph", daemon=True)
        self._watch.start()

    def _on_sample(self, data: bytes, info) -> None:
        gid = gid_of(info)
        try:
            stamp, _, names, pos, vel, _ = self._R.read_joint_state(data)
        except Exception:  # noqa: BLE001 - a malformed sample is counted, never raised
            self._on_state(None, None, None, None, gid)
            return
        self._on_state(stamp, names, pos, vel, gid)

    def _watch_graph(self) -> None:
        node, last, again = self.ros.node, None, False
        while not self._stop.wait(self.graph_period_s):
            try:
                counts = (node.count_publishers(self.joint_states_topic),
                          node.count_publishers(self.command_topic))
            except Exception:  # noqa: BLE001 - the context is shutting down
                return
            if counts != last or again:
                last = counts
                again = bool(self._on_graph())

    def publishers(self, topic: str) -> list[tuple[str, bytes]]:
        return self.ros.publishers(topic) if self.ros is not None else []

    def send(self) -> None:
        from hal import DriverFault

        try:
            self._pub.publish(bytes(self._writer.buf))
        except Exception as e:
            raise DriverFault(self.name, f"sending on {self.command_topic} failed: {e}",
                              "check the ROS 2 graph (the RMW, ROS_DOMAIN_ID)") from None

    @property
    def is_open(self) -> bool:
        return self._pub is not None

    def close(self) -> None:
        self._stop.set()
        if self._watch is not None and self._watch.is_alive():
            self._watch.join(2.0)
        self._pub = None
        ros, self.ros = self.ros, None
        if ros is not None:
            ros.close()
