"""Machine probe with work: how much does the same fixed work cost, cycle to cycle, on this machine?

A process of its own, SCHED_FIFO where permitted (``--priority``, default 50, the control loop's),
wakes every ``--period-ms`` on absolute monotonic deadlines and each time runs the same pure-Python
loop (``--work-iters`` additions: about 0.5 ms here, the control cycle's CPU time at 500 Hz). Its
per-cycle wall time and thread CPU time (time.thread_time) show what the machine adds to a cycle
whose code never changes: on a VM whose vCPUs the hypervisor takes away, the thread CPU time
itself grows (the stolen time is charged to the thread), so a control cycle's CPU time spikes are
not by themselves the control code's.

    python bench/probe_work.py [--seconds 20] [--period-ms 2] [--work-iters 3000] [--json]

Prints a table and one JSON line: wall and CPU time p50/p99/max (ms), cycles whose CPU time was
over 2x its median, and the wake-up lateness p99/max.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def run(seconds: float, period_s: float, iters: int) -> dict:
    n = int(seconds / period_s)
    wall, cpu, late = np.zeros(n), np.zeros(n), np.zeros(n)
    period_ns = int(period_s * 1e9)
    nxt = time.monotonic_ns() + period_ns
    for i in range(n):
        delay = nxt - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        w0, c0 = time.monotonic_ns(), time.thread_time_ns()
        late[i] = (w0 - nxt) / 1e9
        x = 0
        for k in range(iters):
            x += k
        cpu[i], wall[i] = (time.thread_time_ns() - c0) / 1e9, (time.monotonic_ns() - w0) / 1e9
        nxt += period_ns
        now = time.monotonic_ns()
        if now > nxt:  # resume from now, no burst
            nxt += ((now - nxt) // period_ns + 1) * period_ns

    def ms(a, q):
        return float(np.percentile(a, q) * 1e3)

    med = float(np.median(cpu))
    return {"cycles": n, "period_ms": period_s * 1e3, "work_iters": iters,
            "wall_p50_ms": ms(wall, 50), "wall_p99_ms": ms(wall, 99), "wall_max_ms": ms(wall, 100),
            "cpu_p50_ms": ms(cpu, 50), "cpu_p99_ms": ms(cpu, 99), "cpu_max_ms": ms(cpu, 100),
            "cpu_over_2x_median": int((cpu > 2 * med).sum()),
            "late_p99_ms": ms(np.clip(late, 0, None), 99), "late_max_ms": ms(np.clip(late, 0, None), 100)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--period-ms", type=float, default=2.0)
    ap.add_argument("--work-iters", type=int, default=3000)
    ap.add_argument("--priority", type=int, default=50)
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    args = ap.parse_args()
    sched = "normal"
    if args.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            sched = f"SCHED_FIFO {args.priority}"
        except OSError as e:
            print(f"probe_work: SCHED_FIFO {args.priority} not permitted ({e})", file=sys.stderr)
    out = run(args.seconds, args.period_ms / 1e3, args.work_iters)
    out["scheduler"] = sched
    if not args.json:
        print(f"{'':6} {'p50':>8} {'p99':>8} {'max':>8}   ({out['cycles']} cycles of the same "
              f"{args.work_iters} additions every {args.period_ms:g} ms, {sched})")
        for k in ("wall", "cpu"):
            print(f"{k:6} {out[k + '_p50_ms']:7.3f}m {out[k + '_p99_ms']:7.3f}m {out[k + '_max_ms']:7.3f}m")
        print(f"cycles whose CPU time was over twice its median: {out['cpu_over_2x_median']}; "
              f"wake-up lateness p99 {out['late_p99_ms']:.3f} ms, max {out['late_max_ms']:.3f} ms")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
