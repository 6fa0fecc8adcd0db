"""The environment an rclpy node of the daemon reads, set up before rclpy is imported (the same
rules as the ros2_control driver's rclpy backend, drivers/ros2_control/README.md):

- ``RMW_IMPLEMENTATION`` left alone (unset: rmw_fastrtps_cpp, the wheels' only RMW);
- the domain: the config's ``domain_id``, else ``ROS_DOMAIN_ID``, else 0;
- ``ROS_AUTOMATIC_DISCOVERY_RANGE``: the environment's, else the config's (``localhost`` in
  every shipped config). rmw_fastrtps's LOCALHOST adds Fast DDS's shared-memory transport of
  its own, whatever the profile says (its segments stay in /dev/shm after a SIGKILL); so with
  LOCALHOST on Fast DDS and no profile of the lab's, the process gets
  :data:`PROFILE_FILE` (UDPv4 on 127.0.0.1 only, the built-in transports off) and the range
  SYSTEM_DEFAULT, under which rmw keeps the profile's transports: still the loopback only;
- the tracing library (lttng-ust, linked into rcl by the wheels) creates
  ``/dev/shm/lttng-ust-wait-*`` when rclpy is imported and never removes them: those the import
  created are unlinked right after it (the mapping stays valid; an lttng-sessiond host has them
  already, and they are left alone).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError

RMW_DEFAULT = "rmw_fastrtps_cpp"  # what rmw_implementation loads with RMW_IMPLEMENTATION unset
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
EXTRA = "ros2-rclpy"
WHERE = "<telemetry.ros2>"
PROFILE_VAR = "FASTDDS_DEFAULT_PROFILES_FILE"
PROFILE_FILE = Path(__file__).resolve().with_name("fastdds_loopback.xml")
SHM_DIR = Path("/dev/shm")
LTTNG_PREFIX = "lttng-ust-wait"
RCL_ARGS = ["--ros-args", "--disable-external-lib-logs"]  # no ~/.ros/log files of rcl's


@dataclass(frozen=True)
class RosEnv:
    """What the node runs on: the RMW's name, the domain, the discovery range asked for and
    the Fast DDS profile in force (None: Fast DDS's defaults, or the RMW is not Fast DDS)."""

    rmw: str
    domain_id: int
    discovery_range: str
    profile: str | None


def domain_from_env() -> int:
    """ROS_DOMAIN_ID (0 when unset); ConfigError for one that is not 0..232."""
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    if not raw.isdigit() or not 0 <= int(raw) <= 232:
        raise ConfigError([f"{WHERE}: domain_id: null takes ROS_DOMAIN_ID={raw!r} from the "
                           "environment (allowed: an integer 0..232)"])
    return int(raw)


def _same_file(a: Path, b: Path) -> bool:
    """The same profile: one path, or the same bytes (the driver's copy of the file)."""
    try:
        return a.resolve() == b.resolve() or a.read_bytes() == b.read_bytes()
    except OSError:
        return False


def prepare(domain_id: int | None, discovery_range: str | None,
            profile: Path = PROFILE_FILE) -> RosEnv:
    """Set this process's environment for rclpy (before its import) as the module says."""
    env = os.environ
    rng = (env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or (discovery_range or "")).upper()
    if rng and rng not in DISCOVERY_RANGES:
        raise ConfigError([f"{WHERE}: discovery_range: ROS_AUTOMATIC_DISCOVERY_RANGE={rng!r} "
                           f"in the environment (allowed: {', '.join(DISCOVERY_RANGES)})"])
    rmw = env.get("RMW_IMPLEMENTATION") or RMW_DEFAULT
    fast_dds = rmw.startswith("rmw_fastrtps")
    used = env.get(PROFILE_VAR) or None
    ours = used is None or _same_file(Path(used), profile)  # ours: set earlier, or inherited
    if rng == "LOCALHOST" and fast_dds and ours and profile.is_file():
        if used is None:
            env[PROFILE_VAR] = used = str(profile)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"  # rmw keeps the profile's
    elif rng:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = rng
    domain = domain_from_env() if domain_id is None else int(domain_id)
    return RosEnv(rmw, domain, rng or "SYSTEM_DEFAULT", used if fast_dds else None)


# The wait files have one name per user, not per process: two processes importing rclpy at once
# (the stage and the ros2_control driver in the control process, two test workers) could each
# see the other's files as there before and leave them (drivers/ros2_control/rclpy_backend.py
# takes the same lock).
IMPORT_LOCK = os.path.join(tempfile.gettempdir(), f"amsipd-rclpy-import-{os.getuid()}.lock")


@contextlib.contextmanager
def _import_lock():
    try:
        fd = os.open(IMPORT_LOCK, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:  # no writable temporary folder: the import unlocked
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _lttng_names() -> set[str]:
    try:
        return {n for n in os.listdir(SHM_DIR) if n.startswith(LTTNG_PREFIX)}
    except OSError:
        return set()


def import_rclpy():
    """rclpy and the message packages the stage uses, or a ConfigError naming the extra; the
    tracing library's /dev/shm files that the import created unlinked."""
    with _import_lock():  # the look, the import and the unlink one step across processes
        return _import_rclpy()


def _import_rclpy():
    before = _lttng_names()
    try:
        import geometry_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import rclpy
        import rclpy.context  # noqa: F401
        import rclpy.executors  # noqa: F401
        import rclpy.node  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    except ImportError as e:
        raise ConfigError([f"{WHERE}: backend: 'rclpy' needs rclpy and the std_msgs, "
                           "sensor_msgs, geometry_msgs and nav_msgs packages, which do not "
                           f"import here ({e}) (allowed: 'zenoh'; or install the extra "
                           f"{EXTRA}: pip install 'amsipd[{EXTRA}]', or source a ROS 2 "
                           "install)"]) from None
    finally:
        for name in _lttng_names() - before:
            try:
                os.unlink(SHM_DIR / name)
            except OSError:
                pass
    return rclpy
