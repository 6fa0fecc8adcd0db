"""The floor of a round trip on python-can's ``virtual`` bus in one interpreter: the driver's
cycle shape (7 command frames and a sync out, 7 status frames back, each through a
``can.Notifier`` thread) with no decoding, no driver and no simulator work.

    python bench/bench_can_floor.py [--cycles 300] [--period-ms 10] [--priority 0] [--json]
    python bench/bench_can_floor.py --breakdown     # the real driver and simulator, per step

It is what bench_can.py's virtual round trip cannot go below on this interpreter: every frame
wakes a thread that must take the GIL (switch interval 0.1 ms, as the daemon sets it).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time

import can
import numpy as np
import reportlib


def run(cycles: int, period_s: float) -> np.ndarray:
    a = can.Bus(interface="virtual", channel="floor", receive_own_messages=False)
    b = can.Bus(interface="virtual", channel="floor", receive_own_messages=False)
    got = threading.Event()
    count = [0]

    class Servo(can.Listener):  # answers each sync with 7 statuses, as the simulator does
        def on_message_received(self, m):
            if m.arbitration_id == 0x80:
                for i in range(7):
                    b.send(can.Message(arbitration_id=0x181 + i, data=bytes(8), is_extended_id=False))

    class Driver(can.Listener):
        def on_message_received(self, m):
            count[0] += 1
            if count[0] == 7:
                got.set()

    notifiers = [can.Notifier(b, [Servo()], timeout=0.5), can.Notifier(a, [Driver()], timeout=0.5)]
    rt = np.empty(cycles)
    try:
        for k in range(cycles):
            count[0] = 0
            got.clear()
            t0 = time.perf_counter()
            for i in range(7):
                a.send(can.Message(arbitration_id=0x101 + i, data=bytes(8), is_extended_id=False))
            a.send(can.Message(arbitration_id=0x80, data=bytes(3), is_extended_id=False))
            got.wait(1.0)
            rt[k] = time.perf_counter() - t0
            time.sleep(period_s)
    finally:
        for n in notifiers:
            n.stop()
        a.shutdown()
        b.shutdown()
    return rt


def breakdown(cycles: int, period_s: float) -> dict:
    """Where a cycle of the real driver and simulator goes on the virtual bus: times (ms) from
    the cycle's start to the end of read(), of write(), the sync at the simulator, its statuses
    built and sent, and the last status in the driver."""
    import math
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    sys.path[:0] = [str(root), str(root / "bench")]
    import bench_can as B
    from drivers.pa10_can import Pa10CanDriver, ServoSim

    arm = B.pa10()
    bus = {"interface": "virtual", "channel": f"breakdown-{os.getpid()}"}
    sim = ServoSim(bus, arm.lower_rad, arm.upper_rad, arm.vmax_rad_s, B.Q0).start()
    marks: dict[str, float] = {}
    on_sync, send = sim._on_sync, sim._send

    def timed_sync(k, period):
        marks["sync at the simulator"] = time.monotonic()
        out = on_sync(k, period)
        marks["statuses built"] = time.monotonic()
        return out

    def timed_send(msgs):
        send(msgs)
        if msgs:
            marks["statuses sent"] = time.monotonic()

    sim._on_sync, sim._send = timed_sync, timed_send
    drv = Pa10CanDriver(arm, {"bus": bus, "control_rate_hz": 1.0 / period_s})
    rows = []
    try:
        drv.configure()
        drv.activate()
        L = drv._listener
        phase = np.arange(7) * 0.9
        for _ in range(cycles):
            t0 = time.monotonic()
            drv.read()
            t1 = time.monotonic()
            drv.write(0.5 * arm.vmax_rad_s * np.sin(2 * math.pi * t0 / 4.0 + phase))
            t2 = time.monotonic()
            k = (drv._sync - 1) & 0xFF
            L.wait(lambda latest: all(r[1].echo == k for r in latest), 0.02)
            rows.append([t1, t2, marks["sync at the simulator"], marks["statuses built"],
                         marks["statuses sent"], max(r[0] for r in L.latest)] - np.float64(t0))
            time.sleep(period_s)
        drv.deactivate()
    finally:
        drv.shutdown()
        sim.close()
    a = np.array(rows[20:]) * 1e3
    names = ["read() done", "write() done", "sync at the simulator", "statuses built",
             "statuses sent", "last status in the driver"]
    return {n: {"p50_ms": float(np.percentile(c, 50)), "p99_ms": float(np.percentile(c, 99))}
            for n, c in zip(names, a.T)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=300)
    ap.add_argument("--period-ms", type=float, default=10.0)
    ap.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority (0: none)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--breakdown", action="store_true", help="time the real driver and simulator's steps")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    run_ = reportlib.start(argv=None if argv is None else ["bench/bench_can_floor.py", *argv])
    sys.setswitchinterval(1e-4)
    if args.priority > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
    if args.breakdown:
        rep = run_.finish({"breakdown": breakdown(args.cycles, max(args.period_ms, 10.0) / 1e3)})
        reportlib.write(rep, args.report)
        if args.json:
            print(reportlib.dumps(rep))
        print("| from the cycle's start | p50 | p99 |\n|---|---|---|")
        for n, v in rep["breakdown"].items():
            print(f"| {n} | {v['p50_ms']:.2f} ms | {v['p99_ms']:.2f} ms |")
        return 0
    ms = run(args.cycles, args.period_ms / 1e3) * 1e3
    rep = {"cycles": args.cycles, "priority": args.priority, "p50_ms": float(np.percentile(ms, 50)),
           "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
           "python": sys.version.split()[0], "python_can": can.__version__}
    rep = run_.finish(rep)
    reportlib.write(rep, args.report)
    if args.json:
        print(reportlib.dumps(rep))
    print("| virtual bus floor | cycles | p50 | p99 | max |\n|---|---|---|---|---|")
    print(f"| priority {args.priority} | {args.cycles} | {rep['p50_ms']:.2f} ms | {rep['p99_ms']:.2f} ms "
          f"| {rep['max_ms']:.2f} ms |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
