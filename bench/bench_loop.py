"""Timing of the daemon's loops on this machine: the 33 Hz frame clock (camera, one GA
generation, telemetry) and the control thread (default 500 Hz), with the optimizer in a thread
and in a separate process, measured in the same run.

    python bench/bench_loop.py --minutes M [--control-hz 500] [--json] [--isolation thread,process]

Each isolation runs the daemon in this process for M minutes on config/planar4_sim.yaml with
the simulated arm and telemetry on a free loopback port; the first 5 s (start-up) are not
counted. Prints a table and a JSON report.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import socket
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from amsipd.daemon import Daemon, _telemetry_factory  # noqa: E402
from amsipd.daemon_config import load_daemon_config  # noqa: E402

WARMUP_S = 5.0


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
        "period_ms": period_s * 1e3,
    }


def measure(isolation: str, minutes: float, control_hz: float, config: Path,
            extra: list[str]) -> dict:
    sets = [f"optimizer.isolation={isolation}", f"loop.control_rate_hz={control_hz}",
            f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", "loop.stats_interval_s=60", *extra]
    cfg = load_daemon_config(config, sets)
    duration = minutes * 60 + WARMUP_S
    d = Daemon(cfg, config, sets, duration_s=duration, telemetry_factory=_telemetry_factory,
               keep_samples_s=duration + 5)
    t0 = time.monotonic()
    code = d.run()
    out = {"exit_code": code, "wall_s": time.monotonic() - t0}
    for name, st, rate in (("frame", d.frame_stats, cfg.loop.frame_rate_hz),
                           ("control", d.control_stats, control_hz)):
        late, work, missed = st.window()
        skip = int(WARMUP_S * rate)
        out[name] = stats(late[skip:], work[skip:], missed[skip:], 1.0 / rate)
        out[name]["overruns_including_start_up"] = st.overruns
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--control-hz", type=float, default=500.0)
    ap.add_argument("--isolation", default="thread,process")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "planar4_sim.yaml")
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--set", action="append", default=[], metavar="DOTTED.KEY=VALUE",
                    help="extra daemon overrides, e.g. --set realtime.sched_fifo_priority=50")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    report = {"minutes": args.minutes, "control_hz": args.control_hz, "overrides": args.set,
              "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version()},
              "runs": {}}
    for iso in args.isolation.split(","):
        print(f"measuring optimizer.isolation={iso} for {args.minutes:g} min ...", file=sys.stderr)
        report["runs"][iso] = measure(iso, args.minutes, args.control_hz, args.config, args.set)
    if not args.json:
        print(f"{'isolation':10} {'loop':8} {'cycles':>8} {'late p50':>9} {'late p99':>9} "
              f"{'late max':>9} {'overruns':>8} {'work p99':>9}")
        for iso, r in report["runs"].items():
            for loop in ("frame", "control"):
                s = r[loop]
                print(f"{iso:10} {loop:8} {s['cycles']:8d} {s['lateness_p50_ms']:8.3f}m "
                      f"{s['lateness_p99_ms']:8.3f}m {s['lateness_max_ms']:8.3f}m {s['overruns']:8d} "
                      f"{s['work_p99_ms']:8.3f}m")
        print("(m = milliseconds)")
    print(json.dumps(report))


if __name__ == "__main__":
    main()
