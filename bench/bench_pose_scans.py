"""The shipped pose scenes offline against the global exploration: ``amsipd simulate
--scan-every 33`` of each scene and seed, one after another, and the acceptance of the tool's
pose (the TCP's position max, its orientation max (the tool axis's for an axis task), S of the
actual arm, GA / max at the 5th percentile of the scan frames).

    python bench/bench_pose_scans.py [--scene S ...] [--seed 1 --seed 2 --seed 3]
                                     [--out-dir DIR] [--report docs/bench/pose_scans.json]

Each run is its own ``amsipd simulate`` process (the command in its row); the runs go seed by
seed (every scene's seed 1 first) and the report is written again after every run, so a long
bench that is stopped keeps the rows it made, and ``--resume`` carries on from them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import reportlib

SCENES = ("paper-planar4-pose", "paper-pa10-pose", "panda-box-pose", "iiwa-shelf-axis")
SEEDS = (1, 2, 3)
SCAN_EVERY = 33
# what each run must meet: TCP position max (mm), orientation max (deg), S min, GA / max p05
POSITION_MAX_MM, ORIENTATION_MAX_DEG, GA_P05_MIN = 0.5, 0.1, 0.99


def judge(row: dict) -> bool:
    return (row["position_max_mm"] <= POSITION_MAX_MM
            and row["orientation_max_deg"] <= ORIENTATION_MAX_DEG
            and row["S_actual_min"] > 0 and row["collisions"] == 0
            and row["ga_over_max_p05"] is not None and row["ga_over_max_p05"] >= GA_P05_MIN)


def same_code(commit: str | None) -> bool:
    """Whether nothing a run depends on (the package, the scenes and robots, the drivers)
    changed between ``commit`` and the working tree: a report's runs can be kept."""
    if not commit:
        return False
    done = subprocess.run(["git", "-C", str(reportlib.ROOT), "diff", "--quiet", commit, "--",
                           "amsipd", "config/scenes", "config/robots", "hal", "drivers"])
    return done.returncode == 0


def simulate(scene: str, seed: int, out: Path) -> dict:
    """One ``amsipd simulate`` run; its row of the table."""
    shown = ["amsipd", "simulate", "--scene", scene, "--out", f"out/pose_scans/{scene}-{seed}",
             "--scan-every", str(SCAN_EVERY), "--seed", str(seed)]
    argv = [sys.executable, "-m", "amsipd.cli", *shown[1:4], "--out", str(out), *shown[6:],
            "--json"]
    t0 = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        return {"scene": scene, "seed": seed, "command": " ".join(shown), "exit": done.returncode,
                "error": done.stderr.strip().splitlines()[-1:] or ["?"], "wall_s": wall,
                "accepted": False}
    s = json.loads(done.stdout.strip().splitlines()[-1])
    row = {"scene": scene, "seed": seed, "command": " ".join(shown), "exit": 0,
           "position_max_mm": 1e3 * s["tracking_error_max_m"],
           "orientation_max_deg": s.get("orientation_error_max_deg"),
           "S_actual_min": s["S_actual_min"], "collisions": s["collisions"],
           "ga_over_max_p05": s["ga_over_max_p05"], "ga_over_max_mean": s["ga_over_max_mean"],
           "scan_frames": s["ga_over_max_frames"], "wall_s": wall}
    row["accepted"] = judge(row)
    return row


def print_table(rows: list[dict]) -> None:
    print(f"{'scene':20} {'seed':>4} {'pos max mm':>10} {'rot max deg':>11} {'S min':>7} "
          f"{'GA/max p05':>10} {'wall s':>7}  ok")
    for r in rows:
        if r["exit"]:
            print(f"{r['scene']:20} {r['seed']:4d}  exit {r['exit']}: {r['error'][0]}")
            continue
        print(f"{r['scene']:20} {r['seed']:4d} {r['position_max_mm']:10.4f} "
              f"{r['orientation_max_deg']:11.5f} {r['S_actual_min']:7.3f} "
              f"{r['ga_over_max_p05']:10.4f} {r['wall_s']:7.1f}  {'yes' if r['accepted'] else 'NO'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", default=None, help=f"default: {', '.join(SCENES)}")
    ap.add_argument("--seed", action="append", type=int, default=None, help="default: 1, 2, 3")
    ap.add_argument("--out-dir", type=Path, default=None,
                    help="keep each run's log, summary and figures here (default: a temporary "
                         "folder, removed)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the runs of the --report file that the same code made, run the rest")
    ap.add_argument("--json", action="store_true")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    rec = reportlib.start()
    scenes, seeds = args.scene or list(SCENES), args.seed or list(SEEDS)
    rows: list[dict] = []
    resumed = None
    if args.resume and args.report is not None and args.report.exists():
        old = json.loads(args.report.read_text())
        if same_code(old["header"]["commit"]):
            rows, resumed = [r for r in old["runs"] if r["exit"] == 0], old["header"]["commit"]
    done = {(r["scene"], r["seed"]) for r in rows}
    report = None
    with tempfile.TemporaryDirectory(prefix="pose-scans-") as tmp:
        base = args.out_dir or Path(tmp)
        for seed in seeds:
            for scene in scenes:
                if (scene, seed) in done:
                    continue
                rows.append(simulate(scene, seed, base / f"{scene}-{seed}"))
                rows.sort(key=lambda r: (scenes.index(r["scene"]) if r["scene"] in scenes else 99,
                                         r["seed"]))
                last = next(r for r in rows if (r["scene"], r["seed"]) == (scene, seed))
                print(f"{scene} seed {seed}: {'accepted' if last['accepted'] else 'NOT accepted'}"
                      f" ({last['wall_s']:.0f} s)", file=sys.stderr, flush=True)
                report = rec.finish({"scan_every": SCAN_EVERY, "criteria": {
                    "position_max_mm": POSITION_MAX_MM, "orientation_max_deg": ORIENTATION_MAX_DEG,
                    "S_actual_min": "> 0", "collisions": 0, "ga_over_max_p05": GA_P05_MIN},
                    "runs": rows, "complete": len(rows) == len(scenes) * len(seeds),
                    "resumed_from_commit": resumed})
                reportlib.write(report, args.report)
    if report is None:  # every run resumed
        report = rec.finish({"scan_every": SCAN_EVERY, "runs": rows, "complete": True})
    if args.json:
        print(reportlib.dumps(report))
    else:
        print_table(rows)
    return 0 if all(r["accepted"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
