"""Timing of the PA10 CAN driver with the servo simulator, per bus and control rate: the
command-to-status round trip, the cycle jitter, frames lost and the bus load.

    python bench/bench_can.py [--seconds 20] [--buses virtual,remote,socketcan] [--rates 33,max]
                              [--long remote:33:300] [--priority 50] [--json] [--out FILE.json]

Each run drives the ``pa10_can`` driver from a SCHED_FIFO loop on absolute deadlines with a smooth
command inside the joint limits. ``virtual``: the simulator in this process; ``remote``: a
python-can-remote hub (127.0.0.1, a free port) and ``pa10-servo-sim`` each in its own process,
both SCHED_FIFO as the units of drivers/pa10_can/README.md ("As systemd units"); ``socketcan``: vcan0, skipped where
there is none. ``max`` is the highest rate the bus-load limit (70 % worst case at 1 Mbit/s)
allows. ``--long BUS:RATE:SECONDS`` runs that one combination longer (the 5-minute run).

Measured per run:
- round trip: from the first command frame of a cycle leaving the driver to the arrival (in the
  driver's receive thread) of the last of the 7 statuses answering that cycle's sync;
- jitter: the loop's wake-up lateness, and at an independent client of the bus the deviation of
  the sync frames' inter-arrival time from the period (what the servo sees);
- lost: command frames sent by the driver against those the servo received, statuses the servo
  sent against those the driver kept, and cycles whose 7 statuses were not all in before the
  next cycle;
- bus load: the driver's computed load (worst case and typical) and the exact load of the frames
  seen on the bus (CRC and stuff bits of each frame).
Next to each run ``bench/probe.py`` (SCHED_FIFO above the loop) measures the machine itself: a
round trip over 2 ms that overlaps a probe stall is counted "with a machine stall"; the largest
that overlaps none is the run's "own max".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import reportlib  # noqa: E402
from canlib import HAS_VCAN, NO_VCAN  # noqa: E402
from faultlib import free_port  # noqa: E402

from drivers.pa10_can import Pa10CanDriver, ServoSim  # noqa: E402
from drivers.pa10_can import protocol as p  # noqa: E402
from hal import ArmInfo  # noqa: E402

ROBOT = ROOT / "config" / "robots" / "pa10.yaml"
Q0 = np.array([0.1, 0.4, -0.2, 0.8, 0.0, -0.5, 0.3])
STALL_MS = 2.0


def pa10() -> ArmInfo:
    from drivers.pa10_can.servo_sim import limits_from_robot

    lo, hi, vmax = limits_from_robot(ROBOT)
    return ArmInfo("pa10", p.AXES, lo, hi, vmax)


def fifo(priority: int) -> None:
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass


class FrameTap(can.Listener):
    """Every frame the driver sent or received (id, data), for the exact bus load after the run:
    a listener on the driver's own Notifier and a wrapper of its bus's send, so no extra client
    loads the hub."""

    def __init__(self, driver):
        self.seen: list[tuple[int, bytes]] = []
        self.first_command_s = math.nan  # monotonic time the cycle's first command frame left
        driver._notifier.add_listener(self)
        send = driver._bus.send

        def tapped(msg, timeout=None):
            if msg.arbitration_id in p.CMD_IDS and math.isnan(self.first_command_s):
                self.first_command_s = time.monotonic()
            send(msg, timeout)
            self.seen.append((msg.arbitration_id, bytes(msg.data)))
        driver._bus.send = tapped

    def on_message_received(self, m: can.Message) -> None:
        self.seen.append((m.arbitration_id, bytes(m.data)))

    def bits(self) -> int:
        return sum(p.frame_bits(i, d) for i, d in self.seen)


def start_hub(priority: int) -> tuple[subprocess.Popen, str]:
    import socket

    port = free_port()
    # drivers/pa10_can/hub.py: python-can-remote's hub with the GIL handed over within 0.1 ms
    # (its threads, two per client, otherwise wait up to the default 5 ms for one another)
    proc = subprocess.Popen([sys.executable, "-m", "drivers.pa10_can.hub", "--port", str(port),
                             "--priority", str(priority)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=ROOT)
    for _ in range(300):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return proc, f"ws://127.0.0.1:{port}/"
        except OSError:
            time.sleep(0.05)
    proc.kill()
    raise RuntimeError("the can_remote hub did not start")


def measure(kind: str, rate_hz: float, seconds: float, priority: int) -> dict:
    arm = pa10()
    hub = sim_proc = sim = None
    tmp = tempfile.TemporaryDirectory()
    if kind == "remote":
        hub, url = start_hub(priority + 9 if priority else 0)  # above the loop, as the hub's unit
        bus = {"interface": "remote", "channel": url, "bitrate": 1_000_000}
        cfg = Path(tmp.name) / "daemon.yaml"
        cfg.write_text(yaml.safe_dump({"driver": {"config": {"bus": bus, "sim": {"initial_q_rad": Q0.tolist()}}}}))
        sim_proc = subprocess.Popen([sys.executable, "-m", "drivers.pa10_can.servo_sim", "--config",
                                     str(cfg), "--robot", str(ROBOT), "--priority", str(priority + 10 if priority else 0)],
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    else:
        bus = ({"interface": "virtual", "channel": f"bench-{os.getpid()}"} if kind == "virtual"
               else {"interface": "socketcan", "channel": "vcan0"})
        sim = ServoSim(bus, arm.lower_rad, arm.upper_rad, arm.vmax_rad_s, Q0)
        # started from a SCHED_FIFO thread: its receive and tick threads inherit it, as the
        # simulator's process does with --priority on the remote bus
        t = threading.Thread(target=lambda: (fifo(priority + 10 if priority else 0), sim.start()))
        t.start()
        t.join()
    driver = Pa10CanDriver(arm, {"bus": bus, "control_rate_hz": rate_hz, "rx_priority": priority,
                                 "configure_timeout_s": 10.0, "status_missing_cycles": 3})
    driver.configure()
    driver.activate()
    tap = FrameTap(driver)
    probe = subprocess.Popen([sys.executable, str(ROOT / "bench" / "probe.py"), "--seconds",
                              f"{seconds + 3:.1f}", "--priority", str(priority + 20 if priority else 0),
                              "--threshold-ms", "1"], stdout=subprocess.PIPE, text=True)
    n = int(seconds * rate_hz)
    rec = {"t0": np.full(n, np.nan), "late": np.full(n, np.nan), "rt": np.full(n, np.nan)}
    result: dict = {}

    def loop():
        fifo(priority)
        period = 1.0 / rate_hz
        phase = np.arange(7) * 0.9
        L = driver._listener
        nxt = time.monotonic() + 0.5
        try:
            for k in range(n):
                while (d := nxt - time.monotonic()) > 0:
                    time.sleep(d)
                t0 = time.monotonic()
                rec["late"][k], rec["t0"][k] = t0 - nxt, t0
                driver.read()
                tap.first_command_s = math.nan
                driver.write(0.5 * arm.vmax_rad_s * np.sin(2 * math.pi * t0 / 4.0 + phase))
                t_cmd = tap.first_command_s
                k_sync = (driver._sync - 1) & 0xFF
                nxt += period
                if L.wait(lambda latest: all(r[1].echo == k_sync for r in latest),
                          max(0.0, nxt - time.monotonic() - 2e-4)):
                    rec["rt"][k] = max(r[0] for r in L.latest) - t_cmd
        except Exception as e:  # noqa: BLE001 - recorded: the run's result says what ended it
            result["fault"] = f"{type(e).__name__}: {e}"

    sys.setswitchinterval(1e-4)  # as the daemon (realtime.switch_interval_s) and the simulator
    t = threading.Thread(target=loop, name="bench loop")
    t.start()
    t.join()
    driver.deactivate() if "fault" not in result else None
    time.sleep(0.3)  # the last frames arrive
    counters = driver.counters
    driver.shutdown()
    if sim is not None:
        sim.close()
        sim_counters = {**sim.counters, "received": dict(sim.received), "sync_jitter": sim.sync_jitter()}
    else:
        sim_proc.send_signal(signal.SIGTERM)
        out = json.loads(sim_proc.communicate(timeout=20)[0].strip().splitlines()[-1])
        sim_counters = {**out["counters"], "received": out["received"], "sync_jitter": out["sync_jitter"]}
    if hub is not None:
        hub.terminate()
        hub.wait(5)
    probe_out = json.loads(probe.communicate()[0])
    tmp.cleanup()
    return summarize(kind, rate_hz, seconds, driver, rec, counters, sim_counters, tap, probe_out, result)


def summarize(kind, rate_hz, seconds, driver, rec, counters, sim_counters, tap, probe_out, result) -> dict:
    done = ~np.isnan(rec["t0"])
    rt = rec["rt"][done]
    ok = rt[~np.isnan(rt)]
    late = rec["late"][done]
    t0 = rec["t0"][done]
    p_ev = np.array(probe_out.pop("events")).reshape(-1, 2)
    slow = np.flatnonzero(~np.isnan(rt) & (rt * 1e3 >= STALL_MS))
    with_machine = [bool(np.any((p_ev[:, 0] <= t0[i] + rt[i]) &
                                (p_ev[:, 0] + p_ev[:, 1] / 1e3 >= t0[i]))) if p_ev.size else False
                    for i in slow]
    own = [rt[i] for i, m in zip(slow, with_machine) if not m]
    wall = (t0[-1] - t0[0]) if t0.size > 1 else seconds

    def ms(a, q):
        return float(np.percentile(a, q) * 1e3) if a.size else math.nan

    return {
        "bus": kind, "rate_hz": rate_hz, "seconds": seconds, "cycles": int(done.sum()),
        "fault": result.get("fault"),
        "round_trip_ms": {"p50": ms(ok, 50), "p99": ms(ok, 99), "max": float(ok.max() * 1e3) if ok.size else math.nan,
                          "stalls_over_2ms": int(slow.size), "with_machine_stall": int(sum(with_machine)),
                          "own_max": float(max(own) * 1e3) if own else 0.0},
        "loop_lateness_ms": {"p50": ms(late, 50), "p99": ms(late, 99), "max": float(late.max() * 1e3)},
        "sync_jitter_ms": {k: sim_counters["sync_jitter"].get(f"{k}_ms", math.nan) for k in ("p50", "p99", "max")},
        "lost": {"cycles_without_all_statuses": int(np.isnan(rt).sum()),
                 "commands_sent": int(counters["commands"]),
                 "commands_received": int(sim_counters["received"]["command"]),
                 "statuses_sent": int(sim_counters["status_sent"]),
                 "statuses_received": int(counters["status"] + counters["stale"]),
                 "rejected_by_driver": {k: v for k, v in counters.items() if k not in
                                        ("status", "frames", "commands", "cycles", "idle_syncs", "send_errors") and v},
                 "send_errors": int(counters["send_errors"])},
        "bus_load": {"worst": driver.load.worst, "typical": driver.load.typical,
                     "measured": tap.bits() / wall / driver.load.bitrate,
                     "frames_per_s": len(tap.seen) / wall, "limit": driver.load.limit},
        "probe": {"p99_ms": probe_out["lateness_p99_ms"], "max_ms": probe_out["lateness_max_ms"],
                  "stalls_over_2ms": int((p_ev[:, 1] >= STALL_MS).sum()) if p_ev.size else 0},
    }


def table(runs: list[dict]) -> str:
    head = ("| bus | rate | cycles | round trip p50 / p99 / max | own max | loop late p99 / max | "
            "sync jitter p99 / max | lost (cmd, status, cycles) | load worst / measured | probe p99 / max |")
    rows = [head, "|" + "---|" * 11]
    for r in runs:
        if r.get("skipped"):
            rows.append(f"| {r['bus']} | {r['rate_hz']:g} Hz | skipped: {r['skipped']} |" + " |" * 8)
            continue
        rt, lt, sj, lo, bl, pr = (r[k] for k in ("round_trip_ms", "loop_lateness_ms", "sync_jitter_ms",
                                                  "lost", "bus_load", "probe"))
        lost = (lo["commands_sent"] - lo["commands_received"], lo["statuses_sent"] - lo["statuses_received"],
                lo["cycles_without_all_statuses"])
        rows.append(f"| {r['bus']} | {r['rate_hz']:g} Hz | {r['cycles']:,} | "
                    f"{rt['p50']:.2f} / {rt['p99']:.2f} / {rt['max']:.2f} ms | {rt['own_max']:.2f} ms | "
                    f"{lt['p99']:.2f} / {lt['max']:.2f} ms | {sj['p99']:.2f} / {sj['max']:.2f} ms | "
                    f"{lost[0]}, {lost[1]}, {lost[2]} | {100 * bl['worst']:.1f} / {100 * bl['measured']:.1f} % | "
                    f"{pr['p99_ms']:.2f} / {pr['max_ms']:.1f} ms |")
    faults = [f"{r['bus']} {r['rate_hz']:g} Hz ended by a fault: {r['fault']}" for r in runs if r.get("fault")]
    return "\n".join(rows + faults)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--buses", default="virtual,remote,socketcan")
    ap.add_argument("--rates", default="33,max")
    ap.add_argument("--long", action="append", default=[], metavar="BUS:RATE:SECONDS")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO of the loop (0: normal)")
    ap.add_argument("--json", action="store_true", help="print the JSON report only")
    ap.add_argument("--out", type=Path, help="also write the JSON report (with the common "
                    "header of bench/reportlib.py) here")
    args = ap.parse_args()
    run = reportlib.start()
    max_rate = math.floor(p.bus_load(1.0).max_rate_hz)
    rates = [max_rate if r == "max" else float(r) for r in args.rates.split(",")]
    longs = {(b, float(r)): float(s) for b, r, s in (x.split(":") for x in args.long)}
    runs = []
    for kind in args.buses.split(","):
        for rate in rates:
            if kind == "socketcan" and not HAS_VCAN:
                runs.append({"bus": kind, "rate_hz": rate, "skipped": NO_VCAN.split(":")[0]})
                continue
            seconds = longs.get((kind, rate), args.seconds)
            print(f"bench_can: {kind} at {rate:g} Hz for {seconds:g} s", file=sys.stderr, flush=True)
            runs.append(measure(kind, rate, seconds, args.priority))
    report = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                          "cpus": os.cpu_count(), "python_can": can.__version__},
              "max_rate_hz": max_rate, "runs": runs}
    report = run.finish(report, probe=reportlib.worst_probe([r.get("probe") for r in runs]))
    reportlib.write(report, args.out)
    if not args.json:
        print(table(runs))
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
