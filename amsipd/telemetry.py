"""Telemetry of the daemon over Zenoh (publisher side).

Network rules (SPEC section 6): every session listens and connects on explicit loopback TCP
endpoints only (``tcp/127.0.0.1:PORT``, ``tcp/localhost:PORT``, ``tcp/[::1]:PORT``), multicast
scouting and gossip are off, and an empty ``listen`` really means "listen nowhere" (Zenoh's own
default for a peer would be ``tcp/[::]:0``, so :func:`zenoh_config` always writes the list).

Key space, for a robot ``<id>``::

    amsip/<id>/state       t, q, qdot, hand, hand_desired
    amsip/<id>/index       t, actual: {E, U, S}, imaginary: {E, U, S}
    amsip/<id>/optimizer   t, generation, best, mean, q_target, eval_time_s
    amsip/<id>/timing      t, period_s, lateness_s, lateness_p99_s, lateness_max_s, stage_s: {..},
                           overruns
    amsip/<id>/status      t, lifecycle, faults: [..], message
    amsip/<id>/alive       liveliness token (present while the daemon runs)
    amsip/<id>/config      queryable: the effective configuration as JSON

Every sample is a UTF-8 JSON object (encoding ``application/json``) with the topic's fields plus
``schema`` (:data:`SCHEMA`), ``robot_id`` and ``seq`` (a per-topic counter from 0, so a gap shows
a lost sample). ``t`` is the controller's clock in seconds; the fields listed are the schema's,
extra fields are allowed and subscribers ignore what they do not know.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
import threading
import time
from dataclasses import dataclass
from typing import Any, Iterable

from .errors import AmsipError, ConfigError

log = logging.getLogger("amsipd.telemetry")

SCHEMA = "amsipd.telemetry/1"
KEY_PREFIX = "amsip"
TOPICS: dict[str, tuple[str, ...]] = {
    "state": ("t", "q", "qdot", "hand", "hand_desired"),
    "index": ("t", "actual", "imaginary"),
    "optimizer": ("t", "generation", "best", "mean", "q_target", "eval_time_s"),
    "timing": ("t", "period_s", "lateness_s", "lateness_p99_s", "lateness_max_s", "stage_s",
               "overruns"),
    "status": ("t", "lifecycle", "faults", "message"),
}
ALIVE = "alive"
CONFIG = "config"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ALLOWED_ENDPOINTS = "tcp/127.0.0.1:PORT, tcp/localhost:PORT, tcp/[::1]:PORT"
ERROR_LOG_INTERVAL_S = 10.0

_ENDPOINT_RE = re.compile(r"^(?P<proto>[A-Za-z0-9+\-]+)/(?P<host>\[[^\]]*\]|[^:/\[\]]+):(?P<port>\d{1,5})$")
_ROBOT_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass(frozen=True)
class TelemetrySettings:
    mode: str = "peer"  # "peer" | "client"
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    connect: tuple[str, ...] = ()
    every_n_frames: int = 1


def key(robot_id: str, topic: str) -> str:
    """``amsip/<robot_id>/<topic>``."""
    return f"{KEY_PREFIX}/{robot_id}/{topic}"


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
    return _raw_config(mode, listen if mode == "peer" else [], connect)


def _raw_config(mode: str, listen: list[str], connect: list[str]):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    # always written: an absent list would fall back to Zenoh's default tcp/[::]:0
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def _jsonable(o: Any) -> Any:
    """json.dumps ``default``: numpy arrays and scalars, tuples inside sets, dataclasses."""
    tolist = getattr(o, "tolist", None)
    if tolist is not None:
        return tolist()
    item = getattr(o, "item", None)
    if item is not None:
        return item()
    if isinstance(o, (set, frozenset)):
        return sorted(o, key=str)
    if hasattr(o, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(o)
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    return str(o)


def dumps(payload: Any) -> str:
    return json.dumps(payload, default=_jsonable, separators=(",", ":"))


class _Base:
    """What Telemetry and NullTelemetry share: topic check, seq numbers, decimation."""

    def __init__(self, robot_id: str, every_n_frames: int = 1):
        self.robot_id = robot_id
        self.every_n_frames = max(1, int(every_n_frames))
        self.seq: dict[str, int] = {t: 0 for t in TOPICS}
        self.errors = 0
        self.closed = False

    def due(self, frame: int) -> bool:
        """True on every ``every_n_frames``-th frame (frame 0 included): the decimation of the
        per-frame topics. ``every_n_frames`` may be changed at run time (SIGHUP)."""
        return frame % self.every_n_frames == 0

    def _stamp(self, topic: str, payload: dict) -> dict:
        n = self.seq[topic]
        self.seq[topic] = n + 1
        msg = dict(payload)
        msg["schema"] = SCHEMA
        msg["robot_id"] = self.robot_id
        msg["seq"] = n
        return msg

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:  # pragma: no cover - overridden
        self.closed = True


class Telemetry(_Base):
    """The daemon's Zenoh session: one publisher per topic, the liveliness token and the config
    queryable. :meth:`publish` never raises; failures are counted in ``errors`` and logged at
    most once per 10 s. Opening raises ConfigError (bad settings) or AmsipError (Zenoh could not
    open, e.g. the port is taken)."""

    def __init__(self, settings: Any, robot_id: str, effective_config: dict):
        import zenoh

        if not isinstance(robot_id, str) or not _ROBOT_RE.match(robot_id):
            raise ConfigError([f"<telemetry>: robot_id: {robot_id!r} cannot be a key segment "
                               f"(allowed: letters, digits, _ and -)"])
        conf = zenoh_config(settings)
        super().__init__(robot_id, getattr(settings, "every_n_frames", 1))
        self._zenoh = zenoh
        self._lock = threading.Lock()
        self._last_log = -float("inf")
        self._suppressed = 0
        self._config_json = dumps(effective_config)
        self._publishers: dict[str, Any] = {}
        self._token = None
        self._queryable = None
        try:
            self.session = zenoh.open(conf)
        except Exception as e:  # zenoh.ZError
            where = ", ".join(list(getattr(settings, "listen", ())) +
                              list(getattr(settings, "connect", ()))) or "no endpoint"
            raise AmsipError(f"telemetry: cannot open the Zenoh session ({settings.mode} on "
                             f"{where}): {e} (is another amsipd using the port? change "
                             f"telemetry.listen)") from None
        try:
            enc = zenoh.Encoding.APPLICATION_JSON
            for topic in TOPICS:
                self._publishers[topic] = self.session.declare_publisher(
                    key(robot_id, topic), encoding=enc,
                    congestion_control=zenoh.CongestionControl.DROP)
            self._token = self.session.liveliness().declare_token(key(robot_id, ALIVE))
            self._queryable = self.session.declare_queryable(key(robot_id, CONFIG),
                                                             self._on_query)
        except Exception as e:
            self.close()
            raise AmsipError(f"telemetry: cannot declare the keys under "
                             f"{key(robot_id, '')}: {e}") from None

    # -- config queryable --------------------------------------------------------------------
    def set_effective_config(self, effective_config: dict) -> None:
        """Replace what the config queryable answers (after a SIGHUP reload)."""
        self._config_json = dumps(effective_config)

    def _on_query(self, query) -> None:
        try:
            query.reply(key(self.robot_id, CONFIG), self._config_json,
                        encoding=self._zenoh.Encoding.APPLICATION_JSON)
        except Exception as e:  # a callback in Zenoh's thread: never let it escape
            self._error(f"config query: {e}")

    # -- publishing --------------------------------------------------------------------------
    def publish(self, topic: str, payload: dict) -> None:
        """Stamp and put one sample; cheap (non-blocking put, congestion control DROP) and never
        raising."""
        try:
            pub = self._publishers.get(topic)
            if pub is None:
                if self.closed:
                    return
                raise KeyError(f"unknown topic {topic!r} (allowed: {', '.join(TOPICS)})")
            with self._lock:
                msg = self._stamp(topic, payload)
            pub.put(dumps(msg))
        except Exception as e:
            self._error(f"publish {topic}: {e}")

    def _error(self, what: str) -> None:
        self.errors += 1
        now = time.monotonic()
        if now - self._last_log >= ERROR_LOG_INTERVAL_S:
            more = f" ({self._suppressed} more since the last report)" if self._suppressed else ""
            log.warning("telemetry: %s; %d errors so far%s", what, self.errors, more)
            self._last_log = now
            self._suppressed = 0
        else:
            self._suppressed += 1

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent."""
        if self.closed:
            return
        self.closed = True
        pubs, self._publishers = self._publishers, {}
        for obj in [*pubs.values(), self._token, self._queryable]:
            if obj is not None:
                try:
                    obj.undeclare()
                except Exception:
                    pass
        self._token = self._queryable = None
        session = getattr(self, "session", None)
        if session is not None:
            try:
                session.close()
            except Exception:
                pass


class NullTelemetry(_Base):
    """A stand-in with Telemetry's methods and no network: ``last[topic]`` is the last stamped
    payload, ``count[topic]`` how many were published."""

    def __init__(self, settings: Any = None, robot_id: str = "test",
                 effective_config: dict | None = None):
        super().__init__(robot_id, getattr(settings, "every_n_frames", 1))
        self.effective_config = effective_config or {}
        self.last: dict[str, dict] = {}
        self.count: dict[str, int] = {t: 0 for t in TOPICS}

    def set_effective_config(self, effective_config: dict) -> None:
        self.effective_config = effective_config

    def publish(self, topic: str, payload: dict) -> None:
        if self.closed:
            return
        if topic not in TOPICS:
            self.errors += 1
            return
        try:
            msg = json.loads(dumps(self._stamp(topic, payload)))  # what a subscriber would see
        except Exception:
            self.errors += 1
            return
        self.last[topic] = msg
        self.count[topic] += 1

    def close(self) -> None:
        self.closed = True
