"""What the subscriber commands share: a client session that follows the network rules of
:mod:`amsipd.schema.network`, a collector of samples and liveliness changes, receive rates."""

from __future__ import annotations

import collections
import json
import time
from typing import Any

from ..errors import AmsipError, ConfigError
from ..schema.network import DEFAULT_ENDPOINT, check_endpoints, session_config
from ..schema.telemetry import ALIVE, KEY_PREFIX

RATE_WINDOW_S = 2.0


def check_robot(robot: str) -> str:
    if not robot or any(c in robot for c in "/?#$ \t\n"):
        raise ConfigError([f"--robot {robot!r}: <argument>: not a robot id "
                           f"(allowed: an id such as pa10-1, or * for every robot)"])
    return robot


def open_client(connect: str = DEFAULT_ENDPOINT, *, mode: str = "client"):
    """A session connected to ``connect`` (one loopback tcp endpoint), listening nowhere, with
    multicast scouting and gossip off. Raises ConfigError for a bad endpoint and AmsipError when
    nothing answers there."""
    import zenoh

    problems = check_endpoints("--connect", [connect], "<argument>", listen=False)
    if mode not in ("client", "peer"):
        problems.append(f"<argument>: --mode: {mode!r} (allowed: client, peer)")
    if problems:
        raise ConfigError([p.replace("--connect.0", "--connect") for p in problems])
    try:
        return zenoh.open(session_config(mode, [], [connect]))
    except Exception as e:
        raise AmsipError(f"cannot connect to {connect}: {e} (is amsipd running with telemetry "
                         f"enabled and listening there? see telemetry.listen)") from None


def decode(sample) -> Any:
    text = sample.payload.to_string()
    try:
        return json.loads(text)
    except ValueError:
        return {"_undecodable": text}


class Collector:
    """Samples (data and liveliness) from Zenoh's threads into a deque for the main thread."""

    def __init__(self, session, robot: str):
        self.q: collections.deque = collections.deque()
        sel = f"{KEY_PREFIX}/{robot}/**"
        self.subs = [session.declare_subscriber(sel, self._on_sample)]
        try:
            self.subs.append(session.liveliness().declare_subscriber(
                f"{KEY_PREFIX}/{robot}/{ALIVE}", self._on_alive, history=True))
        except Exception:  # liveliness is a nicety here
            pass

    def _on_sample(self, sample) -> None:
        try:
            self.q.append((str(sample.key_expr), time.time(), decode(sample)))
        except Exception:
            pass

    def _on_alive(self, sample) -> None:
        try:
            import zenoh

            alive = sample.kind == zenoh.SampleKind.PUT
            self.q.append((str(sample.key_expr), time.time(), {"alive": alive}))
        except Exception:
            pass

    def drain(self):
        while True:
            try:
                yield self.q.popleft()
            except IndexError:
                return

    def close(self) -> None:
        for s in self.subs:
            try:
                s.undeclare()
            except Exception:
                pass


class Rates:
    """Per-key receive times over the last RATE_WINDOW_S."""

    def __init__(self, window: float = RATE_WINDOW_S, start: float | None = None):
        self.window = window
        self.start = time.time() if start is None else start  # before a full window: divide by less
        self.times: dict[str, collections.deque] = collections.defaultdict(collections.deque)

    def add(self, k: str, t: float) -> None:
        self.times[k].append(t)

    def rates(self, now: float) -> dict[str, float]:
        out = {}
        for k, d in self.times.items():
            while d and d[0] < now - self.window:
                d.popleft()
            out[k] = len(d) / min(self.window, max(now - self.start, 0.5))
        return out


def should_stop(t0: float, duration_s: float | None, stop_event) -> bool:
    if stop_event is not None and stop_event.is_set():
        return True
    return duration_s is not None and time.monotonic() - t0 >= duration_s
