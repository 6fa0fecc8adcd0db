"""Timing of the daemon's loops on this machine: the 33 Hz frame clock (camera, one GA
generation, telemetry) and the control loop (default 500 Hz), as a thread of the daemon and as a
process of its own (``loop.control_isolation``, issue 23), measured in the same run.

    python bench/bench_loop.py --minutes M [--control-hz 500] [--json] [--isolation thread,process]
                               [--optimizer-isolation process] [--config FILE]
                               [--set DOTTED.KEY=VALUE ...] [--plot FILE.png]
    python bench/bench_loop.py --report SAVED_OUTPUT [--plot FILE.png]

``--isolation`` is the control loop's (the optimizer's is ``--optimizer-isolation``, in a
process as shipped). Each runs the daemon in this process for M minutes on
config/planar4_sim.yaml (or ``--config``) with the simulated arm and telemetry on a free loopback
port; the first 5 s (start-up) are not counted. Besides the lateness, each run reports the
control cycle's own CPU time (thread time) and a GIL probe: a thread beside the control loop (in
its process, or in the daemon for the thread) that wakes ``--gil-probe-hz`` times a second (200;
0: none); how much later than the machine's probe it wakes is how long it waited for the
interpreter lock. Next to each run, ``bench/probe.py`` (a process that does nothing but wake up every
control period, SCHED_FIFO above the daemon), one pinned to each CPU, measures the machine itself: a daemon
stall (a wake-up >= 2 ms late) that overlaps a stall of either probe is the machine's
(hypervisor, kernel), not the daemon's code; the largest that overlaps none is the loop's "own
max". One probe is not enough: the hypervisor takes one vCPU at a time, and a probe on the other
sees nothing. The probes wake at the control loop's period: a percentile of lateness counts late
wake-ups among all wake-ups, and a machine stall makes one late wake-up at any rate, so a probe
twice as fast as the loop has half the share of late ones and a p99 that is not comparable. The probe's p50/p99 in the tables are the worse CPU's; the report also has each
CPU's and its steal time (/proc/stat) over the run. Prints tables and a JSON report
(every stall with its deadline); ``--plot FILE.png`` draws the stalls over time; ``--report``
scores, prints and plots a saved output again without measuring.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from amsipd.runtime.service import Service  # noqa: E402
from amsipd.runtime.telemetry import open_telemetry  # noqa: E402
from amsipd.schema.daemon import load_daemon_config  # noqa: E402

WARMUP_S = 5.0
STALL_S = 2e-3  # a wake-up this late is a stall event (kept with its deadline)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stats(late: np.ndarray, work: np.ndarray, missed: np.ndarray, period_s: float) -> dict:
    return {
        "cycles": int(late.size), "overruns": int(missed.sum()),
        "lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
        "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
        "lateness_max_ms": float(late.max() * 1e3),
        "work_p99_ms": float(np.percentile(work, 99) * 1e3),
        "work_max_ms": float(work.max() * 1e3),
        "cycles_working_over_period": int((work > period_s).sum()),
        "period_ms": period_s * 1e3,
    }


def measure(isolation: str, minutes: float, control_hz: float, config: Path,
            extra: list[str], optimizer_isolation: str = "process", gil_probe_hz: float = 200.0) -> dict:
    from amsipd.runtime.control_process import GIL_PROBE_ENV

    if gil_probe_hz > 0:
        os.environ[GIL_PROBE_ENV] = f"{gil_probe_hz:g}"
    else:
        os.environ.pop(GIL_PROBE_ENV, None)
    sets = [f"loop.control_isolation={isolation}", f"optimizer.isolation={optimizer_isolation}",
            f"loop.control_rate_hz={control_hz}", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]",
            "loop.stats_interval_s=60", *extra]
    cfg = load_daemon_config(config, sets)
    duration = minutes * 60 + WARMUP_S
    d = Service(cfg, config, sets, duration_s=duration, telemetry_factory=open_telemetry,
                keep_samples_s=duration + 5)
    prio = cfg.realtime.sched_fifo_priority + 1 if cfg.realtime.sched_fifo_priority > 0 else 0
    probes = [subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "probe.py"), "--seconds", f"{duration + 10:.1f}",
         "--priority", str(prio), "--threshold-ms", "1", "--cpu", str(cpu),
         "--period-ms", f"{1e3 / control_hz:g}"],
        stdout=subprocess.PIPE, text=True) for cpu in sorted(os.sched_getaffinity(0))]
    steal0 = steal_s()
    t0 = time.monotonic()
    code = d.run()
    out = {"exit_code": code, "wall_s": time.monotonic() - t0}
    out["steal_s_per_cpu"] = [round(b - a, 3) for a, b in zip(steal0, steal_s())]
    probe_outs = [json.loads(p.communicate()[0]) for p in probes]
    counted_from = d.t_ready + WARMUP_S
    p_ev, out["probe"] = probes_window(probe_outs, counted_from)
    out["counted_from_monotonic_s"] = counted_from
    out["stall_events"] = {"probe": p_ev.tolist()}
    if code != 0 or d.t_ready is None or time.monotonic() - d.t_ready < WARMUP_S + 1.0:
        sys.exit(f"the daemon ended with exit {int(code)} before the run was long enough to "
                 f"measure: {d.fault}")
    loop_windows(out, d, cfg.loop.frame_rate_hz, control_hz, counted_from)
    score(out)
    gil_and_cpu(out, d, control_hz)
    return out


def gil_and_cpu(out: dict, d, control_hz: float) -> None:
    """The control cycle's CPU time and the GIL probe's lateness, after the warm-up window."""
    st = d.control_stats
    k = min(st.n, st.cpu.shape[0])
    cpu = st.cpu[(st.n - k + np.arange(k)) % st.cpu.shape[0]][int(WARMUP_S * control_hz):]
    out["control"]["cpu_p50_ms"] = float(np.percentile(cpu, 50) * 1e3) if cpu.size else None
    out["control"]["cpu_p99_ms"] = float(np.percentile(cpu, 99) * 1e3) if cpu.size else None
    out["control"]["cpu_mean_ms"] = float(cpu.mean() * 1e3) if cpu.size else None
    out["control"]["cpu_max_ms"] = float(cpu.max() * 1e3) if cpu.size else None
    g = d.gil_stats
    hz = float(os.environ.get("AMSIPD_GIL_PROBE") or 0.0)
    late = g.window()[0][int(WARMUP_S * hz):] if g is not None and g.n else np.zeros(0)
    out["gil_probe"] = {"wakeups": int(late.size),
                        "lateness_p50_ms": float(np.percentile(late, 50) * 1e3) if late.size else None,
                        "lateness_p99_ms": float(np.percentile(late, 99) * 1e3) if late.size else None,
                        "lateness_max_ms": float(late.max() * 1e3) if late.size else None}


def steal_s() -> list[float]:
    """Each CPU's steal time so far (s): /proc/stat's 8th column, the time the hypervisor ran
    something else while this guest's vCPU wanted to run."""
    tick = os.sysconf("SC_CLK_TCK")
    with open("/proc/stat") as f:
        rows = [ln.split() for ln in f if ln.startswith("cpu") and ln[3].isdigit()]
    return [int(r[8]) / tick for r in rows]


def probes_window(probe_outs: list[dict], counted_from: float) -> tuple[np.ndarray, dict]:
    """One probe per CPU: the union of their stall events, and a summary whose p50/p99 are the
    worse CPU's (a daemon thread runs on either), with each CPU's own in ``per_cpu``."""
    per = [probe_window(dict(p), counted_from) for p in probe_outs]
    ev = np.concatenate([e for e, _ in per]) if per else np.zeros((0, 2))
    ev = ev[np.argsort(ev[:, 0])] if len(ev) else ev.reshape(-1, 2)
    summary = max((s for _, s in per), key=lambda s: s["lateness_p99_ms"])
    out = {**summary, "cycles": sum(s["cycles"] for _, s in per),
           "lateness_p50_ms": max(s["lateness_p50_ms"] for _, s in per),
           "lateness_max_ms": max(s["lateness_max_ms"] for _, s in per),
           "stalls_over_2ms": int((ev[:, 1] >= 2.0).sum()), "stalls_over_5ms": int((ev[:, 1] >= 5.0).sum()),
           "stalls_over_10ms": int((ev[:, 1] >= 10.0).sum()),
           "per_cpu": [{k: s[k] for k in ("cpu", "lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms",
                                          "stalls_over_2ms")} for _, s in per]}
    return ev, out


def probe_window(probe_out: dict, counted_from: float) -> tuple[np.ndarray, dict]:
    """The probe's stall events (monotonic s, ms) from ``counted_from`` on, and its summary over
    that window (its events are every wake-up >= 1 ms late)."""
    p_ev = np.array([e for e in probe_out.pop("events") if e[0] >= counted_from]).reshape(-1, 2)
    probe_out["lateness_max_ms"] = float(p_ev[:, 1].max()) if len(p_ev) else \
        min(probe_out["lateness_max_ms"], 1.0)
    return p_ev, {**probe_out, "stalls_over_2ms": int((p_ev[:, 1] >= 2.0).sum()),
                  "stalls_over_5ms": int((p_ev[:, 1] >= 5.0).sum()),
                  "stalls_over_10ms": int((p_ev[:, 1] >= 10.0).sum())}


def loop_windows(out: dict, d, frame_hz: float, control_hz: float, counted_from: float) -> None:
    """``out["frame"]``, ``out["control"]`` and their stall events after the warm-up window."""
    for name, st, rate in (("frame", d.frame_stats, frame_hz), ("control", d.control_stats, control_hz)):
        late, work, missed = st.window()
        skip = int(WARMUP_S * rate)
        out[name] = stats(late[skip:], work[skip:], missed[skip:], 1.0 / rate)
        out[name]["overruns_including_start_up"] = st.overruns
        dl, lt = st.events()
        keep = dl / 1e9 >= counted_from
        out["stall_events"][name] = np.c_[dl[keep] / 1e9, lt[keep] * 1e3].tolist()


def coincides(deadline_s: float, late_s: float, probe_events: np.ndarray) -> bool:
    """The machine stalled while this thread waited: a probe stall [deadline, deadline +
    lateness] overlaps this one's [deadline, wake-up]."""
    if probe_events.size == 0:
        return False
    start, end = probe_events[:, 0], probe_events[:, 0] + probe_events[:, 1] / 1e3
    return bool(np.any((start <= deadline_s + late_s) & (end >= deadline_s)))


def score(run: dict) -> None:
    """Per loop of one run: stalls >= 2 ms, how many overlap a machine (probe) stall, and the
    largest that does not ("own")."""
    p_ev = np.array(run["stall_events"]["probe"]).reshape(-1, 2)
    for name in ("frame", "control"):
        ev = np.array(run["stall_events"][name]).reshape(-1, 2)
        with_machine = np.array([coincides(t, L / 1e3, p_ev) for t, L in ev], bool)
        run[name]["stalls_over_2ms"] = int(ev.shape[0])
        run[name]["stalls_with_machine_stall"] = int(with_machine.sum())
        own = ev[~with_machine, 1]
        run[name]["own_stall_max_ms"] = float(own.max()) if own.size else 0.0


def plot(report: dict, path: Path) -> None:
    """Every stall (wake-up >= 2 ms late) of the frame loop, the control loop and the machine
    probe over the run, one panel per isolation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = report["runs"]
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 3.2 * len(runs)), squeeze=False)
    for ax, (iso, r) in zip(axes[:, 0], runs.items()):
        ev = r["stall_events"]
        t0 = r["counted_from_monotonic_s"]
        for name, style in (("probe", dict(c="0.6", marker=".", s=8)),
                            ("control", dict(c="tab:blue", marker="x", s=14)),
                            ("frame", dict(c="tab:red", marker="o", s=18))):
            e = np.array(ev[name]).reshape(-1, 2)
            e = e[e[:, 1] >= STALL_S * 1e3] if name == "probe" else e
            ax.scatter((e[:, 0] - t0) / 60, e[:, 1], label=f"{name} ({len(e)})", **style)
        ax.axhline(10, c="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_ylabel("wake-up lateness (ms)")
        ax.set_title(f"loop.control_isolation={iso}: stalls >= 2 ms "
                     f"(frame max {r['frame']['lateness_max_ms']:.1f} ms, "
                     f"probe max {r['probe']['lateness_max_ms']:.1f} ms)")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time in the run (min)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_tables(report: dict) -> None:
    print(f"{'isolation':10} {'loop':8} {'cycles':>8} {'late p50':>9} {'late p99':>9} "
          f"{'late max':>9} {'overruns':>8} {'work p99':>9}")
    for iso, r in report["runs"].items():
        for loop in ("frame", "control"):
            s = r[loop]
            print(f"{iso:10} {loop:8} {s['cycles']:8d} {s['lateness_p50_ms']:8.3f}m "
                  f"{s['lateness_p99_ms']:8.3f}m {s['lateness_max_ms']:8.3f}m {s['overruns']:8d} "
                  f"{s['work_p99_ms']:8.3f}m")
    print("(m = milliseconds)")
    print(f"{'isolation':10} {'control cpu p50':>15} {'p99':>8} {'mean':>8}   "
          f"{'GIL probe p50':>13} {'p99':>8} {'max':>8}   {'probe p99':>9}")
    for iso, r in report["runs"].items():
        c, g, p = r["control"], r.get("gil_probe", {}), r["probe"]

        def ms(v):
            return f"{v:7.3f}m" if isinstance(v, (int, float)) else "      -"

        print(f"{iso:10} {ms(c.get('cpu_p50_ms')):>15} {ms(c.get('cpu_p99_ms')):>8} "
              f"{ms(c.get('cpu_mean_ms')):>8}   {ms(g.get('lateness_p50_ms')):>13} "
              f"{ms(g.get('lateness_p99_ms')):>8} {ms(g.get('lateness_max_ms')):>8}   "
              f"{ms(p.get('lateness_p99_ms')):>9}")
    print("stalls >= 2 ms: the daemon's, how many overlap a machine stall (probe), the largest "
          "that does not; the probe's")
    print(f"{'isolation':10} {'loop':8} {'stalls':>7} {'machine':>8} {'own max':>9}   "
          f"{'probe stalls':>12} {'probe p99':>10} {'probe max':>10}")
    for iso, r in report["runs"].items():
        p = r["probe"]
        for loop in ("frame", "control"):
            s = r[loop]
            tail = (f"   {p['stalls_over_2ms']:12d} {p['lateness_p99_ms']:9.3f}m "
                    f"{p['lateness_max_ms']:9.3f}m ({p['scheduler']})") if loop == "frame" else ""
            print(f"{iso:10} {loop:8} {s['stalls_over_2ms']:7d} {s['stalls_with_machine_stall']:8d} "
                  f"{s['own_stall_max_ms']:8.3f}m{tail}")
    for iso, r in report["runs"].items():
        cpus = "  ".join(f"cpu{c['cpu']} p99 {c['lateness_p99_ms']:.3f}m max {c['lateness_max_ms']:.1f}m "
                         f"stalls {c['stalls_over_2ms']}" for c in r["probe"].get("per_cpu", []))
        steal = r.get("steal_s_per_cpu")
        if cpus or steal:
            print(f"{iso:10} probes: {cpus}" + (f"  steal {steal} s" if steal else ""))
    print("targets (issue 23): control late p99 <= 1.5 x probe p99, control own max <= 2 ms, "
          "no frame overruns")
    for iso, r in report["runs"].items():
        c, f, p = r["control"], r["frame"], r["probe"]
        ratio = c["lateness_p99_ms"] / p["lateness_p99_ms"] if p["lateness_p99_ms"] > 0 else float("inf")
        print(f"{iso:10} p99 ratio {ratio:.2f} ({'met' if ratio <= 1.5 else 'not met'})  "
              f"own max {c['own_stall_max_ms']:.2f} ms ({'met' if c['own_stall_max_ms'] <= 2.0 else 'not met'})  "
              f"frame overruns {f['overruns']} ({'met' if f['overruns'] == 0 else 'not met'})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--control-hz", type=float, default=500.0)
    ap.add_argument("--isolation", default="thread,process",
                    help="the control loop's (loop.control_isolation), comma-separated")
    ap.add_argument("--optimizer-isolation", default="process", choices=["thread", "process"])
    ap.add_argument("--gil-probe-hz", type=float, default=200.0,
                    help="the GIL probe's rate (0: none); it takes the lock itself at that rate")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "planar4_sim.yaml")
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--set", action="append", default=[], metavar="DOTTED.KEY=VALUE",
                    help="extra daemon overrides, e.g. --set realtime.sched_fifo_priority=50")
    ap.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the stalls over time")
    ap.add_argument("--report", type=Path, metavar="FILE",
                    help="do not measure: score, print and plot a saved report (the JSON line "
                         "of an earlier run's output)")
    ap.add_argument("--out", type=Path, metavar="FILE.json",
                    help="also write the JSON report, with the common header, here")
    args = ap.parse_args()
    import reportlib  # bench/, beside this file (imported here: tests import this module)
    run = reportlib.start()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    if args.report:
        lines = [ln for ln in args.report.read_text().splitlines() if ln.startswith("{")]
        if not lines:
            sys.exit(f"{args.report}: no JSON report line in it")
        report = json.loads(lines[-1])
        for r in report["runs"].values():
            score(r)
    else:
        report = {"minutes": args.minutes, "control_hz": args.control_hz, "overrides": args.set,
                  "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version()},
                  "runs": {}}
        for iso in args.isolation.split(","):
            print(f"measuring loop.control_isolation={iso} for {args.minutes:g} min ...",
                  file=sys.stderr)
            report["runs"][iso] = measure(iso, args.minutes, args.control_hz, args.config, args.set,
                                          args.optimizer_isolation, args.gil_probe_hz)
    if not args.json:
        print_tables(report)
    if args.plot:
        plot(report, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    if not args.report:
        report = run.finish(report, probe=reportlib.worst_probe(
            [r.get("probe") for r in report["runs"].values()]))
        reportlib.write(report, args.out)
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
