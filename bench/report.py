"""Render the measured tables of the docs from the bench reports: ``docs/benchmarks.md``, and the
status table and the line of fresh-clone times of ``README.md``.

    python bench/report.py --write     # regenerate both in place
    python bench/report.py --check     # exit 1, naming the command, when one is stale
    python bench/report.py             # docs/benchmarks.md on stdout

The tables are read from the JSON reports kept in ``docs/bench/*.json`` (each with the common
header of ``bench/reportlib.py``; for each bench the newest report by its header's date, for the
fault bench the newest report of each fault kind) and from the offline scenes' summaries
(``docs/<scene>/summary.json`` of ``amsipd simulate``). Nothing here is typed by hand: a
figure that no report holds does not appear. ``tests/docs/test_docs_generated.py`` fails when a
page is stale. How to run the benches: ``bench/README.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH_DIR = ROOT / "docs" / "bench"
PAGE = ROOT / "docs" / "benchmarks.md"
README = ROOT / "README.md"
BEGIN, END = "<!-- status:begin", "<!-- status:end -->"
# the README's one line of measured set-up and test times (from bench_fresh_clone's reports)
TIMES_BEGIN, TIMES_END = "<!-- timings:begin", "<!-- timings:end -->"
REGENERATE = "python bench/report.py --write"

# the offline scenes: the directory of `amsipd simulate --out DIR` and its command
SCENES = (("paper-planar4", "docs/planar4", ""), ("paper-pa10", "docs/pa10", ""),
          ("paper-planar4", "docs/planar4-no-safety", " --no-safety"))


# ---------------------------------------------------------------- reading the reports

def load_reports(bench_dir: Path = BENCH_DIR) -> list[dict]:
    """Every report in ``bench_dir`` (not its sub-folders: notes/ holds the runs notes.md
    cites), each with ``_path`` set to its repository path."""
    out = []
    for path in sorted(bench_dir.glob("*.json")):
        rep = json.loads(path.read_text())
        if not isinstance(rep, dict) or "header" not in rep or "bench" not in rep["header"]:
            raise ValueError(f"{path}: no report header (allowed: a report written through "
                             "bench/reportlib.py)")
        rep["_path"] = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)
        out.append(rep)
    return out


def newest(reports: list[dict], bench: str) -> dict | None:
    mine = [r for r in reports if r["header"]["bench"] == bench]
    return max(mine, key=lambda r: r["header"]["date"]) if mine else None


def scene_summary(directory: str) -> dict | None:
    path = ROOT / directory / "summary.json"
    return json.loads(path.read_text()) if path.exists() else None


# ---------------------------------------------------------------- formatting

def f(x, digits: int = 2, unit: str = "") -> str:
    if x is None:
        return "-"
    return f"{x:,.{digits}f}{(' ' + unit) if unit else ''}"


def yes(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "**not met**")


def table(head: list[str], rows: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows] + [""])


def made_by(rep: dict) -> list[str]:
    """The line under each table: what made it."""
    h = rep["header"]
    bits = [f"`{h['command']}`", h["date"]]
    bits.append(f"commit {h['commit']}{' (with changes)' if h.get('dirty') else ''}"
                if h.get("commit") else "commit not recorded")
    load = h.get("load_average") or {}
    if load.get("before"):
        bits.append("load average " + f(load["before"][0]) + " before, "
                    + f((load.get("after") or [None])[0]) + " after")
    pr = h.get("probe") or {}
    if pr.get("lateness_max_ms") is not None:
        bits.append(f"machine probe max {f(pr['lateness_max_ms'], 1)} ms"
                    + (f", p99 {f(pr['lateness_p99_ms'])} ms" if pr.get("lateness_p99_ms") else "")
                    + (f" ({pr['of']})" if pr.get("of") else ""))
    lines = [f"Made by {'; '.join(bits)}. Report: [{rep['_path']}]({_rel(rep['_path'])})."]
    if h.get("legacy"):
        lines.append(f"*{h['legacy'][0].upper()}{h['legacy'][1:]}.*")
    if h.get("note"):
        lines.append(f"*{h['note'][0].upper()}{h['note'][1:]}.*")
    return lines + [""]


def _rel(repo_path: str) -> str:
    """A repository path as a link from docs/benchmarks.md."""
    return repo_path[len("docs/"):] if repo_path.startswith("docs/") else "../" + repo_path


def begin(reps: list[dict], bench: str, command: str, head: list[str]) -> tuple[list[str], dict | None]:
    """A section's heading and introduction, and the bench's newest report; without one, a
    marked slot saying which command makes it."""
    rep = newest(reps, bench)
    return head + ([] if rep is not None else missing(bench, command)), rep


def missing(bench: str, command: str) -> list[str]:
    return [f"!!! warning \"No report of {bench} yet\"", f"    Run `{command}` and then "
            f"`{REGENERATE}`.", ""]


# ---------------------------------------------------------------- the sections

def sec_index(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_index", "python bench/bench_index.py --report docs/bench/bench_index.json",
                     ["## Index", "", "AMSIP evaluations per second, batched, one thread, against the "
                      "per-configuration pinv/SVD loop (`amsipd/offline/reference.py`) in the same run.", ""])
    if rep is None:
        return out, []
    rows, status = [], []
    for arm, target in (("planar4", 1e6), ("pa10", 2e5)):
        d = rep["detail"][arm]
        rows.append([arm, f(d["on_path_per_s"], 0), f(d["random_per_s"], 0),
                     f(d["baseline_per_s"], 0), f(d["speedup"], 0) + " x",
                     f"{f(target, 0)}/s, 50 x", yes(d["per_s"] >= target and d["speedup"] >= 50)])
        status.append((f"{arm} index evaluations", f">= {f(target, 0)}/s, >= 50 x the loop",
                       f"{f(d['per_s'] / 1e6)} M/s, {f(d['speedup'], 0)} x",
                       d["per_s"] >= target and d["speedup"] >= 50, "docs/benchmarks.md#index"))
    for arm, target in (("panda", 5e5), ("iiwa14", 5e5)):  # URDF arms (issue 18: >= 0.5 M/s, 7 DoF)
        d = rep["detail"].get(arm)
        if d is None:
            continue
        rows.append([arm + " (URDF)", f(d["on_path_per_s"], 0), f(d["random_per_s"], 0), "-", "-",
                     f"{f(target, 0)}/s", yes(d["per_s"] >= target)])
        status.append((f"{arm} (URDF) index evaluations", f">= {f(target, 0)}/s",
                       f"{f(d['per_s'] / 1e6)} M/s", d["per_s"] >= target, "docs/benchmarks.md#index"))
    out += table(["arm", "on path /s", "random /s", "per-configuration loop /s", "speed-up",
                  "target", "met"], rows)
    return out + made_by(rep), status


def sec_offline(reps) -> tuple[list[str], list]:
    out = ["## Offline scenes", "", "`amsipd simulate --scene S --out DIR --scan-every 33 --seed 1` "
           "(simulated time, a kinematic arm); GA / max is the 1-step GA's S against the global "
           "exploration's at t*, every 33rd frame.", ""]
    rows, status = [], []
    for scene, directory, extra in SCENES:
        s = scene_summary(directory)
        if s is None:
            continue
        ok = s["S_actual_min"] > 0 and s["collisions"] == 0 and s["ga_over_max_mean"] >= 0.95
        rows.append([f"{scene}{extra}", f(s["S_actual_min"], 3), s["collisions"],
                     f"{f(s['tracking_error_max_m'] * 1e3)} / {f(s['tracking_error_rms_m'] * 1e3)} mm",
                     f"{f(s['ga_over_max_mean'], 3)} ({s['ga_over_max_frames']} frames)",
                     f(s["ga_over_max_p05"], 3), f(s["wall_time_s"], 1, "s"),
                     f"`amsipd simulate --scene {scene} --out {directory} --scan-every "
                     f"{s['scan_every']} --seed {s['seed']}{extra}`",
                     "the paper's law as written" if extra else yes(ok)])
        if not extra:
            status.append((f"{scene}: S > 0, no collision, GA near the maximum",
                           "S min > 0, GA / max mean >= 0.95",
                           f"S min {f(s['S_actual_min'], 3)}, GA / max {f(s['ga_over_max_mean'], 3)}",
                           ok, "docs/method.md#the-offline-simulator"))
    out += table(["scene", "S of the actual arm, min", "collisions", "tracking max / rms",
                  "GA / max, mean", "GA / max, p05", "wall time (with the scans)", "made by",
                  "acceptance"], rows)
    return out, status


def _loop_rows(runs: dict) -> list[list[str]]:
    rows = []
    for iso, r in runs.items():
        for loop in ("frame", "control"):
            x = r[loop]
            rows.append([iso, f"{loop} {f(1e3 / x['period_ms'], 0)} Hz", f(x["cycles"], 0),
                         f(x["lateness_p50_ms"]), f(x["lateness_p99_ms"]),
                         f(x["lateness_max_ms"], 1), x["overruns"], f(x["work_p99_ms"]),
                         f"{x['stalls_over_2ms']} ({x['stalls_with_machine_stall']})",
                         f(x["own_stall_max_ms"], 1)])
    return rows


def sec_loop(reps) -> tuple[list[str], list]:
    command = ("python bench/bench_loop.py --minutes 10 --out docs/bench/bench_loop.json "
               "--plot docs/bench/loop_stalls_10min.png")
    out, rep = begin(reps, "bench_loop", command, [
        "## Loop timing", "", "`bench/bench_loop.py`: the daemon in-process on "
        "`config/planar4_sim.yaml` with the control loop at the bench's rate (500 Hz by "
        "default; the shipped file runs 100 Hz), the GA and planner running, beside the "
        "machine probe. Lateness in ms; stalls are wake-ups 2 ms or more late, in brackets "
        "those that overlap a probe stall (the machine's); own max is the largest that "
        "overlaps none.", "",
        "The probes: one pinned to each CPU, at the control loop's period (a probe sees only "
        "its own vCPU's stalls). The newest report is below; the day's other runs (the thread "
        "mode beside the process, the camera config, quieter minutes) are in "
        "`docs/bench/notes/` and [notes.md](notes.md). To make a new one: "
        f"`{command}`, then `{REGENERATE}`.", ""])
    if rep is None:
        return out, []
    runs = rep["runs"]
    out += [f"{rep.get('minutes', '?'):g} minutes per mode, the control loop at "
            f"{f(rep.get('control_hz'), 0)} Hz" + (f", overrides {', '.join(rep['overrides'])}"
                                                   if rep.get("overrides") else "") + ".", ""]
    out += table(["isolation", "loop", "cycles", "late p50", "late p99", "late max", "overruns",
                  "work p99", "stalls >= 2 ms (machine's)", "own max"], _loop_rows(runs))
    fig = rep["header"].get("figure")
    if fig:
        out += [f"![stalls over the run]({_rel(fig)})", ""]
    p99 = max(r[lp]["lateness_p99_ms"] for r in runs.values() for lp in ("frame", "control"))
    mx = max(r[lp]["lateness_max_ms"] for r in runs.values() for lp in ("frame", "control"))
    fover = max(r["frame"]["overruns"] for r in runs.values())
    status = [("loops' lateness p99", "<= 1 ms", f"{f(p99)} ms (worst loop and mode)", p99 <= 1.0,
               "docs/benchmarks.md#loop-timing"),
              ("frame loop overruns", "0", str(fover), fover == 0, "docs/benchmarks.md#loop-timing"),
              ("loops' lateness max", "<= 10 ms", f"{f(mx, 1)} ms (the machine's stalls: "
               "[notes](docs/notes.md#the-loop-timing-investigation))", mx <= 10.0,
               "docs/benchmarks.md#loop-timing")]
    return out + made_by(rep), status


def sec_probe(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "probe", "python bench/probe.py --seconds 600 --priority 51 --report docs/bench/probe.json",
                     ["## The machine alone", "", "`bench/probe.py` with nothing else running: a process "
                      "that only sleeps to 1 ms deadlines at SCHED_FIFO. Its stalls are the virtual "
                      "machine's.", ""])
    if rep is None:
        return out, []
    ev = [e[1] for e in rep.get("events", [])]
    rows = [[f(rep["cycles"], 0), f(rep["lateness_p50_ms"]), f(rep["lateness_p99_ms"]),
             f(rep["lateness_max_ms"], 1), sum(e >= 2 for e in ev), sum(e >= 5 for e in ev),
             sum(e >= 10 for e in ev), ", ".join(f(e, 1) for e in sorted(ev)[-5:])]]
    out += table(["cycles", "p50 ms", "p99 ms", "max ms", "stalls >= 2 ms", ">= 5 ms", ">= 10 ms",
                  "largest five (ms)"], rows)
    return out + made_by(rep), []


FAULT_TARGETS = {"a full disk": "exit 1, one line per output, the arm goes on"}


def sec_faults(reps) -> tuple[list[str], list]:
    mine = sorted((r for r in reps if r["header"]["bench"] == "bench_faults"),
                  key=lambda r: r["header"]["date"])
    out = ["## Faults", "", "`bench/bench_faults.py`: each kind of fault injected into a running "
           "daemon, N trials each. Criteria per trial: the kind's exit code, the zero command "
           "within one control cycle of the detection, no process and no `/dev/shm` entry left, "
           "no traceback (a full disk: exit 1, one line per output, the arm commanded to the end). "
           "Worst trial per kind, in ms.", ""]
    if not mine:
        return out + missing("bench_faults", "python bench/bench_faults.py --trials 10 --out docs/bench/bench_faults.json"), []
    latest: dict[str, tuple[dict, list]] = {}
    for rep in mine:  # oldest first: a newer report's kind replaces an older one's
        for kind in dict.fromkeys(r["kind"] for r in rep["results"]):
            latest[kind] = (rep, [r for r in rep["results"] if r["kind"] == kind])
    rows, used, held_all = [], [], True

    def worst(rs, key):
        v = [r[key] for r in rs if r.get(key) is not None]
        return f(max(v) * 1e3, 1) if v else "-"
    for kind, (rep, rs) in latest.items():
        held = sum(not r["failed"] for r in rs)
        held_all &= held == len(rs)
        rows.append([kind, len(rs), f"{held} / {len(rs)}", rs[0]["expected_code"],
                     worst(rs, "fault_to_detection_s"), worst(rs, "detection_to_zero_s"),
                     worst(rs, "fault_to_exit_s"), f"[{Path(rep['_path']).name}]({_rel(rep['_path'])})"])
        if rep not in used:
            used.append(rep)
    out += table(["kind", "trials", "held", "exit", "fault to detection", "detection to zero "
                  "command", "fault to exit", "report"], rows)
    for rep in used:
        out += made_by(rep)
    status = [("faults: stopped, named, nothing left", "every criterion in every trial",
               f"{sum(len(rs) for _, rs in latest.values())} trials, {len(latest)} kinds",
               held_all, "docs/benchmarks.md#faults")]
    return out, status


def sec_camera(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_camera", "python bench/bench_camera.py --report docs/bench/bench_camera.json",
                     ["## Camera", "", "`bench/bench_camera.py`: the camera configurations in real time, "
                      "the arm judged against the scene file's truth, beside the machine probe. Acceptance: "
                      "S > 0, the hand within 3 mm (max) and 1 mm (rms) of the true path, the imaginary "
                      "arm clear of a sudden obstacle and the actual arm changing shape within 1 s.", ""])
    if rep is None:
        return out, []
    rows, ok_all = [], True
    for r in rep["runs"]:
        ob = r.get("obstacles") or []
        o = ob[0] if ob else None
        ok = (r["exit_code"] == 0 and r["S_actual_min"] > 0 and r["collisions"] == 0
              and r["path_error_max_mm"] <= 3 and r["path_error_rms_mm"] <= 1
              and (o is None or (o["imaginary_clear_after_s"] is not None
                                 and (o["actual_shape_change_after_s"] or 9) <= 1)))
        ok_all &= ok
        c = r["loops"]["control"]
        rows.append([Path(r["config"]).stem, r["exit_code"], f(r["S_actual_min"], 3), r["collisions"],
                     f"{f(r['path_error_max_mm'])} / {f(r['path_error_rms_mm'])} mm",
                     f(r["tracking_error_max_mm"], 2, "mm"),
                     f"{f(o['imaginary_clear_after_s'])} / {f(o['actual_shape_change_after_s'])} s"
                     if o else "-",
                     f"{f(c['lateness_p99_ms'])} / {f(c['lateness_max_ms'], 1)} ({f(c['own_stall_max_ms'], 1)}) ms",
                     f(r["probe_max_ms"], 1, "ms"), yes(ok)])
    out += table(["config", "exit", "S min (true)", "collisions", "across path max / rms",
                  "to r_d(t) max", "obstacle: imaginary clear / actual changes",
                  "control p99 / max (own)", "probe max", "acceptance"], rows)
    status = [("the camera: S > 0, hand on the true path, obstacle avoided",
               "S > 0; <= 3 mm max, <= 1 mm rms; reaction < 1 s",
               f"{len(rep['runs'])} runs", ok_all, "docs/camera.md#judged-against-the-truth")]
    return out + made_by(rep), status


def sec_vision(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_vision", "python bench/bench_vision.py --plot docs/bench/vision.png --report docs/bench/bench_vision.json",
                     ["## Vision", "", "`bench/bench_vision.py`: the extraction and the object map per "
                      "640 x 480 frame, one thread, and the sub-pixel accuracy on rendered images with a "
                      "known true boundary.", ""])
    if rep is None:
        return out, []
    e, m = rep["extract_ms"], rep["map_update_ms"]
    out += table(["per frame", "median", "p99", "max", "target", "met"], [
        ["extraction", f(e["median"], 2, "ms"), f(e["p99"], 2, "ms"), f(e.get("max"), 2, "ms"),
         "median <= 3 ms", yes(e["median"] <= 3)],
        ["map update", f(m["median"], 2, "ms"), f(m["p99"], 2, "ms"), f(m.get("max"), 2, "ms"),
         "p99 <= 5 ms", yes(m["p99"] <= 5)]])
    rows = []
    for name, r in rep["accuracy"].items():
        rows.append([name, r["images"], f(r["mean_px"], 3, "px"), f(r["max_px"], 2, "px"),
                     f(100 * r["coverage_min"], 2, "%"), f(r["plain_threshold_mean_px"], 2, "px")])
    out += table(["synthetic images", "images", "mean", "worst max", "worst coverage",
                  "plain Otsu mean"], rows)
    out += ["Targets: mean <= 0.5 px, max <= 2 px, coverage >= 98 %.", ""]
    fig = rep["header"].get("figure") or rep.get("figure")
    if fig:
        out += [f"![extraction and map]({_rel(fig)})", ""]
    acc = rep["targets_met"]["accuracy"]
    status = [("vision: extraction and map update per frame", "median <= 3 ms; p99 <= 5 ms",
               f"{f(e['median'])} ms; {f(m['p99'])} ms", e["median"] <= 3 and m["p99"] <= 5,
               "docs/benchmarks.md#vision"),
              ("vision: sub-pixel accuracy", "mean <= 0.5 px, max <= 2 px, coverage >= 98 %",
               f"worst mean {f(max(r['mean_px'] for r in rep['accuracy'].values()), 3)} px", acc,
               "docs/benchmarks.md#vision")]
    return out + made_by(rep), status


def sec_can(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_can", "python bench/bench_can.py --out docs/bench/bench_can.json",
                     ["## CAN bus", "", "`bench/bench_can.py`: the `pa10_can` driver against the servo "
                      "simulator per bus and rate, beside the machine probe. Round trip: from the cycle's "
                      "first command frame to the last status in the driver. Targets: round trip p99 <= 1 ms "
                      "on the in-process virtual bus, <= 5 ms on the remote hub; no frame lost.", ""])
    if rep is None:
        return out, []
    rows = []
    for r in rep["runs"]:
        if r.get("skipped"):
            rows.append([r["bus"], f(r["rate_hz"], 0, "Hz"), "skipped: " + r["skipped"]] + [""] * 6)
            continue
        rt, lt, sj, lo, bl, pr = (r["round_trip_ms"], r["loop_lateness_ms"], r["sync_jitter_ms"],
                                  r["lost"], r["bus_load"], r["probe"])
        lost = (f"{lo['commands_sent'] - lo['commands_received']}, "
                f"{lo['statuses_sent'] - lo['statuses_received']} / {lo['cycles_without_all_statuses']}")
        rows.append([r["bus"], f"{f(r['rate_hz'], 0)} Hz, {f(r['seconds'], 0)} s"
                     + (", fault" if r.get("fault") else ""), f(r["cycles"], 0),
                     f"{f(rt['p50'])} / {f(rt['p99'])} / {f(rt['max'], 1)} ms",
                     f"{f(lt['p99'])} / {f(lt['max'], 1)} ms", f"{f(sj['p99'])} / {f(sj['max'], 1)} ms",
                     lost, f"{f(100 * bl['worst'], 1)} / {f(100 * bl['measured'], 1)} %",
                     f"{f(pr['p99_ms'])} / {f(pr['max_ms'], 1)} ms"])
    out += table(["bus", "rate", "cycles", "round trip p50 / p99 / max", "loop late p99 / max",
                  "sync jitter p99 / max", "lost cmd, status / late cycles",
                  "load worst / measured", "probe p99 / max"], rows)
    faults = [f"- {r['bus']} at {f(r['rate_hz'], 0)} Hz ended by a fault: {r['fault']}"
              for r in rep["runs"] if r.get("fault")]
    out += faults + ([""] if faults else [])
    status = []
    for bus, target in (("virtual", 1.0), ("remote", 5.0)):
        p99s = [r["round_trip_ms"]["p99"] for r in rep["runs"]
                if r["bus"] == bus and not r.get("skipped") and not r.get("fault")]
        if p99s:
            status.append((f"CAN round trip, {bus} bus", f"p99 <= {f(target, 0)} ms",
                           (f"{f(min(p99s))}-{f(max(p99s))} ms" if len(p99s) > 1
                            else f"{f(p99s[0])} ms") + f" ({len(p99s)} run{'s' if len(p99s) > 1 else ''})",
                           max(p99s) <= target, "docs/benchmarks.md#can-bus"))
    return out + made_by(rep), status


def sec_can_floor(reps) -> tuple[list[str], list]:
    mine = [r for r in reps if r["header"]["bench"] == "bench_can_floor"]
    out = ["## CAN floor", "", "`bench/bench_can_floor.py`: python-can's virtual bus and two "
           "Notifiers carrying the same 15 frames a cycle with no driver and no simulator work: "
           "the floor under the CAN bus's round trip on this machine; `--breakdown`: where the "
           "real driver's and simulator's cycle goes.", ""]
    if not mine:
        return out + missing("bench_can_floor", "python bench/bench_can_floor.py --report docs/bench/bench_can_floor.json"), []
    for rep in sorted(mine, key=lambda r: r["header"]["date"]):
        if "breakdown" in rep:
            out += table(["from the cycle's start", "p50", "p99"],
                         [[n, f(v["p50_ms"], 2, "ms"), f(v["p99_ms"], 2, "ms")]
                          for n, v in rep["breakdown"].items()])
        else:
            out += table(["virtual bus floor", "cycles", "p50", "p99", "max"],
                         [[f"SCHED_FIFO {rep['priority']}" if rep["priority"] else "normal scheduler",
                           rep["cycles"], f(rep["p50_ms"], 2, "ms"), f(rep["p99_ms"], 2, "ms"),
                           f(rep["max_ms"], 2, "ms")]])
        out += made_by(rep)
    return out, []


def sec_viz_cost(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_viz_daemon", "python bench/bench_viz_daemon.py --seconds 80 --interleave 1 --report docs/bench/bench_viz_daemon.json",
                     ["## Viewing cost", "", "`bench/bench_viz_daemon.py`: the shipped planar4 simulation at "
                      "a 500 Hz control rate, the optimizer in its process; \"on\" is Foxglove with a client "
                      "reading every channel, the run's MCAP, ROS 2 and a Zenoh subscriber, the clients in a "
                      "process of their own on the same cores. Target: with everything on, the control "
                      "loop's lateness p99 within 0.1 ms of everything off, and no frame overrun.", ""])
    if rep is None:
        return out, []
    rows = []
    for mode, r in rep["runs"].items():
        c, fr = r["control"], r["frame"]
        rows.append([mode, f(c["lateness_p50_ms"], 3), f(c["lateness_p99_ms"], 3),
                     f(fr["lateness_p99_ms"], 3), fr["overruns"],
                     f"{fr['stalls_over_2ms']} ({fr['stalls_with_machine_stall']})"])
    out += table(["viewing", "control late p50 ms", "control late p99 ms", "frame late p99 ms",
                  "frame overruns", "frame stalls >= 2 ms (machine's)"], rows)
    a = rep["acceptance"]
    pw = (rep.get("interleaved") or {}).get("paired_windows")
    out += [f"Control p99, on - off: pooled **{a['delta_ms']:+.3f} ms** ({yes(a['lateness_met'])})"
            + (f"; the median of {pw['pairs']} paired 1 s windows {pw['median_delta_p99_ms']:+.3f} ms "
               f"(quartiles {pw['q25_ms']:+.3f} / {pw['q75_ms']:+.3f} ms)" if pw else "")
            + f". Frame overruns with everything on: {a['frame_overruns_on']} "
            f"({yes(a['overruns_met'])}).", ""]
    on = rep["runs"]["on"].get("stages") or {}
    if on:
        out += ["Per call with everything on (wall time, waits for the interpreter lock and the "
                "CPU included), ms:", ""]
        out += table(["stage", "calls", "p50", "p99"],
                     [[n, v["calls"], f(v["p50_ms"], 3), f(v["p99_ms"], 3)] for n, v in on.items()])
    status = [("viewing on: control p99 within 0.1 ms of off, no frame overrun",
               "+0.1 ms; 0 overruns", f"{a['delta_ms']:+.3f} ms; {a['frame_overruns_on']}",
               a["lateness_met"] and a["overruns_met"], "docs/viewing.md#what-it-costs")]
    return out + made_by(rep), status


def sec_viz_stages(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_viz", "python bench/bench_viz.py --report docs/bench/bench_viz.json",
                     ["## Viewing stages", "", "`bench/bench_viz.py`: the viewing's stages standalone per "
                      "scene, in ms per frame.", ""])
    if rep is None:
        return out, []
    rows = []
    for scene, s in rep["scenes"].items():
        for stage, v in s.items():
            if isinstance(v, dict) and "p50_ms" in v:
                rows.append([scene, stage, f(v["p50_ms"], 3), f(v["p99_ms"], 3), f(v["max_ms"], 3)])
    out += table(["scene", "stage", "p50", "p99", "max"], rows)
    return out + made_by(rep), []


def sec_memory(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_memory", "python bench/bench_memory.py --seconds 1800 --out docs/bench/bench_memory.json",
                     ["## Memory", "", "`bench/bench_memory.py`: resident memory of every process of a long "
                      "`amsipd run --out DIR` with a Foxglove client reading every channel. Target: under "
                      "2 MB of growth after the first minute, flat over the second half.", ""])
    if rep is None:
        return out, []
    rows, ok_all = [], True
    for name, p in rep["processes"].items():
        ok_all &= bool(p["growth_ok"])
        rows.append([name, f(p["rss_1min_mb"], 1, "MB"), f(p["rss_end_mb"], 1, "MB"),
                     f"{p['growth_after_1min_mb']:+.2f} MB", f(p["growth_second_half_kb_s"], 2, "kB/s"),
                     yes(p["growth_ok"])])
    out += table(["process", "after 1 min", "at the end", "growth after 1 min",
                  "growth over the second half", "met"], rows)
    secs = rep.get("args", {}).get("seconds")
    status = [("memory over a long run", "< 2 MB after the first minute",
               f"{f(max(p['growth_after_1min_mb'] for p in rep['processes'].values()))} MB "
               f"(worst process, {f(secs / 60, 0) if secs else '?'} min)", ok_all,
               "docs/benchmarks.md#memory")]
    return out + made_by(rep), status


def sec_mujoco(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_mujoco", "python bench/bench_mujoco.py --steps 20000 --seconds 20 "
                     "--daemon --report docs/bench/bench_mujoco.json",
                     ["## MuJoCo", "", "The MuJoCo driver ([mujoco](mujoco.md)): `amsipd run` on each "
                      "MuJoCo config for its whole path beside the machine probe, then the physics "
                      "free-running and paced by the driver's own thread.", ""])
    if rep is None:
        return out, []
    rows, ok_all = [], True
    for r in rep.get("daemon", []):
        loops = r.get("loops") or {}
        over = [loops.get(k, {}).get("overruns") for k in ("control", "frame")]
        ok = (r["exit_code"] == 0 and r["contacts"] == 0 and r["min_distance_m"] >= r["clearance_margin_m"]
              and r["S_actual_min"] > 0 and r["tracking_error_max_mm"] <= 1.0 and not any(over))
        ok_all &= ok
        rows.append([r["config"].removesuffix(".yaml"), r["exit_code"],
                     f"{f(r['path_time_s'], 1)} s ({f(r['path_duration_s'], 0)} s)", r["contacts"],
                     f"{f(1e3 * r['min_distance_m'], 1)} mm ({f(1e3 * r['clearance_margin_m'], 0)} mm)",
                     f(r["S_actual_min"], 3), f(r["tracking_error_max_mm"]) + " mm",
                     " / ".join(str(o) for o in over), f(r.get("realtime_factor"), 4), yes(ok)])
    out += table(["config", "exit", "path time (path)", "contacts", "MuJoCo min distance (margin)",
                  "S min", "hand error max", "overruns control / frame", "real-time factor", "met"], rows)
    rows = [[r["config"].removesuffix(".yaml"), f"{f(r['step_us_p50'], 1)} / {f(r['step_us_p99'], 1)} us",
             f"{f(r['distance_query_us'], 1)} us ({r['distance_pairs']})",
             f"{f(r['physics_per_control_cycle_us'], 0)} us ({f(r['steps_per_control_cycle'], 0)} steps)",
             f"{f(r['free_running_realtime_factor'], 0)} x"] for r in rep.get("free_running", [])]
    out += ["Free-running (no pacing, one thread):", ""]
    out += table(["config", "step CPU p50 / p99", "distance query (pairs)", "physics per control cycle",
                  "real-time factor"], rows)
    rows = [[r["config"].removesuffix(".yaml"), f"{r['steps']:,} ({f(r['expected_steps'], 0)})",
             f(r["realtime_factor"], 4), r["late_steps"], f(r["lateness_max_ms"]) + " ms",
             f(r["step_cost_us_mean"], 1) + " us",
             f"{f((r.get('probe') or {}).get('p99_ms'))} / {f((r.get('probe') or {}).get('max_ms'))} ms"]
            for r in rep.get("paced", [])]
    out += ["Paced by the driver's physics thread (SCHED_FIFO, absolute deadlines), commanded at 100 Hz:", ""]
    out += table(["config", "steps (expected)", "real-time factor", "late steps", "lateness max",
                  "step CPU mean", "probe p99 / max"], rows)
    status = [("MuJoCo runs: whole path, no contact, distance >= margin, S > 0, hand <= 1 mm, no overrun",
               "every MuJoCo config", f"{len(rep.get('daemon', []))} configs, contacts "
               f"{sum(r['contacts'] for r in rep.get('daemon', []))}", ok_all, "docs/benchmarks.md#mujoco")]
    return out + made_by(rep), status


# the make targets timed on a fresh clone, each with its limit in seconds
FRESH_TARGETS = (("run", 180.0), ("test", 480.0), ("test-fast", 90.0))
FRESH_COMMAND = "python bench/bench_fresh_clone.py --targets run --report docs/bench/bench_fresh_clone.json"


def minutes(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return (f"{m} min {s} s" if s else f"{m} min") if m else f"{s} s"


def fresh_runs(reps) -> list[tuple[dict, dict, float]]:
    """For each target of FRESH_TARGETS, the newest report's run of it: (report, run, limit)."""
    out = []
    for target, limit in FRESH_TARGETS:
        mine = [(r, run) for r in reps if r["header"]["bench"] == "bench_fresh_clone"
                for run in r.get("runs", []) if run["target"] == target]
        if mine:
            r, run = max(mine, key=lambda x: x[0]["header"]["date"])
            out.append((r, run, limit))
    return out


def sec_fresh_clone(reps) -> tuple[list[str], list]:
    out = ["## Fresh clone", "", "`bench/bench_fresh_clone.py`: `git clone` of the checkout, then "
           "`make TARGET` with an empty numba cache, timed from the clone to the end; the parts "
           "from the Makefile's stamps (the install, the warm-ups, then the target's command), and "
           "the CPU of every process it started: on a shared machine the time is the load's as "
           "much as the command's, its CPU is not. "
           "The install takes its packages from pip's cache where pip keeps one, as a user's second "
           "install would. Targets: `make run` <= 3 min, `make test` <= 8 min, `make test-fast` "
           "<= 90 s.", ""]
    runs = fresh_runs(reps)
    if not runs:
        return out + missing("bench_fresh_clone", FRESH_COMMAND), []
    rows, status = [], []
    for r, run, limit in runs:
        ok = run["exit_code"] == 0 and run["seconds"] <= limit
        load = run["load_average"]
        rows.append([f"`make {run['target']}`", minutes(run["seconds"]),
                     minutes(run["cpu_s"]) if run.get("cpu_s") is not None else "-", run["exit_code"],
                     ", ".join(f"{k} {minutes(v)}" for k, v in run["parts_s"].items()),
                     f"{f(load['before'][0])} / {f(load['after'][0])}", run["commit"] or "-",
                     r["header"]["date"][:16].replace("T", " "), yes(ok)])
        status.append((f"make {run['target']} on a fresh clone", f"<= {minutes(limit)}",
                       f"{minutes(run['seconds'])} (load average {f(load['before'][0])})", ok,
                       "docs/benchmarks.md#fresh-clone"))
    out += table(["command", "measured", "CPU (user + system)", "exit", "of which", "load average before / after",
                  "commit", "date (UTC)", "met"], rows)
    for r, run, _ in runs:
        if run["target"] == "run" and run.get("run"):
            s = run["run"]
            out += [f"The run of `make run`: S of the actual arm min {f(s['S_actual_min'], 3)}, "
                    f"collisions {s['collisions']}, tracking max "
                    f"{f(1e3 * s['tracking_error_max_m'], 2)} mm, frame overruns "
                    f"{s['frame_overruns']}, control overruns {s['control_overruns']}.", ""]
    for r in {id(r): r for r, _, _ in runs}.values():
        out += made_by(r)
    return out, status


def timings_line(reps) -> str:
    """The README's one line of measured figures: each target's newest fresh-clone time."""
    runs = fresh_runs(reps)
    if not runs:
        return f"No fresh-clone measurement yet: `{FRESH_COMMAND}`."
    bits = [f"`make {run['target']}` {minutes(run['seconds'])} ("
            + (f"CPU {minutes(run['cpu_s'])}, " if run.get("cpu_s") is not None else "") + "load average "
            f"{f(run['load_average']['before'][0])}, {run['commit'] or 'commit not recorded'}, "
            f"{r['header']['date'][:10]})" for r, run, _ in runs]
    return ("Measured in a fresh clone with an empty numba cache on this project's 2-core virtual "
            f"machine, shared with other sessions: {'; '.join(bits)} "
            "([how, and the parts](docs/benchmarks.md#fresh-clone); earlier figures: "
            "[CHANGELOG.md](CHANGELOG.md)).")


def sec_peer(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_peer_neo", "python bench/bench_peer_neo.py --report docs/bench/bench_peer_neo.json",
                     ["## The peer on the same work", "", "`bench/bench_peer_neo.py`: NEO (Haviland and "
                      "Corke, the Robotics Toolbox for Python's reactive QP: the pose task as an equality "
                      "with slack, `joint_velocity_damper`, a collision damper per link segment with the "
                      "stopping distance d_s) and amsipd on the same scene, both measured by one code "
                      "(Pinocchio on the project's URDF): the TCP's position and orientation error, the "
                      "arm's smallest distance to the box along the chain through every joint origin from "
                      "joint 2 to the TCP, E mean and S min of the shapes on the pose task's index and on "
                      "the position task's, and the largest joint speed.", ""])
    if rep is None:
        return out, []
    rows = []
    for r in rep["runs"]:
        m = r["measured"]
        rows.append([r["run"], f(m["position_error_max_mm"], 3), f(m["orientation_error_max_deg"], 3),
                     f(m["chain_clearance_min_m"], 3), f(m["E_mean_pose"], 3), f(m["S_min_pose"], 3),
                     f(m["E_mean_position"], 3),
                     f"{f(m['joint_speed_max_rad_s'])} ({f(100 * m['joint_speed_max_of_limit'], 0)} %)"])
    out += table(["run", "position error max mm", "orientation error max deg", "chain to the box min m",
                  "E mean (pose)", "S min (pose)", "E mean (position)", "joint speed max rad/s (of limit)"],
                 rows)
    am, neo = rep["runs"][0], [r for r in rep["runs"][1:]]
    if rep.get("amsipd_scene") == rep.get("scene") and neo:
        ref = max(neo, key=lambda r: r["measured"]["chain_clearance_min_m"])["measured"]
        m = am["measured"]
        ok = (m["position_error_max_mm"] <= 0.5 and m["orientation_error_max_deg"] <= 0.1
              and m["chain_clearance_min_m"] >= ref["chain_clearance_min_m"]
              and m["E_mean_pose"] >= max(r["measured"]["E_mean_pose"] for r in neo))
        out += [f"amsipd within 0.5 mm and 0.1 deg, its chain clearance and E mean (pose) at least "
                f"NEO's: {yes(ok)}.", ""]
    else:
        out += [f"*Not judged: amsipd ran {rep.get('amsipd_scene')}, not {rep.get('scene')} (its "
                "orientation error is the TCP's turn from its start).*", ""]
    code = rep.get("amsipd_code") or {}
    if code.get("root", ".") != ".":
        out += [f"amsipd (its simulator and the index) from commit {code.get('commit')}, imported ahead "
                "of the bench's checkout (PYTHONPATH); the bench itself at the header's commit.", ""]
    return out + made_by(rep), []


def sec_jobs(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_jobs", "python bench/bench_jobs.py --report docs/bench/bench_jobs.json",
                     ["## Jobs", "", "`bench/bench_jobs.py`: a job submitted to `amsipd run --idle` of "
                      "planar4 over Zenoh, from the submit to the daemon's reply (the whole check: "
                      "reach, the workpiece, the approach with S > 0) and to the first `job` sample "
                      "that shows it approaching; each submission cancelled on its approach, the "
                      "next checked from where the hand stopped. Target: submit-to-approaching p99 "
                      "<= 200 ms.", ""])
    if rep is None:
        return out, []
    rows = [[what, str(rep[k]["n"]), f(rep[k]["p50_ms"], 1), f(rep[k]["p90_ms"], 1),
             f(rep[k]["p99_ms"], 1), f(rep[k]["max_ms"], 1)]
            for what, k in (("the reply (the check)", "submit_to_reply"),
                            ("`approaching` on the job topic", "submit_to_approaching"))]
    out += table(["from the submit to", "submissions", "p50 ms", "p90 ms", "p99 ms", "max ms"], rows)
    p99 = rep["submit_to_approaching"]["p99_ms"]
    status = [("submit-to-approaching latency (planar4)", "p99 <= 200 ms", f"{f(p99, 1)} ms",
               p99 <= rep["target_p99_ms"], "docs/benchmarks.md#jobs")]
    return out + made_by(rep), status


def sec_pose_scans(reps) -> tuple[list[str], list]:
    command = "python bench/bench_pose_scans.py --report docs/bench/pose_scans.json"
    out, rep = begin(reps, "bench_pose_scans", command, [
        "## Pose scenes offline", "", "`bench/bench_pose_scans.py`: `amsipd simulate --scan-every 33` "
        "of the shipped pose scenes (the tool's pose, or its axis for `iiwa-shelf-axis`), seeds 1-3, "
        "one run after another. Acceptance: the TCP within 0.5 mm of the path, its orientation (the "
        "tool axis for an axis task) within 0.1 degree, S of the actual arm > 0 throughout, no "
        "collision, and the GA at >= 0.99 of the global exploration's S at the 5th percentile of the "
        "scan frames (in the self-motion the task leaves).", ""])
    if rep is None:
        return out, []
    rows, ok_all = [], bool(rep.get("complete"))
    for r in rep["runs"]:
        ok_all &= bool(r["accepted"])
        if r["exit"]:
            rows.append([r["scene"], r["seed"], f"exit {r['exit']}", "-", "-", "-", f"`{r['command']}`",
                         yes(False)])
            continue
        rows.append([r["scene"], r["seed"], f(r["position_max_mm"], 4), f(r["orientation_max_deg"], 4),
                     f(r["S_actual_min"], 3), f(r["ga_over_max_p05"], 4), f"`{r['command']}`",
                     yes(r["accepted"])])
    out += table(["scene", "seed", "TCP position max mm", "orientation max deg", "S min (actual)",
                  "GA / max p05", "command", "acceptance"], rows)
    if not rep.get("complete"):
        out += ["*The bench was stopped before its last run: the runs above only.*", ""]
    status = [("pose scenes offline: TCP on the pose, S > 0, GA near the maximum",
               "<= 0.5 mm, <= 0.1 deg, S > 0, GA / max p05 >= 0.99",
               f"{len(rep['runs'])} runs", ok_all, "docs/benchmarks.md#pose-scenes-offline")]
    return out + made_by(rep), status


def sec_ga(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_ga", "python bench/bench_ga.py --report docs/bench/bench_ga.json", [
        "## GA generation", "", "`bench/bench_ga.py`: one generation of the 1-step GA per frame on "
        "the actual arm's states of an offline run (330 frames, one thread), the scene's own "
        "optimizer block; a pose or axis task's generation includes the closure onto the task "
        "(the planar pose closure, a chain's DLS projection onto all the task's rows).", ""])
    if rep is None:
        return out, []
    rows, pose_ok = [], []
    for r in rep["scenes"]:
        for label, b in r["blocks"].items():
            g, target = b["generation"], r.get("generation_target_mean_ms")
            ok = None if target is None else g["mean_ms"] <= target
            if ok is not None:
                pose_ok.append(ok)
            rows.append([r["scene"], r.get("arm", "-"), r.get("task", "-"), label, f(g["mean_ms"], 3),
                         f(g["p99_ms"], 3), f(g["max_ms"], 3), f(b["frame"]["mean_ms"], 3),
                         "-" if target is None else f"<= {f(target, 1)} ms mean", yes(ok)])
    out += table(["scene", "arm", "task", "block", "generation mean ms", "p99 ms", "max ms",
                  "frame mean ms", "target", "met"], rows)
    status = [("a pose task's GA generation, the closure included", "<= 1 ms mean",
               f"{len(pose_ok)} arms", all(pose_ok), "docs/benchmarks.md#ga-generation")] if pose_ok else []
    return out + made_by(rep), status


def sec_ros2_latency(reps) -> tuple[list[str], list]:
    out, rep = begin(reps, "bench_ros2_latency", "python bench/bench_ros2_latency.py --seconds 30 "
                     "--report docs/bench/bench_ros2_latency.json",
                     ["## ROS 2 command latency", "", "`bench/bench_ros2_latency.py`: the ros2_control "
                      "driver's write() to the stand-in robot's receipt (another process, the loopback), "
                      "100 Hz, per backend: rmw_zenoh through a loopback router, real rclpy on Fast DDS "
                      "(the driver's UDP-on-127.0.0.1 profile); and what read() + write() take in the "
                      "control thread, in ms.", ""])
    if rep is None:
        return out, []
    rows = [[r["backend"], f"{r['commands_received']} / {r['commands_sent']}", str(r["lost"]),
             f(r["latency"]["p50_ms"], 2), f(r["latency"]["p99_ms"], 2), f(r["latency"]["max_ms"], 2),
             f(r["driver_read_write"]["p50_ms"], 3), f(r["driver_read_write"]["p99_ms"], 3)]
            for r in rep["results"]]
    out += table(["backend", "received", "lost", "latency p50", "p99", "max", "read+write p50", "p99"], rows)
    return out + made_by(rep), []


SECTIONS = (sec_index, sec_ga, sec_offline, sec_pose_scans, sec_peer, sec_mujoco, sec_loop, sec_probe, sec_faults,
            sec_camera, sec_vision, sec_can, sec_can_floor, sec_viz_cost, sec_viz_stages, sec_memory, sec_jobs,
            sec_fresh_clone, sec_ros2_latency)


# ---------------------------------------------------------------- the pages

def render(reports: list[dict] | None = None) -> tuple[str, str]:
    """``(docs/benchmarks.md, the README's status block)``; the README's line of set-up and test
    times: :func:`render_timings`."""
    reps = load_reports() if reports is None else reports
    page = ["# Benchmarks", "",
            f"<!-- Generated by `{REGENERATE}` from docs/bench/*.json and the offline scenes' "
            "summary.json: do not edit by hand; tests/docs/test_docs_generated.py fails when it is "
            "stale. -->", "",
            "The newest report of each bench kept in `docs/bench/`, each table with the command "
            "that made it. The machine is this workplace's 2-core virtual machine, shared with "
            "other sessions, whose virtual CPUs stall by themselves for up to about 80 ms "
            "([the machine alone](#the-machine-alone)): timing maxima are the machine's as much as "
            "the code's. How to run the benches: "
            "[bench/README.md](../bench/README.md). Earlier runs and what they showed: "
            "[notes](notes.md).", ""]
    status = []
    for sec in SECTIONS:
        lines, st = sec(reps)
        page += lines
        status += st
    block = [f"{BEGIN}: generated by `{REGENERATE}` from the bench reports; do not edit by hand -->",
             ""]
    block += table(["capability", "target", "latest measured", "met"],
                   [[f"[{c}]({link})", t, m, yes(ok)] for c, t, m, ok, link in status])
    block.append(END)
    return "\n".join(page).rstrip() + "\n", "\n".join(block)


def render_timings(reports: list[dict] | None = None) -> str:
    """The README's block of set-up and test times, its markers included."""
    reps = load_reports() if reports is None else reports
    return "\n".join([f"{TIMES_BEGIN}: generated by `{REGENERATE}` from the bench reports; do not "
                      "edit by hand -->", timings_line(reps), TIMES_END])


def splice(text: str, block: str, where: str, begin_end: tuple[str, str] = (BEGIN, END)) -> str:
    begin_mark, end_mark = begin_end
    start, end = text.find(begin_mark), text.find(end_mark)
    if start < 0 or end < start:
        raise ValueError(f"{where}: no {begin_mark} ... {end_mark} block (allowed: a page with both)")
    return text[:start] + block + text[end + len(end_mark):]


def pages() -> dict[Path, str]:
    page, block = render()
    readme = splice(README.read_text(), block, "README.md")
    readme = splice(readme, render_timings(), "README.md", (TIMES_BEGIN, TIMES_END))
    return {PAGE: page, README: readme}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help="regenerate docs/benchmarks.md, "
                       "the README's status table and its line of times in place")
    group.add_argument("--check", action="store_true", help="exit 1 when one is stale")
    args = ap.parse_args(argv)
    if not (args.write or args.check):
        sys.stdout.write(render()[0])
        return 0
    stale = []
    for path, text in pages().items():
        if args.write:
            path.write_text(text)
        elif path.read_text() != text:
            stale.append(path)
    for path in stale:
        print(f"{path.relative_to(ROOT)}: stale (regenerate: {REGENERATE})", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
