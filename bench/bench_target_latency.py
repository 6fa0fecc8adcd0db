"""How long an optimizer result takes to reach the arm: from the moment the optimizer computed it
(its ``t_done_s``, monotonic) to the end of the first control cycle that commanded from it.

    python bench/bench_target_latency.py [--seconds 30] [--trials 3] [--config FILE]
                                         [--set DOTTED.KEY=VALUE ...] [--json] [--report FILE.json]

Each trial runs the daemon in this process on config/planar4_sim.yaml (or ``--config``) for
``--seconds`` after READY, with the control loop's latency probe on
(``AMSIPD_TARGET_LATENCY_PROBE``: the control loop records one sample per new result, nothing
per cycle otherwise); the first ``WARMUP_S`` are not counted. The latency is the sum of the
route's waits: the optimizer's result to the reader of its slot, and the reader's next control
cycle (one period at most when the control loop reads the slot itself). Every trial reports its
samples' p50 / p90 / p99 / max and the load average before and after it: other processes on the
machine move the figures, so compare runs made back to back.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402

from amsipd.runtime.control_loop import TARGET_LATENCY_ENV  # noqa: E402
from amsipd.runtime.service import Service  # noqa: E402
from amsipd.runtime.telemetry import NullTelemetry  # noqa: E402
from amsipd.schema.daemon import load_daemon_config  # noqa: E402

WARMUP_S = 3.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def trial(config: Path, seconds: float, extra: list[str]) -> dict:
    os.environ[TARGET_LATENCY_ENV] = "1"
    sets = [f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", "loop.stats_interval_s=60", *extra]
    cfg = load_daemon_config(config, sets)
    load_before = list(os.getloadavg())
    d = Service(cfg, config, sets, duration_s=seconds + WARMUP_S,
                telemetry_factory=lambda c, e: NullTelemetry(), install_signals=False)
    code = d.run()
    if code != 0 or d.latency_stats is None:
        sys.exit(f"the daemon ended with exit {int(code)}: {d.fault}")
    late = d.latency_stats.window()[0]
    late = late[int(WARMUP_S * cfg.loop.frame_rate_hz):]  # about one result a frame
    if late.size == 0:
        sys.exit("no optimizer result reached the control loop")
    ms = late * 1e3
    return {"exit_code": int(code), "results": int(late.size),
            "control_rate_hz": cfg.loop.control_rate_hz, "frame_rate_hz": cfg.loop.frame_rate_hz,
            "control_isolation": cfg.loop.control_isolation,
            "optimizer_isolation": cfg.optimizer.isolation,
            "latency_p50_ms": float(np.percentile(ms, 50)),
            "latency_p90_ms": float(np.percentile(ms, 90)),
            "latency_p99_ms": float(np.percentile(ms, 99)),
            "latency_max_ms": float(ms.max()), "latency_mean_ms": float(ms.mean()),
            "load_average_before": load_before, "load_average_after": list(os.getloadavg())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "planar4_sim.yaml")
    ap.add_argument("--set", action="append", default=[], metavar="DOTTED.KEY=VALUE")
    ap.add_argument("--json", action="store_true")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    rec = reportlib.start()
    t0 = time.monotonic()
    trials = []
    for k in range(args.trials):
        trials.append(trial(args.config, args.seconds, args.set))
        t = trials[-1]
        print(f"trial {k + 1}: {t['results']} results, latency p50 {t['latency_p50_ms']:.2f} ms, "
              f"p90 {t['latency_p90_ms']:.2f}, p99 {t['latency_p99_ms']:.2f}, max "
              f"{t['latency_max_ms']:.2f} (load {t['load_average_before'][0]:.2f} -> "
              f"{t['load_average_after'][0]:.2f})", file=sys.stderr)
    report = rec.finish({"config": str(args.config), "sets": args.set, "seconds": args.seconds,
                         "warmup_s": WARMUP_S, "trials": trials,
                         "wall_s": time.monotonic() - t0})
    if args.json:
        print(reportlib.dumps(report))
    reportlib.write(report, args.report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
