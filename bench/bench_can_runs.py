"""Daemon runs of config/pa10_can_sim.yaml over the python-can-remote hub, many in a row, each
with an independent listener on the hub: how many end early, and when one does, whose silence
ended it.

    python bench/bench_can_runs.py [--runs 20] [--duration 22] [--hub-priority N]
                                   [--servo-priority N] [--no-listener] [--keep DIR]
                                   [--out FILE.json]
    python bench/bench_can_runs.py listen URL FILE   (the listener; run by a run)
    python bench/bench_can_runs.py legs DIR ...     (the legs of runs kept by --keep DIR)

A run starts, in the order of the config's header (drivers/pa10_can/README.md, "Start it by
hand, in this order"): the hub (``python -m drivers.pa10_can.hub --config FILE``, on a free
port, at its own SCHED_FIFO 59; ``--hub-priority N`` passes ``--priority N``), ``pa10-servo-sim
--config FILE --record FILE`` (``--servo-priority N`` adds ``--priority N``; left out, the
simulator's own default), the listener (a python-can client of its own in its own process, at
the normal scheduler, as ``python -m can.logger`` would be), then ``amsipd run --config FILE
--duration S``. Two probes (bench/probe.py's measure, one pinned to each CPU, SCHED_FIFO 90)
record the machine's own stalls meanwhile.

Every frame is time-stamped where it is seen: the hub stamps each frame when its virtual bus
takes it from the sending client (python-can's virtual bus, carried to the listener by the
remote protocol); the listener stamps its own arrival; the simulator's record stamps each sync's
arrival at the servo; the daemon's fault line gives the driver's detection time. All on this
machine's monotonic clock (the hub's wall-clock stamps converted by the listener's offset).

Per run the report has the exit code, the duration (READY to exit and start to exit), the fault
line, the load average, the CPU time the hypervisor stole meanwhile (``steal_s``), other
processes' SCHED_FIFO threads at 45 and above and their CPU time (``other_fifo``), the daemon's
own "stopped:" figures (control lateness, overruns), and per stream the gaps over 20 ms (start,
length) and, for an early end, the gaps of the last 0.3 s before the detection:
``sync_at_hub`` (the driver's syncs as the hub took them), ``sync_at_servo`` (as the servo got
them), ``status_at_hub`` (the servo's first status answering each sync, as the hub took it),
``at_listener`` (any frame reaching the listener), ``probe`` (machine stalls over 5 ms). A
silence in ``sync_at_hub`` is the driver's or the hub's receive side; in ``sync_at_servo``
only, the hub's forwarding or the servo's process; in ``status_at_hub`` only, the servo's.
``legs_ms``: per sync, hub to servo, servo to hub and the round trip at the hub (p50 / p99 /
max). ``probe_slow``: the moments the probes' fixed work ran over 10 times slower than their
fastest (the CPU itself slow while the probes still wake on time), joined into slow-downs
[start, length ms, moments, slowest work ms]. The summary's ``early_with`` says per early end
whether a probe stall, a probe slow-down or steal came with it; ``slowdowns_utc`` lists the
slow-downs over 10 ms by wall-clock time. Each run's ``pids`` and ``threads`` (tid, name,
SCHED_FIFO priority) find its threads in a kernel trace (``bench/stallwatch.py trace``).

What ended runs early on this VM (2026-12-25, bench/stallwatch.py's traces and canaries): a
slow-down of the whole VM for 50-120 ms every 120.05 s (its phase drifting 45 ms a period, so
at a fixed wall-clock time that moves by a second an hour), in which every task, the SCHED_FIFO
90 probes too, runs 15-100 times slower (the probes' 20 us wake-ups take 0.3-2.3 ms) while
nothing else in the guest takes the CPUs: no other task, no interrupt storm, no I/O, reclaim,
compaction, DAMON action or page-cache fill, and no steal time accounted. The probes' 1 ms
lateness hardly moves (5-7 ms); the CAN path, needing about 6.5 ms of CPU per 10 ms cycle
across the daemon, the hub and the servo, falls 3 and more cycles behind, and the servo's
watchdog or the daemon's stale-state check stops the arm, as on a real arm.

``--root DIR`` runs another tree's code on this tree's config (e.g. ``git archive COMMIT | tar
-x -C DIR``, with the commit in ``DIR/COMMIT``) and ``--hub can_remote`` starts the hub as before
the launcher, for a comparison on the same machine. The report's ``commit`` is the tree's as the
runs start.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402  the common header
from faultlib import DETECTED, children_of, free_port, notify_socket, stamp, wait_ready  # noqa: E402
from faults_can import _config, _end, _fifo, _wait_line, _wait_port  # noqa: E402  the same steps

SYNC_ID, STATUS_IDS = 0x080, range(0x181, 0x188)
GAP_S = 0.020  # a gap in a 100 Hz stream worth listing (two cycles)
PROBE_PRIORITY = 90
PROBE_STALL_MS = 5.0
PROBE_WORK = 2000  # sum(range(N)): about 15 us of CPU that keeps the GIL
PROBE_SLOW_FACTOR = 10.0  # the probe's work this many times slower than its fastest: a slow CPU
SLOW_JOIN_S = 0.05  # slow probe moments closer than this are one slow-down


def _steal_s() -> float | None:
    """CPU time the hypervisor took from this VM's CPUs (``steal`` in /proc/stat), s."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


class OtherFifo(threading.Thread):
    """Every 0.5 s, the SCHED_FIFO threads at priority >= 45 outside this run's processes (other
    sessions' daemons run theirs at 47-50, the daemon's own level) and the CPU they used: a
    stall of the daemon's control thread that no probe saw can be theirs."""

    def __init__(self, ours: set[int]):
        super().__init__(daemon=True)
        self.ours, self.done, self.ticks = ours, threading.Event(), {}

    def run(self) -> None:
        while not self.done.wait(0.5):
            for proc in Path("/proc").glob("[0-9]*"):
                if int(proc.name) in self.ours:
                    continue
                try:
                    for task in (proc / "task").iterdir():
                        f = (task / "stat").read_text().rsplit(")", 1)[1].split()
                        if f[38] == "1" and 45 <= int(f[37]) < PROBE_PRIORITY:
                            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ")[:100]
                            key = (proc.name, task.name, int(f[37]), cmd.decode(errors="replace"))
                            self.ticks.setdefault(key, []).append(int(f[11]) + int(f[12]))
                except (OSError, IndexError, ValueError):
                    continue

    def report(self) -> list:
        """[priority, CPU s used during the run, command] of each that used over 20 ms."""
        hz = os.sysconf("SC_CLK_TCK")
        used = [(k[2], (v[-1] - v[0]) / hz, k[3]) for k, v in self.ticks.items()]
        return [[p, round(u, 2), c] for p, u, c in sorted(used, key=lambda x: -x[1]) if u > 0.02][:10]


def _ours(pids) -> set[int]:
    """The run's processes and their descendants."""
    out, todo = set(), list(pids)
    while todo:
        pid = todo.pop()
        out.add(pid)
        todo += [c for c in children_of(pid) if c not in out]
    return out


def _threads(pids) -> dict[str, list]:
    """Per process of the run: [tid, comm, SCHED_FIFO priority or 0] of each thread (to find them
    in a scheduler trace, e.g. bench/stallwatch.py's)."""
    out = {}
    for pid in sorted(pids):
        rows = []
        for task in sorted(Path(f"/proc/{pid}/task").glob("*")):
            try:
                head, _, rest = (task / "stat").read_text().rpartition(")")
                f = rest.split()
                rows.append([int(task.name), head.partition("(")[2], int(f[37]) if f[38] == "1" else 0])
            except (OSError, IndexError, ValueError):
                continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")[:120].decode(errors="replace")
        except OSError:
            cmd = ""
        out[str(pid)] = {"cmd": cmd, "threads": rows}
    return out


def _gaps(t: list[float], lo: float = -1e18, hi: float = 1e18) -> list[list[float]]:
    """[start s, length ms] of every interval over GAP_S between successive times in [lo, hi]."""
    t = sorted(x for x in t if lo <= x <= hi)
    return [[round(a, 4), round((b - a) * 1e3, 1)] for a, b in zip(t, t[1:]) if b - a > GAP_S]


def _slowdowns(slow: list) -> list[list[float]]:
    """The probes' slow moments (:func:`probe`) joined into slow-downs: [start monotonic s,
    length ms, slow moments, the slowest work in ms], those closer than SLOW_JOIN_S as one."""
    out: list[list[float]] = []
    for t, ms in sorted(slow):
        if out and t - (out[-1][0] + out[-1][1] / 1e3) <= SLOW_JOIN_S:
            out[-1][1] = round((t - out[-1][0]) * 1e3, 1)
            out[-1][2] += 1
            out[-1][3] = max(out[-1][3], ms)
        else:
            out.append([t, 0.0, 1, ms])
    return out


def _streams(tmp: Path) -> dict[str, list[float]]:
    """Monotonic times of each stream (module docstring)."""
    out: dict[str, list[float]] = {"sync_at_hub": [], "status_at_hub": [], "at_listener": [],
                                   "sync_at_servo": [], "probe": [], "probe_slow": []}
    lf = tmp / "listener.csv"
    if lf.exists():
        lines = lf.read_text().splitlines()
        offset = float(lines[0].split("=")[1]) if lines and lines[0].startswith("#") else 0.0
        answered: set[tuple[int, int]] = set()  # (sync epoch, echo) with a status already
        epoch, last_k = 0, None
        for line in lines[1:]:
            hub_t, rx_t, i, data = line.split(",")
            i, hub_m = int(i, 16), float(hub_t) - offset
            out["at_listener"].append(float(rx_t))
            if i == SYNC_ID:
                k = int(data[:2], 16)
                if last_k is not None and k < last_k:
                    epoch += 1
                last_k = k
                out["sync_at_hub"].append(hub_m)
            elif i in STATUS_IDS and len(data) == 16:
                key = (epoch, int(data[14:16], 16))
                if key not in answered:
                    answered.add(key)
                    out["status_at_hub"].append(hub_m)
    rec = tmp / "servo_record.csv"
    if rec.exists():
        out["sync_at_servo"] = [float(x.split(",", 1)[0]) for x in rec.read_text().splitlines() if x]
    for f in tmp.glob("probe*.json"):
        try:
            ev = json.loads(f.read_text())["events"]
        except (ValueError, KeyError):
            continue
        out["probe"] += [[round(t, 4), round(ms, 1)] for t, ms in ev if ms >= PROBE_STALL_MS]
        try:
            out["probe_slow"] += json.loads(f.read_text()).get("slow", [])
        except ValueError:
            pass
    return out


def _legs(tmp: Path) -> dict:
    """Per sync of the driver (as the hub took it): to the servo (its record's arrival), the servo
    to the hub (its first status answering that sync) and the hub's round trip (the last of the 7
    statuses), each p50 / p99 / max in ms; syncs matched by counter within 1 s."""
    import numpy as np

    lf, rec = tmp / "listener.csv", tmp / "servo_record.csv"
    if not (lf.exists() and rec.exists()):
        return {}
    lines = lf.read_text().splitlines()
    offset = float(lines[0].split("=")[1]) if lines and lines[0].startswith("#") else 0.0
    syncs, status = [], {}
    for line in lines[1:]:
        hub_t, _, i, data = line.split(",")
        i, t = int(i, 16), float(hub_t) - offset
        if i == SYNC_ID and data:
            syncs.append((t, int(data[:2], 16)))
        elif i in STATUS_IDS and len(data) == 16:
            status.setdefault(int(data[14:16], 16), []).append(t)
    arrivals: dict[int, list[float]] = {}
    for x in rec.read_text().splitlines():
        if x:
            t, k = x.split(",")[:2]
            arrivals.setdefault(int(k), []).append(float(t))
    legs: dict[str, list[float]] = {"hub_to_servo": [], "servo_to_hub": [], "round_trip_at_hub": []}
    for t, k in syncs:
        s = [a for a in arrivals.get(k, ()) if 0 <= a - t < 1.0]
        st = [a for a in status.get(k, ()) if 0 <= a - t < 1.0]
        if s:
            legs["hub_to_servo"].append(s[0] - t)
            if st:
                legs["servo_to_hub"].append(min(st) - s[0])
        if st:
            legs["round_trip_at_hub"].append(max(st) - t)
    return {k: {"n": len(v), "p50": round(float(np.percentile(v, 50)) * 1e3, 2),
                "p99": round(float(np.percentile(v, 99)) * 1e3, 2), "max": round(max(v) * 1e3, 2)}
            for k, v in legs.items() if v}


def run_once(i: int, args) -> dict:
    with tempfile.TemporaryDirectory(prefix="amsipd-can-run-") as tmp_name:
        tmp = Path(tmp_name)
        port = free_port()
        url = f"ws://127.0.0.1:{port}/"
        root = args.root
        cfg = _config(tmp, port)  # this tree's config/pa10_can_sim.yaml on the run's ports
        procs: dict[str, subprocess.Popen] = {}
        env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(root))
        t_start = time.monotonic()
        load0, steal0 = os.getloadavg(), _steal_s()
        res: dict = {"run": i}
        try:
            hub = ([sys.executable, "-m", "drivers.pa10_can.hub", "--config", str(cfg)] if
                   args.hub == "launcher" else
                   [sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0",
                    "-H", "127.0.0.1", "-p", str(port)])
            if args.hub == "launcher" and args.hub_priority is not None:
                hub += ["--priority", str(args.hub_priority)]
            with open(tmp / "hub.txt", "w") as f:
                procs["hub"] = subprocess.Popen(
                    hub, stdout=f, stderr=subprocess.STDOUT, cwd=root, env=env,
                    preexec_fn=_fifo(args.hub_priority or 0) if args.hub == "can_remote" else None)
            if not _wait_port(port, procs["hub"], 20):
                return {**res, "error": "the hub did not start"}
            servo = [sys.executable, "-m", "drivers.pa10_can.servo_sim", "--config", str(cfg),
                     "--robot", str(root / "config" / "robots" / "pa10.yaml"), "--record",
                     str(tmp / "servo_record.csv")]
            if args.servo_priority is not None:
                servo += ["--priority", str(args.servo_priority)]
            with open(tmp / "servo_out.txt", "w") as out, open(tmp / "servo_err.txt", "w") as err:
                procs["servo"] = subprocess.Popen(servo, stdout=out, stderr=err, cwd=root, env=env)
            if not _wait_line(procs["servo"], tmp / "servo_err.txt", "axes on", 30):
                return {**res, "error": "pa10-servo-sim did not start",
                        "stderr": (tmp / "servo_err.txt").read_text()[-2000:]}
            if args.listener:
                with open(tmp / "listener_out.txt", "w") as out:
                    procs["listener"] = subprocess.Popen(
                        [sys.executable, str(Path(__file__).resolve()), "listen", url,
                         str(tmp / "listener.csv")], stdout=out, stderr=subprocess.STDOUT, env=env)
                if not _wait_line(procs["listener"], tmp / "listener_out.txt", "connected", 30):
                    return {**res, "error": "the listener did not connect"}
            for cpu in range(min(2, os.cpu_count() or 1)):
                procs[f"probe{cpu}"] = subprocess.Popen(
                    [sys.executable, str(Path(__file__).resolve()), "probe", str(cpu),
                     str(tmp / f"probe{cpu}.json")], stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL, preexec_fn=_fifo(PROBE_PRIORITY))
            sock = notify_socket(tmp / "notify")
            denv = dict(env, NOTIFY_SOCKET=str(tmp / "notify"))
            with open(tmp / "daemon.txt", "w") as err:
                procs["daemon"] = daemon = subprocess.Popen(
                    [sys.executable, "-m", "amsipd.cli", "run", "--config", str(cfg), "--duration",
                     str(args.duration), *(x for kv in args.daemon_set for x in ("--set", kv))],
                    env=denv, stdout=subprocess.DEVNULL, stderr=err, cwd=root,
                    start_new_session=True)
            t_ready = wait_ready(sock, daemon, 150)
            sock.close()
            res["pids"] = {name: pr.pid for name, pr in procs.items()}
            res["pids"]["daemon_children"] = sorted(_ours([daemon.pid]) - {daemon.pid})
            res["threads"] = _threads(_ours([pr.pid for pr in procs.values()]))
            res["ready_wall"] = round(time.time() - (time.monotonic() - t_ready), 3) if t_ready else None
            others = OtherFifo(_ours([os.getpid(), *(pr.pid for pr in procs.values())]))
            others.start()
            try:
                rc = daemon.wait(args.duration + 30)
            except subprocess.TimeoutExpired:
                os.killpg(daemon.pid, signal.SIGKILL)
                rc = f"hung ({daemon.wait(5)})"
            t_exit = time.monotonic()
            others.done.set()
            others.join(5)
            text = (tmp / "daemon.txt").read_text()
            t_detect = stamp(DETECTED, text)
            fault = next((x for x in text.splitlines() if "(detected at monotonic" in x), "")
            for name in ("listener", "servo", "hub"):
                _end(procs.get(name))
            for name in ("probe0", "probe1"):
                _end(procs.get(name))
            servo_summary = {}
            lines = [x for x in (tmp / "servo_out.txt").read_text().splitlines() if x.startswith("{")]
            if lines:
                servo_summary = json.loads(lines[-1])
            st = _streams(tmp)
            early = rc != 0
            res.update({
                "exit_code": rc, "ready_to_exit_s": None if t_ready is None else round(t_exit - t_ready, 3),
                "start_to_exit_s": round(t_exit - t_start, 3),
                "detected_after_ready_s": None if t_detect is None or t_ready is None
                else round(t_detect - t_ready, 3),
                "fault_line": fault[:600], "loadavg_start": load0, "loadavg_end": os.getloadavg(),
                "steal_s": None if steal0 is None else round(_steal_s() - steal0, 2),
                "other_fifo": others.report(),
                "daemon_stopped": next((x.split("stopped: ", 1)[1] for x in text.splitlines()
                                        if "INFO amsipd: stopped: " in x), None),
                "servo_trips": [tr[2] for tr in servo_summary.get("trips", [])][:3],
                "servo_sync_jitter": servo_summary.get("sync_jitter"),
                "counts": {k: len(v) for k, v in st.items()},
                "legs_ms": _legs(tmp),
                "gaps": {k: (v if k == "probe" else _slowdowns(v) if k == "probe_slow"
                             else _gaps(v))[:40] for k, v in st.items()},
                "wall_minus_monotonic": round(time.time() - time.monotonic(), 3),
            })
            if early and t_detect is not None:
                res["before_detection"] = {
                    k: ([e for e in v if t_detect - 0.3 <= e[0] <= t_detect] if k == "probe"
                        else [e for e in _slowdowns(v) if e[0] <= t_detect and
                              e[0] + e[1] / 1e3 >= t_detect - 0.3] if k == "probe_slow"
                        else _gaps(v, t_detect - 0.3, t_detect) + [["last", round((t_detect - max(
                            [x for x in v if x <= t_detect], default=t_detect)) * 1e3, 1)]])
                    for k, v in st.items()}
            if early and (text.strip()):
                res["stderr_tail"] = text[-2500:]
            return res
        finally:
            if args.keep:
                import shutil

                shutil.copytree(tmp, Path(args.keep) / f"run-{i:02d}", dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("notify"))
            for name, proc in procs.items():  # what an error left running
                if name == "daemon" and proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGKILL)
                _end(proc, 1.0)


def listen(url: str, path: str) -> int:
    """An independent client of the hub: every frame's hub stamp and arrival, written at SIGTERM."""
    import can

    bus = can.Bus(interface="remote", channel=url)
    rows: list[tuple[float, float, int, bytes]] = []
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    offset = time.time() - time.monotonic()
    print("connected", flush=True)
    while not done.is_set():
        m = bus.recv(0.1)
        if m is not None:
            rows.append((m.timestamp, time.monotonic(), m.arbitration_id, bytes(m.data)))
    with open(path, "w") as f:
        f.write(f"# wall_minus_monotonic={offset:.6f}\n")
        for hub_t, rx_t, i, d in rows:
            f.write(f"{hub_t:.6f},{rx_t:.6f},{i:03X},{d.hex()}\n")
    try:
        bus.shutdown()
    except Exception:  # noqa: BLE001 - the hub may be gone first
        pass
    return 0


def probe(cpu: int, path: str) -> int:
    """bench/probe.py's measure until SIGTERM: wake-ups on 1 ms deadlines pinned to ``cpu``
    (SCHED_FIFO from the parent), every one later than PROBE_STALL_MS written at the end. Each
    wake-up also times a fixed piece of work (:data:`PROBE_WORK`, a C loop that keeps the GIL,
    about 15 us): one that took over PROBE_SLOW_FACTOR times the fastest so far (and over
    0.1 ms) is a moment the CPU itself ran slowly, which the lateness alone does not show when
    the probe still wakes on time: such a slow-down takes a process needing milliseconds of CPU
    a cycle tens of ms behind while this probe stays within its 1 ms. Written as ``slow``:
    [monotonic s, the work's duration in ms]."""
    os.sched_setaffinity(0, {cpu})
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    events, slow, nxt, fastest = [], [], time.monotonic() + 1e-3, float("inf")
    while not done.is_set():
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        t0 = time.perf_counter()
        sum(range(PROBE_WORK))
        work = time.perf_counter() - t0
        fastest = min(fastest, work)
        if work > max(PROBE_SLOW_FACTOR * fastest, 1e-4):
            slow.append([round(time.monotonic(), 4), round(work * 1e3, 3)])
        late = time.monotonic() - nxt
        if late * 1e3 >= PROBE_STALL_MS:
            events.append([nxt, late * 1e3])
        nxt += 1e-3
        if time.monotonic() > nxt:
            nxt = time.monotonic() + 1e-3
    Path(path).write_text(json.dumps({"cpu": cpu, "events": events, "slow": slow,
                                      "fastest_work_ms": round(fastest * 1e3, 4)}))
    return 0


def _early_with(runs: list) -> dict:
    """Per early end (run number): what the machine did in the 0.3 s before the detection: the
    probes late (``probe_stall``), the probes' CPU slowed (``probe_slow``), and the CPU time
    the hypervisor stole during the run (``steal_s``)."""
    out = {}
    for r in runs:
        if r.get("exit_code") == 0 or "before_detection" not in r:
            continue
        b = r["before_detection"]
        out[str(r["run"])] = {"probe_stall": bool(b.get("probe")), "probe_slow": bool(b.get("probe_slow")),
                              "steal_s": r.get("steal_s")}
    return out


def _slowdowns_utc(runs: list) -> list:
    """Every slow-down the probes saw over 10 ms long, as [UTC time, length ms, slowest work
    ms]: their times show whether they come at a fixed period (the host's) or at random."""
    out = []
    for r in runs:
        off = r.get("wall_minus_monotonic")
        for t, ms, _, worst in r.get("gaps", {}).get("probe_slow", []):
            if off is not None and ms >= 10:
                w = t + off
                out.append([time.strftime("%H:%M:%S", time.gmtime(w)) + f"{w % 1:.3f}"[1:], ms, worst])
    return out


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "listen":
        return listen(sys.argv[2], sys.argv[3])
    if len(sys.argv) > 1 and sys.argv[1] == "probe":
        return probe(int(sys.argv[2]), sys.argv[3])
    if len(sys.argv) > 1 and sys.argv[1] == "legs":  # the legs of kept runs (--keep DIR/run-NN)
        print(json.dumps({d: _legs(Path(d)) for d in sys.argv[2:]}, indent=1))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=22.0, help="amsipd run --duration (s)")
    ap.add_argument("--root", type=Path, default=ROOT, help="the tree whose code runs (its "
                    "drivers, amsipd, robot file; the config is this tree's; default this one): "
                    "e.g. an unfixed commit's `git archive` for a comparison")
    ap.add_argument("--hub", choices=("launcher", "can_remote"), default="launcher",
                    help="launcher: python -m drivers.pa10_can.hub --config FILE (the config's "
                         "header); can_remote: python -m can_remote ... as before it")
    ap.add_argument("--hub-priority", type=int, default=None,
                    help="SCHED_FIFO of the hub (launcher: its --priority; can_remote: set "
                         "before exec; default: the launcher's own, none for can_remote)")
    ap.add_argument("--servo-priority", type=int, default=None,
                    help="pa10-servo-sim --priority N (default: the simulator's own default)")
    ap.add_argument("--daemon-set", action="append", default=[], metavar="DOTTED.KEY=VALUE",
                    help="amsipd run --set DOTTED.KEY=VALUE (repeatable), e.g. realtime.mlockall=true")
    ap.add_argument("--no-listener", dest="listener", action="store_false")
    ap.add_argument("--keep", type=Path, help="copy each run's files (logs, record, listener) here")
    ap.add_argument("--out", type=Path, help="write the JSON report here")
    args = ap.parse_args()
    runs = []
    t0, commit = time.time(), _commit(args.root)  # the tree as the runs start
    for i in range(args.runs):
        r = run_once(i, args)
        runs.append(r)
        print(f"bench_can_runs: run {i}: exit {r.get('exit_code', r.get('error'))}, "
              f"{r.get('ready_to_exit_s')} s after READY, load {os.getloadavg()[0]:.2f}"
              + (f": {r['fault_line'][:200]}" if r.get("exit_code") else ""), file=sys.stderr, flush=True)
        if args.out:
            _write(args, runs, t0, commit)
    _write(args, runs, t0, commit)
    return 0 if all(r.get("exit_code") == 0 for r in runs) else 1


def _commit(root: Path) -> str:
    """The tree's commit (``+dirty`` with changes to tracked files), or an archive's COMMIT file."""
    import subprocess as sp

    head = sp.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                  text=True).stdout.strip()
    dirty = bool(sp.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                        capture_output=True, text=True).stdout.strip())
    stamp_file = root / "COMMIT"  # a `git archive` tree: the commit written beside it
    if not head and stamp_file.exists():
        head = stamp_file.read_text().strip() + " (archive)"
    return head + ("+dirty" if dirty else "")


_RUN = reportlib.start("bench_can_runs")  # the common header (bench/reportlib.py)


def _write(args, runs, t0, commit) -> None:
    report = {"bench": "bench_can_runs", "commit": commit, "root": str(args.root),
              "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0)),
              "options": {"runs": args.runs, "duration_s": args.duration, "hub": args.hub,
                          "hub_priority": args.hub_priority, "servo_priority": args.servo_priority,
                          "listener": args.listener, "daemon_set": args.daemon_set},
              "summary": {"runs": len(runs), "exit_0": sum(r.get("exit_code") == 0 for r in runs),
                          "early": [r["run"] for r in runs if r.get("exit_code") != 0],
                          "exit_codes": [r.get("exit_code", r.get("error")) for r in runs],
                          "ready_to_exit_s": [r.get("ready_to_exit_s") for r in runs],
                          "loadavg_1min": [r.get("loadavg_start", [None])[0] for r in runs],
                          "early_with": _early_with(runs),
                          "slowdowns_utc": _slowdowns_utc(runs)},
              "runs": runs}
    report = _RUN.finish(report)
    if args.out:
        reportlib.write(report, args.out)
    else:
        print(json.dumps(report, indent=1))


if __name__ == "__main__":
    sys.exit(main())
