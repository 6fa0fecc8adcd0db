"""What the driver and the stand-in robot share: the loopback rule for the router endpoint, ROS
topic names, and the Zenoh session of a client of the router (the place in the rmw_zenoh network
that rmw_zenoh's own nodes reach: design.md, "Brief overview"; every sample goes through the
router, which routes between its clients and the peers connected to it)."""

from __future__ import annotations

import ipaddress
import json
import re

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"  # rmw_zenohd's port (DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5)
LOOPBACK_FORMS = "tcp/127.0.0.1:PORT, tcp/localhost:PORT, tcp/[::1]:PORT"
_TCP = re.compile(r"^tcp/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})$")
_TOPIC = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


def router_problem(endpoint) -> str | None:
    """Why ``endpoint`` is not a loopback TCP endpoint with a port, or None."""
    m = _TCP.match(endpoint) if isinstance(endpoint, str) else None
    if m is None:
        return f"{endpoint!r} is not tcp/HOST:PORT"
    if not 0 < int(m["port"]) <= 65535:
        return f"{endpoint!r} has no valid port"
    host = m["host"].strip("[]")
    if host == "localhost":
        return None
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    return None if loopback else f"{endpoint!r} is not on the loopback"


def topic_problem(name) -> str | None:
    """Why ``name`` is not a fully qualified ROS topic name (``/a/b``: tokens of letters, digits
    and ``_``, none starting with a digit, no empty token), or None."""
    if isinstance(name, str) and _TOPIC.match(name):
        return None
    return (f"{name!r} is not a fully qualified ROS topic name (/name or /ns/name: letters, "
            "digits and _, no token starting with a digit, no // or trailing /)")


def client_config(router: str):
    """A :class:`zenoh.Config`: a client of ``router`` only, listening nowhere, multicast
    scouting and gossip off, no shared-memory transport (nothing in /dev/shm)."""
    return zenoh_config("client", listen=[], connect=[router], gossip=False)


def zenoh_config(mode: str, *, listen: list[str], connect: list[str], gossip: bool):
    """A :class:`zenoh.Config` in ``mode`` on exactly these endpoints (checked by the caller),
    multicast scouting off, gossip as given, no shared-memory transport."""
    import zenoh

    conf = zenoh.Config()
    for key, value in (("mode", mode), ("listen/endpoints", listen), ("connect/endpoints", connect),
                       ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", gossip),
                       ("transport/shared_memory/enabled", False)):
        conf.insert_json5(key, json.dumps(value))
    return conf
