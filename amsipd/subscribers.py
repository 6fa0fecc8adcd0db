"""The subscriber side of the telemetry: ``record`` to JSON lines, ``watch`` live, ``plot`` a
recording. Sessions follow SPEC section 6 like the daemon's (see :mod:`amsipd.telemetry`)."""

from __future__ import annotations

import collections
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, TextIO

from .errors import AmsipError, ConfigError
from .telemetry import (ALIVE, DEFAULT_ENDPOINT, KEY_PREFIX, TOPICS,
                        _raw_config, check_endpoints)

RATE_WINDOW_S = 2.0


def _check_robot(robot: str) -> str:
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
        return zenoh.open(_raw_config(mode, [], [connect]))
    except Exception as e:
        raise AmsipError(f"cannot connect to {connect}: {e} (is amsipd running with telemetry "
                         f"enabled and listening there? see telemetry.listen)") from None


def _topic_of(key: str) -> tuple[str, str]:
    """(robot, topic) of ``amsip/<robot>/<topic...>``."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == KEY_PREFIX:
        return parts[1], "/".join(parts[2:])
    return "?", key


def _decode(sample) -> Any:
    text = sample.payload.to_string()
    try:
        return json.loads(text)
    except ValueError:
        return {"_undecodable": text}


class _Collector:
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
            self.q.append((str(sample.key_expr), time.time(), _decode(sample)))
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


class _Rates:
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


def _should_stop(t0: float, duration_s: float | None, stop_event) -> bool:
    if stop_event is not None and stop_event.is_set():
        return True
    return duration_s is not None and time.monotonic() - t0 >= duration_s


# -- record ----------------------------------------------------------------------------------
def record(connect: str = DEFAULT_ENDPOINT, robot: str = "*", out: Path = Path("telemetry.jsonl"),
           duration_s: float | None = None, stop_event: threading.Event | None = None, *,
           mode: str = "client", progress: TextIO | None = None) -> int:
    """Write every sample under ``amsip/<robot>/**`` (and the liveliness changes of
    ``amsip/<robot>/alive``, payload ``{"alive": bool}``) to ``out`` as JSON lines
    ``{"key", "received_t", "payload"}`` until ``duration_s`` passes, ``stop_event`` is set or
    Ctrl-C; returns the number of lines written. A progress line (count, rate per topic) goes to
    stderr (or ``progress``) every second when that is a terminal."""
    _check_robot(robot)
    out = Path(out)
    progress = sys.stderr if progress is None else progress
    show = bool(getattr(progress, "isatty", lambda: False)())
    session = open_client(connect, mode=mode)
    n = 0
    rates = _Rates()
    col = None
    fh = None
    try:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fh = open(out, "w", encoding="utf-8")
        except OSError as e:
            raise AmsipError(f"{out}: cannot write the recording: {e.strerror}") from None
        col = _Collector(session, robot)

        def write_pending() -> None:
            nonlocal n
            for k, rt, payload in col.drain():
                fh.write(json.dumps({"key": k, "received_t": rt, "payload": payload},
                                    separators=(",", ":")) + "\n")
                n += 1
                topic = _topic_of(k)[1]
                if show and topic != ALIVE:
                    rates.add(topic, rt)

        t0 = last_flush = last_progress = time.monotonic()
        try:
            while not _should_stop(t0, duration_s, stop_event):
                write_pending()
                now = time.monotonic()
                if now - last_flush >= 0.5:
                    fh.flush()
                    last_flush = now
                if show and now - last_progress >= 1.0:
                    r = rates.rates(time.time())
                    per = "  ".join(f"{t} {v:.1f} Hz" for t, v in sorted(r.items()))
                    progress.write(f"\rrecorded {n} samples  {per}\x1b[K")
                    progress.flush()
                    last_progress = now
                time.sleep(0.02)
        except KeyboardInterrupt:
            pass
        col.close()
        write_pending()  # what arrived before the undeclare
        col = None
    finally:
        if col is not None:
            col.close()
        try:
            session.close()
        except Exception:
            pass
        if fh is not None:
            fh.close()
        if show:
            progress.write(f"\rrecorded {n} samples to {out}\x1b[K\n")
            progress.flush()
    return n


# -- watch -----------------------------------------------------------------------------------
def _pct(values: list[float], p: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(p / 100.0 * (len(s) - 1)))))]


def _num(x: Any) -> str:
    return f"{x:.3f}" if isinstance(x, (int, float)) and not isinstance(x, bool) else "-"


class _RobotView:
    def __init__(self, start: float):
        self.rates = _Rates(start=start)
        self.latest: dict[str, dict] = {}
        self.lateness: collections.deque = collections.deque()  # (received_t, lateness_s)
        self.alive: bool | None = None


class WatchView:
    """The state behind ``watch``: fed with samples, rendered as lines (separate from the
    session so it can be tested and reused)."""

    def __init__(self, start: float | None = None):
        self.start = time.time() if start is None else start
        self.robots: dict[str, _RobotView] = {}

    def feed(self, k: str, received_t: float, payload: Any) -> None:
        robot, topic = _topic_of(k)
        v = self.robots.get(robot) or self.robots.setdefault(robot, _RobotView(self.start))
        if topic == ALIVE:
            v.alive = bool(isinstance(payload, dict) and payload.get("alive"))
            return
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
        return str(st.get("lifecycle", "-")), ", ".join(map(str, faults)) or "none"

    def lines(self, now: float) -> list[str]:
        """The terminal page."""
        if not self.robots:
            return ["waiting for telemetry ..."]
        out = []
        for robot, v in sorted(self.robots.items()):
            alive = {True: "alive", False: "GONE", None: "?"}[v.alive]
            lifecycle, faults = self._status(v)
            out.append(f"robot {robot} [{alive}]  lifecycle {lifecycle}  faults {faults}")
            msg = v.latest.get("status", {}).get("message")
            if msg:
                out.append(f"  message: {msg}")
            r = v.rates.rates(now)
            out.append("  rates:  " + "  ".join(f"{t} {r.get(t, 0.0):6.1f} Hz" for t in TOPICS))
            p99, mx = self._lateness(v, now)
            tm = v.latest.get("timing", {})
            out.append(f"  timing: period {self._ms(tm.get('period_s'))}  lateness p99 "
                       f"{self._ms(p99)}  max {self._ms(mx)}  overruns {tm.get('overruns', '-')}")
            ix = v.latest.get("index", {})
            out.append(f"  index:  actual {self._eus(ix.get('actual'))}   imaginary "
                       f"{self._eus(ix.get('imaginary'))}")
            op = v.latest.get("optimizer")
            if op:
                out.append(f"  optimizer: generation {op.get('generation', '-')}  best "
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
            out.append(f"{time.strftime('%H:%M:%S')} {robot} {lifecycle} faults={faults} "
                       f"{rates} late_p99={self._ms(p99)} late_max={self._ms(mx)} "
                       f"S_act={_num(act.get('S'))} S_im={_num(im.get('S'))} "
                       f"E_act={_num(act.get('E'))} E_im={_num(im.get('E'))}")
        return out


def watch(connect: str = DEFAULT_ENDPOINT, robot: str = "*", duration_s: float | None = None,
          stream: TextIO = sys.stdout, stop_event: threading.Event | None = None, *,
          mode: str = "client") -> None:
    """A live view of ``amsip/<robot>/**``: redrawn at 2 Hz on a terminal, one summary line per
    robot per second otherwise. Stops after ``duration_s``, on ``stop_event`` or Ctrl-C."""
    _check_robot(robot)
    tty = bool(getattr(stream, "isatty", lambda: False)())
    interval = 0.5 if tty else 1.0
    session = open_client(connect, mode=mode)
    col = None
    view = WatchView()
    try:
        col = _Collector(session, robot)
        t0 = time.monotonic()
        last = t0 - interval
        try:
            while not _should_stop(t0, duration_s, stop_event):
                for k, rt, payload in col.drain():
                    view.feed(k, rt, payload)
                now = time.monotonic()
                if now - last >= interval:
                    last = now
                    if tty:
                        head = f"amsipd watch  {connect}  amsip/{robot}/**  (Ctrl-C to quit)"
                        stream.write("\x1b[H\x1b[J" + "\n".join([head, ""] +
                                                                 view.lines(time.time())) + "\n")
                    else:
                        stream.write("\n".join(view.summary(time.time())) + "\n")
                    stream.flush()
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    finally:
        if col is not None:
            col.close()
        try:
            session.close()
        except Exception:
            pass


# -- plot ------------------------------------------------------------------------------------
DPI = 90


def read_recording(recording: Path) -> list[dict]:
    """The records of a ``record`` file; AmsipError names the file and line of a bad one."""
    recording = Path(recording)
    try:
        text = recording.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise AmsipError(f"{recording}: no such recording (give a .jsonl file written by "
                         f"amsipd record)") from None
    except (OSError, UnicodeDecodeError) as e:
        raise AmsipError(f"{recording}: cannot read the recording: {e}") from None
    records = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError as e:
            raise AmsipError(f"{recording}:{lineno}: not JSON ({e.msg}); a recording has one "
                             f"JSON object per line as written by amsipd record") from None
        if not (isinstance(rec, dict) and isinstance(rec.get("key"), str)
                and isinstance(rec.get("received_t"), (int, float))
                and isinstance(rec.get("payload"), dict)):
            raise AmsipError(f"{recording}:{lineno}: not a telemetry record (expected "
                             f'{{"key": str, "received_t": number, "payload": {{...}}}})')
        records.append(rec)
    if not records:
        raise AmsipError(f"{recording}: empty recording (no samples; was the daemon publishing? "
                         f"check with amsipd watch)")
    return records


def _series(records: list[dict], t0: float) -> tuple[list[float], list[dict], str]:
    """Times and payloads of one (robot, topic): the controller's t if every sample has it,
    else the receive time from the first sample."""
    payloads = [r["payload"] for r in records]
    if all(isinstance(p.get("t"), (int, float)) for p in payloads):
        return [float(p["t"]) for p in payloads], payloads, "t [s]"
    return [r["received_t"] - t0 for r in records], payloads, "receive time [s]"


def _pairs(ts, payloads, get) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for t, p in zip(ts, payloads):
        try:
            y = get(p)
        except (KeyError, TypeError, IndexError, AttributeError):
            continue
        if isinstance(y, (int, float)) and not isinstance(y, bool):
            xs.append(t)
            ys.append(float(y))
    return xs, ys


def plot(recording: Path, out_dir: Path, *, note: Callable[[str], None] | None = None
         ) -> list[Path]:
    """``fig_index.png`` (S and E of the imaginary and actual arm over time, the Figs. 11/15
    analogue), ``fig_timing.png`` (period, wake-up lateness, lateness histogram) and
    ``fig_state.png`` (hand vs desired hand, tracking error) from a recording; a figure whose
    topic is missing is skipped with a message (to stderr or ``note``). Returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    note = note or (lambda m: print(m, file=sys.stderr))
    recording, out_dir = Path(recording), Path(out_dir)
    records = read_recording(recording)
    t0 = min(r["received_t"] for r in records)
    by: dict[tuple[str, str], list[dict]] = collections.defaultdict(list)
    for r in records:
        by[_topic_of(r["key"])].append(r)
    robots = sorted({rb for rb, _ in by})
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def label(robot: str, what: str) -> str:
        return f"{robot} {what}" if len(robots) > 1 else what

    def save(fig, name: str) -> None:
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        written.append(path)

    def skip(name: str, topic: str, why: str = "no samples") -> None:
        note(f"{recording}: {name} skipped: {why} on topic {topic!r} (amsip/<robot>/{topic})")

    def finish(fig, name: str, topic: str, drawn: int, why: str, axes, ncol: int = 1) -> bool:
        """Save a figure that got at least one curve (grid and legend on ``axes``); otherwise
        close it and note why it was skipped. True if it was drawn."""
        if not drawn:
            plt.close(fig)
            skip(name, topic, why)
            return False
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, ncol=ncol)
        save(fig, name)
        return True

    # index
    have = [rb for rb in robots if (rb, "index") in by]
    if not have:
        skip("fig_index.png", "index")
    else:
        fig, (a_s, a_e) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        drawn = 0
        for rb in have:
            ts, ps, xl = _series(by[(rb, "index")], t0)
            for arm, style in (("imaginary", "--"), ("actual", "-")):
                for ax, c in ((a_s, "S"), (a_e, "E")):
                    x, y = _pairs(ts, ps, lambda p: p[arm][c])
                    if x:
                        ax.plot(x, y, style, label=label(rb, f"{arm} arm"))
                        drawn += 1
        a_s.set_ylabel("S (AMSIP)")
        a_e.set_ylabel("E")
        a_e.set_xlabel(xl)
        a_s.set_title("Index of the imaginary and the actual arm")
        finish(fig, "fig_index.png", "index", drawn, "no actual/imaginary E or S values",
               (a_s, a_e))

    # timing
    have = [rb for rb in robots if (rb, "timing") in by]
    if not have:
        skip("fig_timing.png", "timing")
    else:
        fig, (a_p, a_l, a_h) = plt.subplots(3, 1, figsize=(8, 8))
        drawn = 0
        for rb in have:
            ts, ps, xl = _series(by[(rb, "timing")], t0)
            x, y = _pairs(ts, ps, lambda p: p["period_s"])
            if x:
                a_p.plot(x, 1e3 * np.asarray(y), lw=0.8, label=label(rb, "period"))
                drawn += 1
            x, y = _pairs(ts, ps, lambda p: p["lateness_s"])
            if x:
                ms = 1e3 * np.asarray(y)
                a_l.plot(x, ms, lw=0.8, label=label(rb, "wake-up lateness"))
                a_h.hist(ms, bins=min(60, max(5, len(ms) // 5)), alpha=0.7,
                         label=label(rb, f"p99 {np.percentile(ms, 99):.3f} ms, max "
                                         f"{ms.max():.3f} ms"))
                drawn += 1
            a_p.set_xlabel(xl)
            a_l.set_xlabel(xl)
        a_p.set_ylabel("period [ms]")
        a_p.ticklabel_format(axis="y", useOffset=False)
        a_l.set_ylabel("lateness [ms]")
        a_h.set_xlabel("lateness [ms]")
        a_h.set_ylabel("frames")
        a_p.set_title("Control loop timing")
        finish(fig, "fig_timing.png", "timing", drawn, "no period_s or lateness_s values",
               (a_p, a_l, a_h))

    # state
    have = [rb for rb in robots if (rb, "state") in by]
    if not have:
        skip("fig_state.png", "state")
    else:
        fig, (a_h, a_e) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        drawn = 0
        for rb in have:
            ts, ps, xl = _series(by[(rb, "state")], t0)
            rows = [(t, p["hand"], p["hand_desired"]) for t, p in zip(ts, ps)
                    if isinstance(p.get("hand"), list) and isinstance(p.get("hand_desired"), list)
                    and len(p["hand"]) == len(p["hand_desired"]) > 0]
            try:
                t = np.array([r[0] for r in rows], float)
                h = np.array([r[1] for r in rows], float)
                hd = np.array([r[2] for r in rows], float)
            except (ValueError, TypeError):
                continue  # ragged or non-numeric hands
            if not len(rows) or h.ndim != 2:
                continue
            for i in range(h.shape[1]):
                c = "xyz"[i] if i < 3 else str(i)
                line, = a_h.plot(t, h[:, i], "-", label=label(rb, f"hand {c}"))
                a_h.plot(t, hd[:, i], "--", color=line.get_color(),
                         label=label(rb, f"desired {c}"))
            a_e.plot(t, 1e3 * np.linalg.norm(h - hd, axis=1), label=label(rb, "|hand - desired|"))
            a_e.set_xlabel(xl)
            drawn += 1
        a_h.set_ylabel("hand position [m]")
        a_e.set_ylabel("tracking error [mm]")
        a_e.set_ylim(bottom=0)
        a_e.ticklabel_format(axis="y", useOffset=False)
        a_h.set_title("Hand and desired hand")
        finish(fig, "fig_state.png", "state", drawn,
               "no samples with hand and hand_desired of equal length", (a_h, a_e), ncol=2)
    return written
