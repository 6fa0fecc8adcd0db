"""``amsipd watch``: a live terminal view of a daemon's telemetry."""

from __future__ import annotations

import collections
import sys
import threading
import time
from typing import Any, TextIO

from ..schema.network import DEFAULT_ENDPOINT
from ..schema.telemetry import ALIVE, TOPICS, topic_of
from hal.text import foreign

from .session import RATE_WINDOW_S, Follower, Rates, alive_of, follower, subscription, until_stopped


def _pct(values: list[float], p: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(p / 100.0 * (len(s) - 1)))))]


def _num(x: Any) -> str:
    return f"{x:.3f}" if isinstance(x, (int, float)) and not isinstance(x, bool) else "-"


BAR_CHARS = 20


def job_line(st: Any) -> str:
    """The job topic's payload as one line: id, name, state, a bar of the path length done of
    the total, metres, the time left ("idle" with no job)."""
    if not isinstance(st, dict) or st.get("id") is None:
        return "idle"
    done, total = st.get("progress_m"), st.get("length_m")
    out = [foreign(st.get("id"), 40), foreign(st.get("name") or "-", 64), foreign(st.get("state"), 20)]
    if isinstance(done, (int, float)) and isinstance(total, (int, float)) and total > 0:
        frac = min(1.0, max(0.0, done / total))
        n = int(round(frac * BAR_CHARS))
        out.append(f"[{'#' * n}{' ' * (BAR_CHARS - n)}] {done:.3f}/{total:.3f} m ({100 * frac:.0f}%)")
    if isinstance(st.get("time_left_s"), (int, float)):
        out.append(f" {st['time_left_s']:.1f} s left")
    if st.get("cancel_requested"):
        out.append(" cancel requested")
    return " ".join(out)


def _job_summary(st: Any) -> str:
    if not isinstance(st, dict) or st.get("id") is None:
        return "job=idle"
    done, total = st.get("progress_m"), st.get("length_m")
    pct = (f":{100 * done / total:.0f}%" if isinstance(done, (int, float))
           and isinstance(total, (int, float)) and total > 0 else "")
    return f"job={foreign(st.get('id'), 40)}:{foreign(st.get('state'), 20)}{pct}"


class _RobotView:
    def __init__(self, start: float):
        self.rates = Rates(start=start)
        self.latest: dict[str, dict] = {}
        self.lateness: collections.deque = collections.deque()  # (received_t, lateness_s)
        self.alive: bool | None = None
        self.zid: str | None = None


class WatchView:
    """The state behind ``watch``: fed with samples, rendered as lines (separate from the
    session so it can be tested and reused)."""

    def __init__(self, start: float | None = None, follower: Follower | None = None):
        self.start = time.time() if start is None else start
        self.robots: dict[str, _RobotView] = {}
        self.follower = follower or Follower()

    def feed(self, k: str, received_t: float, payload: Any) -> None:
        """One sample; dropped unless it is of the daemon followed for its robot."""
        if not self.follower.accept(k, payload):
            return
        alive = alive_of(k)
        robot, topic = (alive[0], ALIVE) if alive else topic_of(k)
        v = self.robots.get(robot) or self.robots.setdefault(robot, _RobotView(self.start))
        if alive:
            v.alive = bool(isinstance(payload, dict) and payload.get("alive"))
            v.zid = alive[1]
            return
        v.zid = payload.get("zid")
        v.rates.add(topic, received_t)
        if isinstance(payload, dict):
            v.latest[topic] = payload
            if topic == "timing" and isinstance(payload.get("lateness_s"), (int, float)):
                v.lateness.append((received_t, float(payload["lateness_s"])))

    def _lateness(self, v: _RobotView, now: float) -> tuple[Any, Any]:
        while v.lateness and v.lateness[0][0] < now - RATE_WINDOW_S:
            v.lateness.popleft()
        tm = v.latest.get("timing", {})
        p99, mx = tm.get("lateness_p99_s"), tm.get("lateness_max_s")
        vals = [x for _, x in v.lateness]
        if not isinstance(p99, (int, float)) and vals:
            p99 = _pct(vals, 99)
        if not isinstance(mx, (int, float)) and vals:
            mx = max(vals)
        return p99, mx

    @staticmethod
    def _ms(x: Any) -> str:
        return f"{1e3 * x:.2f} ms" if isinstance(x, (int, float)) else "-"

    @staticmethod
    def _eus(d: Any) -> str:
        d = d if isinstance(d, dict) else {}
        return " ".join(f"{c}={_num(d.get(c))}" for c in "EUS")

    def _status(self, v: _RobotView) -> tuple[str, str]:
        st = v.latest.get("status", {})
        faults = st.get("faults") or []
        if not isinstance(faults, list):
            faults = [faults]
        return foreign(st.get("lifecycle", "-"), 40), foreign(", ".join(map(str, faults)) or "none")

    def lines(self, now: float) -> list[str]:
        """The terminal page."""
        if not self.robots:
            return ["waiting for telemetry ..."] + ([self.follower.note()] if self.follower.note() else [])
        out = [self.follower.note()] if self.follower.note() else []
        for robot, v in sorted(self.robots.items()):
            alive = {True: "alive", False: "GONE", None: "?"}[v.alive]
            lifecycle, faults = self._status(v)
            out.append(f"robot {foreign(robot, 60)} [{alive}] zid {foreign(v.zid or '?', 60)}  "
                       f"lifecycle {lifecycle}  faults {faults}")
            msg = v.latest.get("status", {}).get("message")
            if msg:
                out.append(f"  message: {foreign(msg)}")
            r = v.rates.rates(now)
            out.append("  rates:  " + "  ".join(f"{t} {r.get(t, 0.0):6.1f} Hz" for t in TOPICS))
            p99, mx = self._lateness(v, now)
            tm = v.latest.get("timing", {})
            out.append(f"  timing: period {self._ms(tm.get('period_s'))}  lateness p99 "
                       f"{self._ms(p99)}  max {self._ms(mx)}  overruns "
                       f"{foreign(tm.get('overruns', '-'), 20)}")
            ix = v.latest.get("index", {})
            out.append(f"  index:  actual {self._eus(ix.get('actual'))}   imaginary "
                       f"{self._eus(ix.get('imaginary'))}")
            if "job" in v.latest:
                out.append(f"  job:    {job_line(v.latest['job'])}")
            op = v.latest.get("optimizer")
            if op:
                out.append(f"  optimizer: generation {foreign(op.get('generation', '-'), 20)}  best "
                           f"{_num(op.get('best'))}  mean {_num(op.get('mean'))}  eval "
                           f"{self._ms(op.get('eval_time_s'))}")
        return out

    def summary(self, now: float) -> list[str]:
        """One line per robot (the non-terminal form)."""
        if not self.robots:
            return [f"{time.strftime('%H:%M:%S')} waiting for telemetry"]
        out = []
        for robot, v in sorted(self.robots.items()):
            r = v.rates.rates(now)
            lifecycle, faults = self._status(v)
            p99, mx = self._lateness(v, now)
            ix = v.latest.get("index", {})
            act = ix.get("actual") if isinstance(ix.get("actual"), dict) else {}
            im = ix.get("imaginary") if isinstance(ix.get("imaginary"), dict) else {}
            rates = " ".join(f"{t}={r.get(t, 0.0):.1f}Hz" for t in TOPICS)
            out.append(f"{time.strftime('%H:%M:%S')} {foreign(robot, 60)} {lifecycle} faults={faults} "
                       f"{rates} late_p99={self._ms(p99)} late_max={self._ms(mx)} "
                       f"S_act={_num(act.get('S'))} S_im={_num(im.get('S'))} "
                       f"E_act={_num(act.get('E'))} E_im={_num(im.get('E'))} "
                       f"{_job_summary(v.latest.get('job'))} zid={foreign(v.zid or '?', 60)}")
        return out


def watch(connect: str = DEFAULT_ENDPOINT, robot: str = "*", duration_s: float | None = None,
          stream: TextIO | None = None, stop_event: threading.Event | None = None, *,
          mode: str = "client", zid: str | None = None) -> None:
    """A live view of one daemon per robot under ``amsip/<robot>/**``: the one with Zenoh id
    ``zid``, or the one whose config queryable answers (:func:`~.session.follower`; ConfigError
    before anything is shown when several answer for a robot), its zid on every page and line;
    redrawn at 2 Hz on a terminal, one summary line per robot per second otherwise. Stops after
    ``duration_s``, on ``stop_event`` or Ctrl-C."""
    stream = sys.stdout if stream is None else stream  # the one of the call, not of the import
    tty = bool(getattr(stream, "isatty", lambda: False)())
    interval = 0.5 if tty else 1.0
    with subscription(connect, robot, mode) as col:
        view = WatchView(follower=follower(col.session, robot, zid))
        last = time.monotonic() - interval
        for now in until_stopped(duration_s, stop_event, 0.05):
            for k, rt, payload in col.drain():
                view.feed(k, rt, payload)
            if now - last < interval:
                continue
            last = now
            if tty:
                head = f"amsipd watch  {connect}  amsip/{robot}/**  (Ctrl-C to quit)"
                stream.write("\x1b[H\x1b[J" + "\n".join([head, ""] + view.lines(time.time())) + "\n")
            else:
                stream.write("\n".join(view.summary(time.time())) + "\n")
            stream.flush()
