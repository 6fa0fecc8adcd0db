"""The camera's acceptance runs (issue 10): the daemon on config/planar4_camera.yaml and
config/planar4_obstacle.yaml, the whole paper path in real time, the arm judged against the
scene file's true geometry.

    python bench/bench_camera.py [--runs N] [--configs planar4_camera,planar4_obstacle]
                                 [--out DIR] [--json]

Each run is ``amsipd run --config C --duration 56 --out DIR/C-k`` in this process (the report,
its figures and summary.json land there), next to ``bench/probe.py`` (bench_loop.py's machine
probe): a loop stall that overlaps a probe stall is the machine's. Per run: S of the actual arm
(true geometry, obstacles included) min, collisions (the body's specified points and the whole
hand link), the hand's error across the true path (max, rms) and to the true r_d(t) (max), the
obstacle response, and the loops' lateness with stalls attributed. Prints a table and a JSON
report.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402
from bench_loop import coincides, free_port  # noqa: E402

from amsipd.offline.runlog import write_run_report  # noqa: E402
from amsipd.runtime.service import Service  # noqa: E402
from amsipd.runtime.telemetry import NullTelemetry  # noqa: E402
from amsipd.schema.daemon import load_daemon_config  # noqa: E402

DURATION_S = 56.0  # the 50 s path, the wait for the camera's first path, and a rest at the end


def one_run(config: Path, out: Path) -> dict:
    sets = [f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", "loop.stats_interval_s=60"]
    cfg = load_daemon_config(config, sets)
    d = Service(cfg, config, sets, duration_s=DURATION_S, keep_records=True,
                telemetry_factory=lambda c, e: NullTelemetry(), keep_samples_s=DURATION_S + 5)
    prio = cfg.realtime.sched_fifo_priority + 1 if cfg.realtime.sched_fifo_priority > 0 else 0
    probe = subprocess.Popen([sys.executable, str(ROOT / "bench" / "probe.py"), "--seconds",
                              f"{DURATION_S + 25:.1f}", "--priority", str(prio),
                              "--threshold-ms", "1"], stdout=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    code = d.run()
    wall = time.monotonic() - t0
    probe_out = json.loads(probe.communicate()[0])  # it runs on a little past the daemon
    rec = d.records
    summary = write_run_report(d.world, rec.arrays(), d.frame_stats.summary(), d.control_stats.summary(),
                               cfg, out, rec.views, rec.maps)
    p_ev = np.array(probe_out.get("events", [])).reshape(-1, 2)
    loops = {}
    for name, st in (("frame", d.frame_stats), ("control", d.control_stats)):
        dl, lt = st.events()
        ev = np.c_[dl / 1e9, lt * 1e3] if len(dl) else np.zeros((0, 2))
        machine = np.array([coincides(t, L / 1e3, p_ev) for t, L in ev], bool)
        own = ev[~machine, 1]
        loops[name] = {"lateness_p99_ms": 1e3 * summary[name].get("lateness_p99_s", 0.0),
                       "lateness_max_ms": 1e3 * summary[name].get("lateness_max_s", 0.0),
                       "overruns": summary[name]["overruns"], "stalls_over_2ms": int(len(ev)),
                       "stalls_with_machine_stall": int(machine.sum()),
                       "own_stall_max_ms": float(own.max()) if own.size else 0.0}
    return {"config": str(config.relative_to(ROOT)), "exit_code": int(code), "wall_s": wall,
            "out": str(out), "S_actual_min": summary["S_actual_min"],
            "collisions": summary["collisions"], "path_error_max_mm": 1e3 * summary["path_error_max_m"],
            "path_error_rms_mm": 1e3 * summary["path_error_rms_m"],
            "tracking_error_max_mm": 1e3 * summary["tracking_error_max_m"],
            "S_seen_min": summary["S_seen_min"], "obstacles": summary.get("obstacles", []),
            "loops": loops, "probe_stalls_over_10ms": int((p_ev[:, 1] >= 10).sum()) if p_ev.size else 0,
            "probe_max_ms": float(p_ev[:, 1].max()) if p_ev.size else None}


def table(runs: list[dict]) -> str:
    head = ("| config | exit | S min (true) | collisions | across path max / rms | to r_d(t) max | "
            "obstacle: imaginary clear / actual changes | control p99 / max (own) | probe max |")
    lines = [head, "|" + "---|" * 9]
    for r in runs:
        ob = r["obstacles"][0] if r["obstacles"] else None
        obs = "-" if ob is None else (
            f"{_s(ob['imaginary_clear_after_s'])} / {_s(ob['actual_shape_change_after_s'])}")
        c = r["loops"]["control"]
        lines.append(f"| {Path(r['config']).stem} | {r['exit_code']} | {r['S_actual_min']:.3f} | "
                     f"{r['collisions']} | {r['path_error_max_mm']:.2f} / {r['path_error_rms_mm']:.2f} mm | "
                     f"{r['tracking_error_max_mm']:.2f} mm | {obs} | {c['lateness_p99_ms']:.2f} / "
                     f"{c['lateness_max_ms']:.1f} ({c['own_stall_max_ms']:.1f}) ms | "
                     f"{r['probe_max_ms'] or 0:.1f} ms |")
    return "\n".join(lines)


def _s(v) -> str:
    return "never" if v is None else f"{v:.2f} s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--configs", default="planar4_camera,planar4_obstacle")
    ap.add_argument("--out", type=Path, default=None, help="where the runs' reports go (default: a temporary directory)")
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    run = reportlib.start(argv=None if argv is None else ["bench/bench_camera.py", *argv])
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_camera_"))
    runs = []
    for k in range(args.runs):
        for name in args.configs.split(","):
            print(f"run {k + 1}/{args.runs}: {name} ...", file=sys.stderr, flush=True)
            runs.append(one_run(ROOT / "config" / f"{name}.yaml", out / f"{name}-{k + 1}"))
    report = run.finish({"runs": runs, "date": time.strftime("%Y-%m-%d")},
                        probe=reportlib.worst_probe([{"max_ms": r.get("probe_max_ms")}
                                                     for r in runs]))
    reportlib.write(report, args.report)
    if not args.json:
        print(table(runs))
    print(reportlib.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
