"""The cost of the viewing in the daemon (issue 12): everything off against everything on, in ONE
bench run, each with the machine probe beside it.

    python bench/bench_viz_daemon.py [--seconds 45] [--control-hz 500] [--order off,on]
                                     [--set DOTTED.KEY=VALUE ...] [--json]

Each mode runs the daemon in this process (config/planar4_sim.yaml: the simulated arm, the
optimizer in its own process, Zenoh telemetry on a free loopback port) for ``--seconds`` after
READY; the first 5 s are not counted.

- ``off``: telemetry.foxglove, telemetry.ros2 and the MCAP file off (the shipped default); no
  client.
- ``on``: the Foxglove server on a free port with a reading client that subscribes to every
  channel, the run's MCAP (lz4), ROS 2 (JointState and PoseStamped) on the daemon's Zenoh
  session, and a Zenoh subscriber to the telemetry and the ROS 2 keys; the clients run in a
  process of their own (bench/viz_clients.py), as real viewers do.

Reported per mode: the frame loop's stages and the viewing stages (time per call, p50/p99 ms);
the control thread's and the frame loop's lateness p50/p99/max and overruns; stalls >= 2 ms and
how many coincide with a stall of the machine probe (bench/probe.py, SCHED_FIFO above the
daemon: the hypervisor's or kernel's, not our code's). The acceptance lines: control lateness
p99 (on) - p99 (off) <= 0.1 ms, and no frame-loop overrun with everything on.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402
from bench_loop import STALL_S, WARMUP_S, free_port, loop_windows, probe_window, score, stats  # noqa: E402

from amsipd.runtime.service import Service  # noqa: E402
from amsipd.runtime.telemetry import open_telemetry  # noqa: E402
from amsipd.schema.daemon import load_daemon_config  # noqa: E402

DOMAIN = 3
ACCEPT_LATENESS_DELTA_MS = 0.1
CLIENTS_NICE = 0  # --clients-nice: the viewers' process niced (cause attribution only)


def stage_summary(st, skip: int) -> dict:
    late = st.window()[0][skip:]  # the stages keep their time in the lateness slot
    if late.size == 0:
        return {"calls": 0}
    return {"calls": int(late.size), "p50_ms": float(np.percentile(late, 50) * 1e3),
            "p99_ms": float(np.percentile(late, 99) * 1e3), "max_ms": float(late.max() * 1e3)}


def child_stages(viewing, skip: int) -> dict:
    """The viewer process's own stage times (sent back when it stopped)."""
    out = {}
    for k, v in viewing.child_times.items():
        a = np.asarray(v[skip:], float)
        if a.size:
            out[f"viewer_process.{k}"] = {"calls": int(a.size),
                                          "p50_ms": float(np.percentile(a, 50) * 1e3),
                                          "p99_ms": float(np.percentile(a, 99) * 1e3),
                                          "max_ms": float(a.max() * 1e3)}
    return out


def viewing_counters(viewing) -> dict:
    return {"taken": viewing.taken, "dropped": viewing.dropped,
            "send_dropped": viewing.send_dropped, "viewer_process": viewing.child_counters,
            "ros2_errors": viewing.ros2.errors if viewing.ros2 else 0}


def measure(mode: str, seconds: float, control_hz: float, config: Path, extra: list[str],
            tmp: Path) -> dict:
    zport, wport = free_port(), free_port()
    sets = [f"loop.control_rate_hz={control_hz}", f"telemetry.listen=[tcp/127.0.0.1:{zport}]",
            "loop.stats_interval_s=60", *extra]
    mcap = None
    parts = {"on": ("foxglove", "mcap", "ros2")}.get(mode, tuple(mode.split("+")))
    if "foxglove" in parts:
        sets += ["telemetry.foxglove.enabled=true", f"telemetry.foxglove.listen=127.0.0.1:{wport}"]
    if "ros2" in parts:
        sets += ["telemetry.ros2.enabled=true", f"telemetry.ros2.domain_id={DOMAIN}",
                 "telemetry.ros2.router=null"]
    if "mcap" in parts:
        mcap = str(tmp / f"bench_{mode}.mcap")
    cfg = load_daemon_config(config, sets)
    duration = seconds + WARMUP_S
    d = Service(cfg, config, sets, duration_s=duration, telemetry_factory=open_telemetry,
                keep_samples_s=duration + 5, mcap_path=mcap)
    prio = cfg.realtime.sched_fifo_priority + 1 if cfg.realtime.sched_fifo_priority > 0 else 0
    probe = subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "probe.py"), "--seconds", f"{duration + 15:.1f}",
         "--priority", str(prio), "--threshold-ms", "1"], stdout=subprocess.PIPE, text=True)
    clients = None
    if mode != "off":
        clients = subprocess.Popen(
            [sys.executable, str(ROOT / "bench" / "viz_clients.py"), "--ws", str(wport),
             "--zenoh", str(zport), "--domain", str(DOMAIN), "--seconds", f"{duration + 8:.1f}"],
            stdout=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    try:
        code = d.run()
    finally:
        wall = time.monotonic() - t0
        probe_text = probe.communicate(timeout=60)[0]
        client_text = ""
        if clients is not None:
            try:
                client_text = clients.communicate(timeout=30)[0]
            except subprocess.TimeoutExpired:
                clients.terminate()
                client_text = clients.communicate()[0]
    out = {"mode": mode, "exit_code": int(code), "wall_s": wall, "overrides": sets}
    probe_out = json.loads(probe_text)
    counted_from = d.t_ready + WARMUP_S
    p_ev, out["probe"] = probe_window(probe_out, counted_from)
    out["stall_events"] = {"probe": p_ev.tolist()}
    loop_windows(out, d, cfg.loop.frame_rate_hz, control_hz, counted_from)
    score(out)
    skip = int(WARMUP_S * cfg.loop.frame_rate_hz)
    out["stages"] = {f"frame_loop.{k}": stage_summary(st, skip)
                     for k, st in d.frames.stage_stats.items()}
    if d.viewing is not None:
        for k, st in d.viewing.stats.items():
            if st.n:
                out["stages"][f"viewing.{k}"] = stage_summary(st, skip)
        out["stages"].update(child_stages(d.viewing, skip))
        out["viewing"] = viewing_counters(d.viewing)
    if mcap is not None and Path(mcap).exists():
        out["mcap_bytes"] = Path(mcap).stat().st_size
        Path(mcap).unlink()
    if client_text.strip():
        cl = json.loads(client_text)
        out["clients"] = cl
    return out


def _states(n: int, marks: list[tuple[int, bool]]) -> np.ndarray:
    """Per index 0..n-1: whether the viewing was on, from (index at the flip, state after)."""
    on = np.ones(n, bool)
    for i, state in marks:
        on[min(i, n):] = state
    return on


def paired(late: np.ndarray, marks: list[tuple[int, bool]], skip: int) -> dict:
    """The control thread's lateness p99 per window, and the on - off difference of each pair
    of adjacent windows: its median is robust to the machine's bursts, which land in one window
    of a pair and dominate a pooled p99."""
    bounds = [0] + [i for i, _ in marks] + [late.size]
    states = [True] + [st for _, st in marks]
    wins = [(states[k], float(np.percentile(late[a:b], 99) * 1e3))
            for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])) if a >= skip and b - a > 50]
    diffs = [(p if s_ else q) - (q if s_ else p)
             for (s_, p), (_, q) in zip(wins[0::2], wins[1::2])]
    if not diffs:
        return {"pairs": 0}
    d = np.asarray(diffs)
    return {"pairs": int(d.size), "median_delta_p99_ms": float(np.median(d)),
            "q25_ms": float(np.percentile(d, 25)), "q75_ms": float(np.percentile(d, 75)),
            "window_p99_on_median_ms": float(np.median([p for s_, p in wins if s_])),
            "window_p99_off_median_ms": float(np.median([p for s_, p in wins if not s_]))}


def measure_interleaved(seconds: float, window_s: float, control_hz: float, config: Path,
                        extra: list[str], tmp: Path, parts: tuple = ("foxglove", "mcap", "ros2")
                        ) -> dict:
    """One daemon with everything on (and its clients); the viewing is paused and resumed
    every ``window_s`` (the frame loop then offers it nothing: no Foxglove message, no MCAP
    write, no ROS 2 sample; the server, the file and the declarations stay). The control
    thread's cycles are split by the state they ran in: an A/B under the same machine load."""
    zport, wport = free_port(), free_port()
    sets = [f"loop.control_rate_hz={control_hz}", f"telemetry.listen=[tcp/127.0.0.1:{zport}]",
            "loop.stats_interval_s=60", *extra]
    if "foxglove" in parts:
        sets += ["telemetry.foxglove.enabled=true", f"telemetry.foxglove.listen=127.0.0.1:{wport}"]
    if "ros2" in parts:
        sets += ["telemetry.ros2.enabled=true", f"telemetry.ros2.domain_id={DOMAIN}",
                 "telemetry.ros2.router=null"]
    mcap = str(tmp / "bench_interleaved.mcap") if "mcap" in parts else None
    cfg = load_daemon_config(config, sets)
    duration = seconds + WARMUP_S
    d = Service(cfg, config, sets, duration_s=duration, telemetry_factory=open_telemetry,
                keep_samples_s=duration + 5, mcap_path=mcap)
    prio = cfg.realtime.sched_fifo_priority + 1 if cfg.realtime.sched_fifo_priority > 0 else 0
    probe = subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "probe.py"), "--seconds", f"{duration + 15:.1f}",
         "--priority", str(prio), "--threshold-ms", "1"], stdout=subprocess.PIPE, text=True)
    clients = subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "viz_clients.py"), "--ws", str(wport),
         "--zenoh", str(zport), "--domain", str(DOMAIN), "--seconds", f"{duration + 8:.1f}"],
        stdout=subprocess.PIPE, text=True,
        preexec_fn=(lambda: os.nice(CLIENTS_NICE)) if CLIENTS_NICE else None) \
        if "foxglove" in parts else None
    marks = {"control": [], "frame": [], "stage": [], "time": []}
    done = threading.Event()

    def toggler():
        while d.t_ready is None or d.viewing is None or d.frames is None:
            if done.wait(0.05):
                return
        state = True
        while not done.wait(window_s):
            state = not state
            d.viewing.paused = not state
            marks["control"].append((d.control_stats.n, state))
            marks["frame"].append((d.frame_stats.n, state))
            marks["stage"].append((d.frames.stage_stats["telemetry"].n, state))
            marks["time"].append((time.monotonic(), state))

    th = threading.Thread(target=toggler, daemon=True)
    th.start()
    t0 = time.monotonic()
    try:
        code = d.run()
    finally:
        done.set()
        th.join(2)
        wall = time.monotonic() - t0
        probe_text = probe.communicate(timeout=60)[0]
        client_text = ""
        if clients is not None:
            try:
                client_text = clients.communicate(timeout=30)[0]
            except subprocess.TimeoutExpired:
                clients.terminate()
                client_text = clients.communicate()[0]
    out = {"mode": f"interleaved every {window_s:g} s, {'+'.join(parts)}", "exit_code": int(code), "wall_s": wall,
           "overrides": sets, "windows": len(marks["time"]) + 1}
    probe_out = json.loads(probe_text)
    counted_from = d.t_ready + WARMUP_S
    p_ev, out["probe"] = probe_window(probe_out, counted_from)

    def state_at_time(ts: np.ndarray) -> np.ndarray:
        on = np.ones(ts.shape, bool)
        for t, state in marks["time"]:
            on[ts >= t] = state
        return on

    for half, want in (("on", True), ("off", False)):
        r = {"probe": out["probe"], "stall_events": {}}
        pt = p_ev[:, 0] if len(p_ev) else np.zeros(0)
        r["stall_events"]["probe"] = p_ev[state_at_time(pt) == want].tolist() if len(p_ev) else []
        for name, st, rate in (("frame", d.frame_stats, cfg.loop.frame_rate_hz),
                               ("control", d.control_stats, control_hz)):
            late, work, missed = st.window()
            on = _states(late.size, marks[name])
            skip = int(WARMUP_S * rate)
            sel = np.zeros(late.size, bool)
            sel[skip:] = True
            sel &= on == want
            r[name] = stats(late[sel], work[sel], missed[sel], 1.0 / rate)
            dl, lt = st.events()
            keep = (dl / 1e9 >= counted_from) & (state_at_time(dl / 1e9) == want)
            r["stall_events"][name] = np.c_[dl[keep] / 1e9, lt[keep] * 1e3].tolist()
        score(r)
        r["stages"] = {}
        for k, st in d.frames.stage_stats.items():
            late = st.window()[0]
            on = _states(late.size, marks["stage"])
            skip = int(WARMUP_S * cfg.loop.frame_rate_hz)
            sel = np.zeros(late.size, bool)
            sel[skip:] = True
            sel &= on == want
            v = late[sel]
            r["stages"][f"frame_loop.{k}"] = {"calls": int(v.size),
                                              "p50_ms": float(np.percentile(v, 50) * 1e3),
                                              "p99_ms": float(np.percentile(v, 99) * 1e3),
                                              "max_ms": float(v.max() * 1e3)} if v.size else {"calls": 0}
        if want:
            for k, st in d.viewing.stats.items():
                if st.n:
                    r["stages"][f"viewing.{k}"] = stage_summary(st, 0)
            r["stages"].update(child_stages(d.viewing, 0))
        out[half] = r
    out["paired_windows"] = paired(d.control_stats.window()[0], marks["control"],
                                   int(WARMUP_S * control_hz))
    out["viewing"] = viewing_counters(d.viewing)
    if mcap is not None and Path(mcap).exists():
        out["mcap_bytes"] = Path(mcap).stat().st_size
        Path(mcap).unlink()
    if client_text.strip():
        out["clients"] = json.loads(client_text)
    return out


def print_tables(report: dict) -> None:
    runs = report["runs"]
    print(f"{'mode':5} {'loop':8} {'cycles':>7} {'late p50':>9} {'late p99':>9} {'late max':>9} "
          f"{'overruns':>8} {'stalls':>6} {'w/probe':>7} {'own max':>8}")
    for mode, r in runs.items():
        for loop in ("control", "frame"):
            s = r[loop]
            print(f"{mode:5} {loop:8} {s['cycles']:7d} {s['lateness_p50_ms']:8.3f}m "
                  f"{s['lateness_p99_ms']:8.3f}m {s['lateness_max_ms']:8.3f}m {s['overruns']:8d} "
                  f"{s['stalls_over_2ms']:6d} {s['stalls_with_machine_stall']:7d} "
                  f"{s['own_stall_max_ms']:7.2f}m")
    for mode, r in runs.items():
        p = r["probe"]
        print(f"{mode:5} probe: p99 {p['lateness_p99_ms']:.3f} ms, max {p['lateness_max_ms']:.1f} ms, "
              f"stalls >= 2 ms {p['stalls_over_2ms']}, >= 10 ms {p['stalls_over_10ms']} "
              f"({p['scheduler']})")
    print(f"{'stage (per call)':28} " + " ".join(f"{m + ' p50':>9} {m + ' p99':>9}" for m in runs))
    names = sorted({k for r in runs.values() for k in r["stages"]})
    for k in names:
        cells = []
        for r in runs.values():
            s = r["stages"].get(k)
            cells.append(f"{s['p50_ms']:8.3f}m {s['p99_ms']:8.3f}m" if s and s.get("calls")
                         else f"{'-':>9} {'-':>9}")
        print(f"{k:28} " + " ".join(cells))
    print("(m = milliseconds)")
    a = report["acceptance"]
    print(f"control lateness p99: off {a['control_p99_off_ms']:.3f} ms, on "
          f"{a['control_p99_on_ms']:.3f} ms, delta {a['delta_ms']:+.3f} ms (limit "
          f"{ACCEPT_LATENESS_DELTA_MS} ms): {'met' if a['lateness_met'] else 'NOT met'}")
    print(f"frame-loop overruns with everything on: {a['frame_overruns_on']}: "
          f"{'met' if a['overruns_met'] else 'NOT met'}")
    pw = report.get("interleaved", {}).get("paired_windows")
    if pw and pw.get("pairs"):
        print(f"per-window control p99 (1 window = {report['interleave_s']:g} s), {pw['pairs']} "
              f"on/off pairs: median on - off {pw['median_delta_p99_ms']:+.3f} ms (quartiles "
              f"{pw['q25_ms']:+.3f} / {pw['q75_ms']:+.3f}); median window p99 on "
              f"{pw['window_p99_on_median_ms']:.3f} ms, off {pw['window_p99_off_median_ms']:.3f} ms")
    if runs.get("on", {}).get("clients"):
        cl = runs["on"]["clients"]
        fox = cl.get("foxglove", {})
        print(f"clients (on): Foxglove {sum(fox.values())} messages on {len(fox)} channels "
              f"(/amsip/scene {fox.get('/amsip/scene', 0)}), Zenoh {sum(cl['zenoh'].values())} "
              f"samples on {len(cl['zenoh'])} keys"
              f"{'; the WebSocket ended: ' + cl['error'] if 'error' in cl else ''}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=45.0)
    ap.add_argument("--control-hz", type=float, default=500.0)
    ap.add_argument("--order", default="off,on",
                    help="modes in order: off, on, or parts joined by + (foxglove+mcap, ros2, ...)")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "planar4_sim.yaml")
    ap.add_argument("--set", action="append", default=[], metavar="DOTTED.KEY=VALUE")
    ap.add_argument("--interleave", type=float, default=0.0, metavar="S",
                    help="one daemon with everything on, the viewing paused and resumed every S "
                         "seconds; on and off compared over the same run (default: --order, a "
                         "daemon per mode)")
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--parts", default="on", help="with --interleave: what is on, 'on' (all) "
                    "or parts joined by + (mcap, foxglove, ros2; the clients come with foxglove)")
    ap.add_argument("--clients-nice", type=int, default=0, metavar="N",
                    help="run the viewers' process at nice N (to see what their CPU costs)")
    reportlib.add_argument(ap)
    args = ap.parse_args()
    run = reportlib.start()
    global CLIENTS_NICE
    CLIENTS_NICE = args.clients_nice
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    report = {"seconds": args.seconds, "control_hz": args.control_hz, "order": args.order,
              "interleave_s": args.interleave, "clients_nice": args.clients_nice,
              "stall_threshold_ms": STALL_S * 1e3,
              "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                          "loadavg_before": os.getloadavg()},
              "runs": {}}
    with tempfile.TemporaryDirectory(prefix="bench_viz_") as tmp:
        if args.interleave:
            print(f"measuring one daemon, the viewing on and off every {args.interleave:g} s, "
                  f"for {args.seconds:g} s ...", file=sys.stderr)
            parts = ("foxglove", "mcap", "ros2") if args.parts == "on" else \
                tuple(args.parts.split("+"))
            il = measure_interleaved(args.seconds, args.interleave, args.control_hz, args.config,
                                     args.set, Path(tmp), parts)
            report["interleaved"] = {k: v for k, v in il.items()
                                     if k not in ("on", "off", "probe")}
            report["runs"] = {"off": il["off"], "on": il["on"]}
            report["runs"]["on"]["clients"] = il.get("clients", {})
        else:
            for mode in args.order.split(","):
                print(f"measuring with the viewing {mode} for {args.seconds:g} s ...", file=sys.stderr)
                report["runs"][mode] = measure(mode, args.seconds, args.control_hz, args.config,
                                               args.set, Path(tmp))
    off, on = report["runs"]["off"], report["runs"]["on"]
    delta = on["control"]["lateness_p99_ms"] - off["control"]["lateness_p99_ms"]
    report["acceptance"] = {
        "control_p99_off_ms": off["control"]["lateness_p99_ms"],
        "control_p99_on_ms": on["control"]["lateness_p99_ms"], "delta_ms": delta,
        "lateness_met": bool(delta <= ACCEPT_LATENESS_DELTA_MS),
        "frame_overruns_on": on["frame"]["overruns"], "overruns_met": on["frame"]["overruns"] == 0}
    report["machine"]["loadavg_after"] = os.getloadavg()
    report = run.finish(report, probe=reportlib.worst_probe(
        [r.get("probe") for r in report["runs"].values()]))
    reportlib.write(report, args.report)
    if not args.json:
        print_tables(report)
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
