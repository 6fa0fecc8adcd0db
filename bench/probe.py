"""Machine probe: how late does a thread that does nothing wake up on this machine?

A separate process (its own interpreter and GIL) sleeps to absolute 1 ms deadlines on the
monotonic clock, SCHED_FIFO above the daemon's threads where permitted, and records every
wake-up later than a threshold with its deadline. Run next to the daemon, its stalls are the
machine's (the hypervisor taking the virtual CPU away, the kernel), not the daemon's: a daemon
stall that coincides with a probe stall was not caused by the daemon's own code.

    python bench/probe.py --seconds S [--period-ms 1] [--priority 60] [--threshold-ms 1] [--cpu N]
                          [--report FILE.json]

A probe sees the stalls of the virtual CPU it runs on: the hypervisor can take one vCPU away
while a thread runs on it and leave the other running, and then a probe on the other sees
nothing. ``--cpu N`` pins the probe to CPU N; bench_loop runs one per CPU.

Prints one JSON object: cycles, lateness p50/p99/max (ms), and the stall events
[[deadline_monotonic_s, lateness_ms], ...].
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import sys
import time

import numpy as np


def probe(seconds: float, period_s: float, threshold_s: float) -> dict:
    period_ns = int(round(period_s * 1e9))
    n = int(seconds / period_s)
    late = np.zeros(n)
    events: list[list[float]] = []
    nxt = time.monotonic_ns() + period_ns
    for i in range(n):
        delay = nxt - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        woke = time.monotonic_ns()
        lt = (woke - nxt) / 1e9
        late[i] = lt
        if lt >= threshold_s:
            events.append([nxt / 1e9, lt * 1e3])
        nxt += period_ns
        if woke > nxt:  # a stall longer than a period: resume from now, do not burst
            nxt += ((woke - nxt) // period_ns + 1) * period_ns
    late = np.clip(late, 0.0, None)
    return {"cycles": n, "period_ms": period_s * 1e3,
            "lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
            "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "lateness_max_ms": float(late.max() * 1e3),
            "events": events}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--period-ms", type=float, default=1.0)
    ap.add_argument("--priority", type=int, default=60, help="SCHED_FIFO priority (0: normal)")
    ap.add_argument("--threshold-ms", type=float, default=1.0)
    ap.add_argument("--cpu", type=int, default=None, help="pin the probe to this CPU")
    ap.add_argument("--report", metavar="FILE.json", default=None,
                    help="also write the output, with the common header of bench/reportlib.py, "
                         "to this file (the probe alone: the machine's own stalls)")
    args = ap.parse_args()
    t0, load0 = time.time(), os.getloadavg()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    sched = "normal"
    if args.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            sched = f"SCHED_FIFO {args.priority}"
        except OSError as e:
            print(f"probe: SCHED_FIFO {args.priority} not permitted ({e}): normal scheduler",
                  file=sys.stderr)
    try:
        ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK 1 us, as the daemon's loops
    except (OSError, AttributeError):
        pass
    out = probe(args.seconds, args.period_ms / 1e3, args.threshold_ms / 1e3)
    out["scheduler"] = sched
    out["cpu"] = args.cpu
    if args.report:  # imported here: the probe's own start stays light
        import reportlib
        run = reportlib.start()
        run.t0, run.load_before = t0, list(load0)
        reportlib.write(run.finish(out, probe=out), args.report)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
