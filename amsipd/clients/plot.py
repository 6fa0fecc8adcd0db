"""``amsipd plot``: the Figs. 11/15-style figures of a recording, JSON lines (``amsipd record``)
or MCAP (``amsipd record --out x.mcap``, or the ``run.mcap`` of ``amsipd run --out DIR``): the
MCAP file's JSON channels carry the same payloads, so both give the same figures."""

from __future__ import annotations

import collections
import json
import sys
from pathlib import Path
from typing import Callable

from ..errors import AmsipError
from ..schema.telemetry import topic_of
from .session import Follower


DPI = 90
MCAP_MAGIC = b"\x89MCAP"


def _mcap_lines(recording: Path):
    """(key, received_t, payload) of the JSON telemetry channels of an MCAP file (the channels
    of :mod:`amsipd.schema.viz`; the log time is the receive time)."""
    from mcap.reader import make_reader

    from ..schema.telemetry import key
    from ..schema.viz import TELEMETRY_TOPIC_OF

    with open(recording, "rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(topics=list(TELEMETRY_TOPIC_OF)):
            topic = TELEMETRY_TOPIC_OF[channel.topic]
            try:
                payload = json.loads(message.data)
            except ValueError:
                yield None, None, None
                continue
            robot = payload.get("robot_id") if isinstance(payload, dict) else None
            yield key(robot if isinstance(robot, str) else "?", topic), \
                message.log_time / 1e9, payload


def _is_mcap(recording: Path) -> bool:
    try:
        with open(recording, "rb") as f:
            return f.read(5) == MCAP_MAGIC
    except OSError:
        return False


def read_recording(recording: Path, note: Callable[[str], None] | None = None) -> list[dict]:
    """The records of a ``record`` file that belong to one daemon per robot (:class:`Follower`).
    A line that is not JSON, not a record, not of our schema or of another session is skipped
    and counted (``note`` gets one line with the counts and the first bad line). AmsipError for
    a file that cannot be read or holds no valid record."""
    recording = Path(recording)
    if _is_mcap(recording):
        return _read_mcap(recording, note)
    try:
        text = recording.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise AmsipError(f"{recording}: no such recording (give a .jsonl file written by "
                         f"amsipd record)") from None
    except (OSError, UnicodeDecodeError) as e:
        raise AmsipError(f"{recording}: cannot read the recording: {e}") from None
    records, bad, first_bad = [], collections.Counter(), None
    follow = Follower()
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        why = None
        try:
            rec = json.loads(line)
        except ValueError:
            why = "not JSON"
        if why is None and not (isinstance(rec, dict) and isinstance(rec.get("key"), str)
                                and isinstance(rec.get("received_t"), (int, float))
                                and isinstance(rec.get("payload"), dict)):
            why = "not a telemetry record"
        if why is None and not follow.accept(rec["key"], rec["payload"]):
            why = "another session or not of our schema"
        if why is not None:
            bad[why] += 1
            first_bad = first_bad or lineno
            continue
        records.append(rec)
    if bad:
        counts = ", ".join(f"{n} {why}" for why, n in bad.items())
        (note or (lambda m: print(m, file=sys.stderr)))(
            f"{recording}: skipped {sum(bad.values())} lines ({counts}; the first at line {first_bad})")
    if not records:
        raise AmsipError(f"{recording}: no telemetry record in it (a recording has one JSON object "
                         f"per line as written by amsipd record; was the daemon publishing? check "
                         f"with amsipd watch)")
    return records


def _read_mcap(recording: Path, note) -> list[dict]:
    records, bad = [], collections.Counter()
    follow = Follower()
    try:
        for k, rt, payload in _mcap_lines(recording):
            if k is None:
                bad["not JSON"] += 1
            elif not follow.accept(k, payload):
                bad["another session or not of our schema"] += 1
            else:
                records.append({"key": k, "received_t": rt, "payload": payload})
    except Exception as e:  # a truncated or foreign file
        raise AmsipError(f"{recording}: cannot read the MCAP recording: {e}") from None
    if bad:
        counts = ", ".join(f"{n} {why}" for why, n in bad.items())
        (note or (lambda m: print(m, file=sys.stderr)))(
            f"{recording}: skipped {sum(bad.values())} messages ({counts})")
    if not records:
        raise AmsipError(f"{recording}: no telemetry message in it (an MCAP recording of amsipd "
                         f"has JSON channels /amsip/index, /amsip/state, ...)")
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


def plot(recording: Path, out_dir: Path, *, note: Callable[[str], None] | None = None,
         series: dict | None = None) -> list[Path]:
    """``fig_index.png`` (S and E of the imaginary and actual arm over time, the Figs. 11/15
    analogue), ``fig_timing.png`` (period, wake-up lateness, lateness histogram) and
    ``fig_state.png`` (hand vs desired hand, tracking error) from a recording (JSONL or MCAP);
    a figure whose topic is missing is skipped with a message (to stderr or ``note``). Returns
    the files; ``series`` (a dict) gets the data each curve is drawn from, by figure and label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    note = note or (lambda m: print(m, file=sys.stderr))
    recording, out_dir = Path(recording), Path(out_dir)
    records = read_recording(recording, note)
    t0 = min(r["received_t"] for r in records)
    by: dict[tuple[str, str], list[dict]] = collections.defaultdict(list)
    for r in records:
        by[topic_of(r["key"])].append(r)
    robots = sorted({rb for rb, _ in by})
    out_dir.mkdir(parents=True, exist_ok=True)
    series = {} if series is None else series

    def keep(fig_name: str, what: str, *arrays) -> None:
        series[(fig_name, what)] = tuple(np.asarray(a, float) for a in arrays)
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
                        keep("fig_index.png", f"{rb} {arm} {c}", x, y)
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
                keep("fig_timing.png", f"{rb} period", x, y)
                drawn += 1
            x, y = _pairs(ts, ps, lambda p: p["lateness_s"])
            if x:
                ms = 1e3 * np.asarray(y)
                a_l.plot(x, ms, lw=0.8, label=label(rb, "wake-up lateness"))
                keep("fig_timing.png", f"{rb} lateness", x, y)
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
            keep("fig_state.png", f"{rb} hand", t, h, hd)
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
