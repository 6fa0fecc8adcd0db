"""The environment an rclpy node of the daemon reads, set up before rclpy is imported: the RMW
(``RMW_IMPLEMENTATION``, Fast DDS when unset), the domain, the discovery range and Fast DDS's
profile without the shared-memory transport (nothing in /dev/shm, a SIGKILL included).

ROS 2's own variables win where they are set (a lab's ROS 2 environment is sourced as it is for
its other nodes); the config's values fill in where they are not.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError

RMW_DEFAULT = "rmw_fastrtps_cpp"  # what rmw_implementation loads with RMW_IMPLEMENTATION unset
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
EXTRA = "ros2-rclpy"
WHERE = "<telemetry.ros2>"
# Fast DDS reads its default profile from this file: UDPv4 on the loopback's stack only, the
# builtin transports (shared memory among them) off
PROFILE_VARS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
PROFILE_FILE = Path(__file__).resolve().parents[2] / "config" / "fastdds_no_shm.xml"


@dataclass(frozen=True)
class RosEnv:
    """What the node runs on: the RMW's name, the domain and the discovery range in force."""

    rmw: str
    domain_id: int
    discovery_range: str
    profile: str | None


def domain_from_env() -> int:
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    if not raw.isdigit() or not 0 <= int(raw) <= 232:
        raise ConfigError([f"{WHERE}: domain_id: null takes ROS_DOMAIN_ID={raw!r} from the "
                           "environment (allowed: an integer 0..232)"])
    return int(raw)


def prepare(domain_id: int | None, discovery_range: str | None,
            profile: Path | None = PROFILE_FILE) -> RosEnv:
    """Set the environment for rclpy (before its import; this process's environment): the
    discovery range where ROS_AUTOMATIC_DISCOVERY_RANGE is unset, Fast DDS's profile where no
    profile variable is set; the domain from ROS_DOMAIN_ID when ``domain_id`` is None."""
    env = os.environ
    if discovery_range is not None and not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range.upper()
    rng = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "SYSTEM_DEFAULT"
    if rng.upper() not in DISCOVERY_RANGES:
        raise ConfigError([f"{WHERE}: discovery_range: ROS_AUTOMATIC_DISCOVERY_RANGE={rng!r} "
                           f"in the environment (allowed: {', '.join(DISCOVERY_RANGES)})"])
    used = next((env[v] for v in PROFILE_VARS if env.get(v)), None)
    if used is None and profile is not None and profile.is_file():
        env[PROFILE_VARS[0]] = used = str(profile)
    domain = domain_from_env() if domain_id is None else int(domain_id)
    return RosEnv(env.get("RMW_IMPLEMENTATION") or RMW_DEFAULT, domain, rng.upper(), used)


def import_rclpy():
    """rclpy and the message packages the stage uses, or a ConfigError naming the extra."""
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
    return rclpy
