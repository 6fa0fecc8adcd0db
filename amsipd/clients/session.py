"""What the subscriber commands share: a client session that follows the network rules of
:mod:`amsipd.schema.network`, a collector of samples and liveliness changes, receive rates."""

from __future__ import annotations

import collections
import contextlib
import json
import time
from typing import Any

from ..errors import AmsipError, ConfigError
from ..schema.network import DEFAULT_ENDPOINT, check_endpoints, session_config
from ..schema.telemetry import ALIVE, CONFIG, KEY_PREFIX, SCHEMA, key, payload_problem, topic_of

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
        self.session = session
        sel = f"{KEY_PREFIX}/{robot}/**"
        self.subs = [session.declare_subscriber(sel, self._on_sample)]
        try:
            self.subs.append(session.liveliness().declare_subscriber(
                f"{KEY_PREFIX}/{robot}/{ALIVE}/*", self._on_alive, history=True))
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


def alive_of(key_expr: str) -> tuple[str, str] | None:
    """(robot, zid) of a liveliness key ``amsip/<robot>/alive/<zid>``, else None."""
    parts = key_expr.split("/")
    if len(parts) == 4 and parts[0] == KEY_PREFIX and parts[2] == ALIVE:
        return parts[1], parts[3]
    return None


class Follower:
    """Keeps a client to one daemon per robot id: the one with Zenoh id ``zid`` when given, else
    the first one seen (its liveliness token, or its first valid sample). Samples that are not of
    our schema (``invalid``) or come from another session (``foreign``) are dropped and counted;
    ``others`` keeps the other zids seen per robot."""

    def __init__(self, zid: str | None = None):
        self.want = zid
        self.zids: dict[str, str] = {}
        self.others: dict[str, set[str]] = collections.defaultdict(set)
        self.invalid = 0
        self.foreign = 0

    def _follows(self, robot: str, zid: str) -> bool:
        if robot not in self.zids and (self.want is None or zid == self.want):
            self.zids[robot] = zid
        if self.zids.get(robot) == zid:
            return True
        self.others[robot].add(zid)
        self.foreign += 1
        return False

    def accept(self, key_expr: str, payload: Any) -> bool:
        """Whether a sample (data or liveliness) belongs to a followed daemon."""
        alive = alive_of(key_expr)
        if alive is not None:
            return self._follows(*alive)
        if payload_problem(key_expr, payload) is not None:
            self.invalid += 1
            return False
        return self._follows(topic_of(key_expr)[0], payload["zid"])

    def note(self) -> str:
        """What was dropped, for the end of a run ('' when nothing)."""
        parts = []
        if self.foreign:
            who = "; ".join(f"{r}: {', '.join(sorted(z))}" for r, z in self.others.items())
            parts.append(f"{self.foreign} samples of other sessions ({who})")
        if self.invalid:
            parts.append(f"{self.invalid} samples not of schema {SCHEMA}")
        return "ignored " + " and ".join(parts) if parts else ""


def query_config(session, robot: str, zid: str | None = None, timeout_s: float = 3.0) -> tuple[str, dict]:
    """(zid, effective configuration) of the daemon of ``robot``: the reply of the session whose
    Zenoh id is ``zid`` (a reply's replier id is set by Zenoh, not by the replier's payload), or
    the only one. AmsipError when none answers, or several do and no zid was given."""
    import zenoh

    replies = {}
    # every queryable answers (the default target asks only the "best" one, which may be a forger)
    for r in session.get(key(robot, CONFIG), target=zenoh.QueryTarget.ALL,
                         consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s):
        if r.ok is None or r.replier_id is None:
            continue
        try:
            replies[str(r.replier_id.zid)] = json.loads(r.ok.payload.to_string())
        except ValueError:
            continue
    if zid is not None:
        if zid not in replies:
            raise AmsipError(f"no answer from the daemon {zid} of robot {robot} (answered: "
                             f"{', '.join(replies) or 'none'})")
        return zid, replies[zid]
    if len(replies) != 1:
        raise AmsipError(f"{len(replies)} sessions answer for robot {robot} "
                         f"({', '.join(replies) or 'none'}): give --zid to choose one")
    return next(iter(replies.items()))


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


@contextlib.contextmanager
def subscription(connect: str, robot: str, mode: str = "client"):
    """A client session and a Collector of ``amsip/<robot>/**``, both closed on the way out."""
    check_robot(robot)
    session = open_client(connect, mode=mode)
    col = None
    try:
        col = Collector(session, robot)
        yield col
    finally:
        if col is not None:
            col.close()
        try:
            session.close()
        except Exception:
            pass


def until_stopped(duration_s: float | None, stop_event, period_s: float):
    """Yields the monotonic time every ``period_s`` until ``duration_s`` passes, ``stop_event``
    is set or Ctrl-C."""
    t0 = time.monotonic()
    try:
        while not should_stop(t0, duration_s, stop_event):
            yield time.monotonic()
            time.sleep(period_s)
    except KeyboardInterrupt:
        return
