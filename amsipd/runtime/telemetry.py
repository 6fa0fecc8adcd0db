"""The daemon's telemetry publisher over Zenoh: one publisher per topic of
:mod:`amsipd.schema.telemetry`, the liveliness token and the config queryable, on a session that
follows the network rules of :mod:`amsipd.schema.network`."""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from hal.text import foreign

from ..errors import AmsipError, ConfigError
from ..schema.daemon import DaemonConfig
from ..schema.network import DEFAULT_ENDPOINT, zenoh_config
from ..schema.telemetry import CONFIG, ROBOT_ID_RE, SCHEMA, TOPICS, alive_key, dumps, key

log = logging.getLogger("amsipd.telemetry")

ERROR_LOG_INTERVAL_S = 10.0


@dataclass(frozen=True)
class TelemetrySettings:
    mode: str = "peer"  # "peer" | "client"
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    connect: tuple[str, ...] = ()
    every_n_frames: int = 1


class _Base:
    """What Telemetry and NullTelemetry share: topic check, seq numbers, decimation."""

    def __init__(self, robot_id: str, every_n_frames: int = 1, zid: str = "0"):
        self.robot_id = robot_id
        self.zid = zid  # the session's Zenoh id: in every payload and in the liveliness token
        self.every_n_frames = max(1, int(every_n_frames))
        self.seq: dict[str, int] = {t: 0 for t in TOPICS}
        self.errors = 0
        self.closed = False

    def _stamp(self, topic: str, payload: dict) -> dict:
        n = self.seq[topic]
        self.seq[topic] = n + 1
        msg = dict(payload)
        msg["schema"] = SCHEMA
        msg["robot_id"] = self.robot_id
        msg["zid"] = self.zid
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

        if not isinstance(robot_id, str) or not ROBOT_ID_RE.match(robot_id):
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
            self.zid = str(self.session.zid())
            others = self._announced()
            if others:
                log.warning("telemetry: another session already announces robot %s (zid %s): two "
                            "daemons with one robot_id, or a peer posing as this one; subscribers "
                            "keep to this daemon's zid %s", robot_id,
                            ", ".join(foreign(z, 60) for z in others[:5]), self.zid)  # their keys
            self._token = self.session.liveliness().declare_token(alive_key(robot_id, self.zid))
            self._queryable = self.session.declare_queryable(key(robot_id, CONFIG),
                                                             self._on_query)
        except Exception as e:
            self.close()
            raise AmsipError(f"telemetry: cannot declare the keys under "
                             f"{key(robot_id, '')}: {e}") from None

    def _announced(self) -> list[str]:
        """The zids of other sessions whose liveliness token announces this robot now."""
        try:
            replies = self.session.liveliness().get(alive_key(self.robot_id, "*"), timeout=0.2)
            return sorted({str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok} - {self.zid})
        except Exception:  # liveliness is a nicety here
            return []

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


class Stamper(_Base):
    """Stamps payloads as :class:`Telemetry` does (schema, robot_id, zid, seq per topic), for
    the sinks that carry the same payloads elsewhere (the Foxglove JSON channels, MCAP)."""

    def stamp(self, topic: str, payload: dict) -> dict:
        if topic not in self.seq:
            self.seq[topic] = 0
        return self._stamp(topic, payload)

    def close(self) -> None:
        self.closed = True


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


def open_telemetry(cfg: DaemonConfig, effective_config: dict) -> Telemetry:
    """The daemon's telemetry session from its ``telemetry`` section."""
    t = cfg.telemetry
    # not to telemetry.ros2.router: a peer with gossip off is never reached by rmw_zenoh's
    # nodes; the ROS 2 stage opens a client session of the router itself (amsipd.ros2.publisher)
    return Telemetry(TelemetrySettings(mode=t.mode, listen=tuple(t.listen), connect=tuple(t.connect),
                                       every_n_frames=t.every_n_frames), cfg.robot_id, effective_config)


class TelemetryStage:
    """Publishing in a thread of its own, fed by the frame loop through a latest-value slot
    (:meth:`offer`): a slow or stuck publisher never holds up the frame loop, and a view that
    comes before the previous one was published replaces it (``dropped`` counts them).

    ``build(view) -> {topic: payload}`` makes the payloads; ``sinks`` get ``publish(topic,
    payload)`` for each."""

    def __init__(self, build, sinks: list, stall_s: float):
        self.build, self.sinks, self.stall_s = build, list(sinks), stall_s
        self._view = None
        self._wake = threading.Event()
        self.published = 0
        self.dropped = 0
        self.heartbeat_s = time.monotonic()
        self.started = False  # health() judges only a running part
        self.error: str | None = None

    def wake(self) -> None:
        """Wake the thread now (at a stop: it then sees the stop at once)."""
        self._wake.set()

    def offer(self, view) -> None:
        if self._view is not None:
            self.dropped += 1
        self._view = view
        self._wake.set()

    def run(self, stop: threading.Event) -> None:
        self.heartbeat_s = time.monotonic()
        self.started = True
        try:
            while not stop.is_set():
                self._wake.wait(0.1)
                self._wake.clear()
                self.heartbeat_s = time.monotonic()
                view, self._view = self._view, None
                if view is None:
                    continue
                for topic, payload in self.build(view).items():
                    for sink in self.sinks:
                        sink.publish(topic, payload)
                self.published += 1
                self.heartbeat_s = time.monotonic()
        except Exception as e:  # reported by health(); the supervisor stops the arm
            self.error = f"{type(e).__name__}: {e}"

    def health(self, now_s: float) -> str | None:
        if self.error is not None:
            return f"telemetry failed: {self.error}"
        age = now_s - self.heartbeat_s
        if self.started and age > self.stall_s:
            return (f"telemetry has shown no life for {age:.2f} s (limit "
                    f"supervisor.telemetry_s = {self.stall_s:g} s)")
        return None
