"""The network rules of docs/spec.md section 6, written once: every Zenoh session amsipd opens (the
daemon's, the subscribers', the tests') listens and connects on explicit loopback TCP endpoints
only (``tcp/127.0.0.1:PORT``, ``tcp/localhost:PORT``, ``tcp/[::1]:PORT``), with multicast
scouting and gossip off; an empty ``listen`` really means "listen nowhere" (Zenoh's own default
for a peer would be ``tcp/[::]:0``, so :func:`session_config` always writes the list).
"""

from __future__ import annotations

import ipaddress
import json
import re
from typing import Any, Iterable

from ..errors import ConfigError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ALLOWED_ENDPOINTS = "tcp/127.0.0.1:PORT, tcp/localhost:PORT, tcp/[::1]:PORT"

_ENDPOINT_RE = re.compile(r"^(?P<proto>[A-Za-z0-9+\-]+)/(?P<host>\[[^\]]*\]|[^:/\[\]]+):(?P<port>\d{1,5})$")


def endpoint_problem(endpoint: Any, *, listen: bool = True) -> str | None:
    """Why ``endpoint`` is not an allowed loopback TCP endpoint, or None if it is."""
    if not isinstance(endpoint, str):
        return f"{endpoint!r} is not a string"
    m = _ENDPOINT_RE.match(endpoint)
    if m is None:
        return f"{endpoint!r} is not an endpoint of the form PROTO/HOST:PORT"
    proto, host, port = m["proto"], m["host"], int(m["port"])
    if proto != "tcp":
        return f"{endpoint!r} uses {proto}, only tcp is allowed"
    if port > 65535 or (port == 0 and not listen):
        return f"{endpoint!r} has an invalid port {port}"
    if host == "localhost":
        return None
    bare = host[1:-1] if host.startswith("[") else host
    try:
        ip = ipaddress.ip_address(bare)
    except ValueError:
        return f"{endpoint!r}: host {host!r} is not an IP address or localhost"
    if ip.version == 6 and not host.startswith("["):
        return f"{endpoint!r}: an IPv6 address needs brackets"
    if ip.is_unspecified:
        return f"{endpoint!r} listens on every interface"
    if not ip.is_loopback:
        return f"{endpoint!r}: {host} is not a loopback address"
    return None


def check_endpoints(field: str, endpoints: Iterable[Any], source: str = "<telemetry>", *,
                    listen: bool = True) -> list[str]:
    """One problem line per bad endpoint, ``SOURCE: FIELD.I: what (allowed: ...)``."""
    if isinstance(endpoints, str):
        return [f"{source}: {field}: {endpoints!r} is a string, not a list of endpoints "
                f"(allowed: [{ALLOWED_ENDPOINTS}])"]
    out = []
    for i, e in enumerate(endpoints):
        why = endpoint_problem(e, listen=listen)
        if why is not None:
            out.append(f"{source}: {field}.{i}: {why} (allowed: {ALLOWED_ENDPOINTS})")
    return out


def zenoh_config(settings: Any, source: str = "<telemetry>"):
    """The :class:`zenoh.Config` of ``settings`` (a :class:`TelemetrySettings` or anything with
    ``mode``, ``listen`` and ``connect``); raises ConfigError naming ``telemetry.<field>``."""
    mode = getattr(settings, "mode", "peer")
    listen = list(getattr(settings, "listen", ()) or ())
    connect = list(getattr(settings, "connect", ()) or ())
    problems = []
    if mode not in ("peer", "client"):
        problems.append(f"{source}: telemetry.mode: {mode!r} is not a mode (allowed: peer, client)")
    problems += check_endpoints("telemetry.listen", getattr(settings, "listen", ()) or (), source)
    problems += check_endpoints("telemetry.connect", getattr(settings, "connect", ()) or (), source,
                                listen=False)
    if mode == "client" and not connect:
        problems.append(f"{source}: telemetry.connect: a client needs an endpoint to connect to "
                        f"(allowed: {ALLOWED_ENDPOINTS})")
    n = getattr(settings, "every_n_frames", 1)
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        problems.append(f"{source}: telemetry.every_n_frames: {n!r} (allowed: an integer >= 1)")
    if problems:
        raise ConfigError(problems)
    return session_config(mode, listen if mode == "peer" else [], connect)


def session_config(mode: str, listen: list[str], connect: list[str]):
    """A :class:`zenoh.Config` in ``mode`` with exactly these endpoints (checked by the caller),
    multicast scouting and gossip off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    # always written: an absent list would fall back to Zenoh's default tcp/[::]:0
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # no shared-memory transport: it creates /dev/shm/<n>.zenoh, which a SIGKILL leaves behind,
    # and JSON samples of a few hundred bytes over the loopback do not need it
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


ALLOWED_HOSTPORTS = "127.0.0.1:PORT, localhost:PORT, [::1]:PORT"


def hostport_problem(listen: Any) -> str | None:
    """Why ``listen`` is not a loopback ``HOST:PORT`` (by the rule of the Zenoh endpoints), or None."""
    why = (f"{listen!r} is not a string" if not isinstance(listen, str)
           else endpoint_problem("tcp/" + listen, listen=True))
    if why is None:
        return None
    return why.replace("'tcp/", "'").replace("an endpoint of the form PROTO/HOST:PORT",
                                             "of the form HOST:PORT")


def loopback_hostport(listen: Any, field: str = "telemetry.foxglove.listen",
                      source: str = "<telemetry>") -> tuple[str, int]:
    """(host, port) of a loopback ``HOST:PORT`` (a WebSocket server's address), by the same rule
    as the Zenoh endpoints; raises ConfigError naming ``field`` otherwise (port 0: any free)."""
    why = hostport_problem(listen)
    if why is not None:
        raise ConfigError([f"{source}: {field}: {why} (allowed: {ALLOWED_HOSTPORTS})"])
    host, port = listen.rsplit(":", 1)
    return (host[1:-1] if host.startswith("[") else host), int(port)
