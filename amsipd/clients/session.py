"""What the subscriber commands share: a client session that follows the network rules of
:mod:`amsipd.schema.network`, a collector of samples and liveliness changes, receive rates."""

from __future__ import annotations

import collections
import contextlib
import json
import time
from typing import Any

from hal.text import foreign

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
    the one :func:`answering` names (its config queryable's replier id, set by Zenoh): decided
    for the robots found at the start by :func:`follower`, and for a robot seen later by
    ``resolve(robot) -> zid | None`` (None: no daemon answers for it yet; asked again after
    ``retry_s``; it raises ConfigError when several answer). Without ``resolve`` (a view fed by
    hand) the first one seen is followed. Samples that are not of our schema (``invalid``),
    come from another session (``foreign``) or from a robot no daemon answered for yet
    (``unconfirmed``) are dropped and counted; ``others`` keeps the other zids seen per robot."""

    def __init__(self, zid: str | None = None, resolve=None, retry_s: float = 2.0):
        self.want = zid
        self.resolve = resolve
        self.retry_s = retry_s
        self.zids: dict[str, str] = {}
        self.others: dict[str, set[str]] = collections.defaultdict(set)
        self.invalid = 0
        self.foreign = 0
        self.unconfirmed = 0
        self._ask_after: dict[str, float] = {}

    def _decide(self, robot: str, zid: str) -> None:
        if self.want is not None or self.resolve is None:
            if self.want is None or zid == self.want:
                self.zids[robot] = zid
            return
        now = time.monotonic()
        if now >= self._ask_after.get(robot, -float("inf")):
            self._ask_after[robot] = now + self.retry_s
            found = self.resolve(robot)
            if found is not None:
                self.zids[robot] = found

    def _follows(self, robot: str, zid: str) -> bool:
        if robot not in self.zids:
            self._decide(robot, zid)
        followed = self.zids.get(robot)
        if followed == zid:
            return True
        if followed is None and self.want is None:
            self.unconfirmed += 1
            self.others[robot].add(zid)
            return False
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
        """What was dropped, for the end of a run ('' when nothing); the zids as they came
        (a payload's zid is foreign text), escaped and cut."""
        parts = []
        if self.foreign or self.unconfirmed:
            who = "; ".join(f"{foreign(r, 40)}: {', '.join(foreign(z, 40) for z in sorted(zs)[:5])}"
                            f"{' ...' if len(zs) > 5 else ''}" for r, zs in list(self.others.items())[:5])
            if self.foreign:
                parts.append(f"{self.foreign} samples of other sessions")
            if self.unconfirmed:
                parts.append(f"{self.unconfirmed} samples of sessions no daemon's config "
                             f"queryable vouched for")
            parts[-1] += f" ({who})"
        if self.invalid:
            parts.append(f"{self.invalid} samples not of schema {SCHEMA}")
        return "ignored " + " and ".join(parts) if parts else ""


def answering(session, robot: str, timeout_s: float = 3.0) -> dict[str, dict[str, Any]]:
    """``{robot_id: {zid: effective configuration}}`` of every session whose config queryable
    answers under ``amsip/<robot>/config`` (``robot`` may be ``*``), by the reply's replier id:
    set by Zenoh, not by the replier's payload. Every queryable is asked (the default target
    asks only the "best" one, which may be a forger); a reply that is not JSON is no answer."""
    import zenoh

    found: dict[str, dict[str, Any]] = {}
    for r in session.get(key(robot, CONFIG), target=zenoh.QueryTarget.ALL,
                         consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s):
        if r.ok is None or r.replier_id is None:
            continue
        rid, topic = topic_of(str(r.ok.key_expr))
        if topic != CONFIG or (robot != "*" and rid != robot):
            continue
        try:
            found.setdefault(rid, {})[str(r.replier_id.zid)] = json.loads(r.ok.payload.to_string())
        except ValueError:
            continue
    return found


def choose(robot: str, replies: dict[str, Any], zid: str | None = None) -> str:
    """The zid to follow for ``robot`` among the sessions that answer for it (``replies``, of
    :func:`answering`): ``zid`` if given and among them, else the only one. ConfigError (exit 2)
    when several answer and no zid was given, naming them all; AmsipError when none does or
    ``zid`` is not among them."""
    names = ", ".join(sorted(replies)) or "none"
    if zid is not None:
        if zid not in replies:
            raise AmsipError(f"no answer from the daemon {zid} of robot {robot} (answered: {names})")
        return zid
    if len(replies) > 1:
        raise ConfigError([f"--robot {robot}: {len(replies)} sessions answer for robot {robot} "
                           f"({names}): give --zid to choose one (allowed: "
                           f"{' | '.join('--zid ' + z for z in sorted(replies))})"])
    if not replies:
        raise AmsipError(f"no daemon answers for robot {robot} (is amsipd running with telemetry "
                         f"enabled? is --robot its robot_id?)")
    return next(iter(replies))


def query_config(session, robot: str, zid: str | None = None, timeout_s: float = 3.0) -> tuple[str, dict]:
    """(zid, effective configuration) of the daemon of ``robot``: the reply of the session whose
    Zenoh id is ``zid``, or the only one (:func:`answering`, :func:`choose`)."""
    replies = {z: c for per in answering(session, robot, timeout_s).values() for z, c in per.items()}
    zid = choose(robot, replies, zid)
    return zid, replies[zid]


def follower(session, robot: str, zid: str | None = None, timeout_s: float = 3.0) -> Follower:
    """The :class:`Follower` of ``watch`` and ``record``: to ``zid`` when given; else to the one
    daemon that answers for each robot now, and for a robot that appears later the one that
    answers then. ConfigError naming them all when several answer for a robot (nothing shown or
    written: the caller asks before it shows anything)."""
    if zid is not None:
        return Follower(zid)

    def resolve(robot_id: str) -> str | None:
        replies = answering(session, robot_id, min(timeout_s, 1.0)).get(robot_id, {})
        return choose(robot_id, replies) if replies else None

    f = Follower(resolve=resolve)
    problems = []
    for robot_id, replies in sorted(answering(session, robot, timeout_s).items()):
        try:
            f.zids[robot_id] = choose(robot_id, replies)
        except ConfigError as e:
            problems += e.problems
    if problems:
        raise ConfigError(problems)
    return f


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
