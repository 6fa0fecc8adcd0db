"""Watch the machine and a run's processes, every few ms, in a window of each minute: what stops a
process that a SCHED_FIFO 90 probe never sees stop.

    python bench/stallwatch.py watch --out FILE.jsonl [--match REGEX] [--window 45.5-50.5]
                                     [--period-ms 3] [--minutes M] [--priority P]
    python bench/stallwatch.py report FILE.jsonl [--at EPOCH_S] [--span 0.5]
    python bench/stallwatch.py trace --out DIR [--window 48.3-50.3] [--minutes M]   (root)
    python bench/stallwatch.py sched DIR/tHHMM.txt [--from S] [--to S] [--bin-ms 20]
    python bench/stallwatch.py canary {sleep,tcp,mem,file} --out FILE.json [--priority 50]
                                      [--cpu N] [--period-ms 2] [--stall-ms 5] [--minutes M]

``watch`` samples, inside the window (seconds of each wall-clock minute, UTC), every
``--period-ms``: /proc/vmstat, /proc/pressure/{cpu,io,memory}, /proc/stat per CPU (each as the
change since the previous sample, only what changed), and for every thread of each process whose
command line matches ``--match`` its /proc/PID/task/TID/stat (state, minflt, majflt, CPU ticks,
CPU), wchan and syscall (a row only when one of them changed), with the kernel stack of a thread
in state D; every ``--ps-ms`` (10), every process of the machine that used CPU or is in state R or D (its
CPU ticks and state). Outside the window it only re-reads which processes match, once a second.
One JSON line per sample: ``t`` (monotonic s), ``w`` (wall s), ``late_ms`` (the watcher's own
lateness: a stall of the watcher too), ``vm``, ``psi`` (us), ``cpu`` (ticks), ``th`` ([pid, tid,
comm, state, minflt, majflt, ticks, cpu, wchan, syscall, stack]), ``ps`` ([pid, comm, state,
ticks]).

``report`` prints, per window, what changed around the moments that matter: the watcher's own
gaps, every thread of the matched processes that left S (sleeping) for R or D or sat in one
longer than 5 ms, the vmstat and PSI counters that moved, and the processes that took CPU. With
``--at`` (a wall-clock stamp, e.g. a daemon's fault line), only ``--span`` s before and after it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

DEFAULT_MATCH = r"amsipd|pa10|drivers\.pa10_can|can_remote|bench_can_runs"
PSI = ("cpu", "io", "memory")


def _read(path: str) -> str:
    try:
        with open(path) as f:
            return f.read()
    except OSError:
        return ""


def _vmstat() -> dict[str, int]:
    out = {}
    for line in _read("/proc/vmstat").splitlines():
        k, _, v = line.partition(" ")
        out[k] = int(v)
    return out


def _psi() -> dict[str, int]:
    out = {}
    for name in PSI:
        for line in _read(f"/proc/pressure/{name}").splitlines():
            kind, *fields = line.split()
            out[f"{name}_{kind}"] = int(fields[-1].split("=")[1])
    return out


def _cpustat() -> dict[str, int]:
    out = {}
    for line in _read("/proc/stat").splitlines():
        if line.startswith("cpu") and line[3:4].isdigit():
            name, *f = line.split()
            for k, v in zip(("us", "ni", "sy", "id", "io", "irq", "si", "st"), f):
                out[f"{name}.{k}"] = int(v)
    return out


def _diff(cur: dict[str, int], prev: dict[str, int]) -> dict[str, int]:
    return {k: v - prev.get(k, 0) for k, v in cur.items() if v != prev.get(k, v)}


def _stat_fields(text: str):
    """(comm, fields after the comm) of a /proc stat line."""
    head, _, rest = text.rpartition(")")
    return head.partition("(")[2], rest.split()


def _matching(pattern: re.Pattern, me: int) -> list[int]:
    out = []
    for proc in Path("/proc").glob("[0-9]*"):
        pid = int(proc.name)
        if pid == me:
            continue
        cmd = _read(f"/proc/{pid}/cmdline").replace("\0", " ")
        if cmd and pattern.search(cmd) and "stallwatch" not in cmd:
            out.append(pid)
    return out


def _threads(pids: list[int]) -> dict[int, list]:
    out = {}
    for pid in pids:
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            base = f"/proc/{pid}/task/{tid}"
            text = _read(base + "/stat")
            if not text:
                continue
            comm, f = _stat_fields(text)
            state = f[0]
            row = [pid, int(tid), comm, state, int(f[7]), int(f[9]), int(f[11]) + int(f[12]),
                   int(f[36]), _read(base + "/wchan"), _read(base + "/syscall").split(" ", 1)[0].strip(), None]
            if state == "D":
                row[10] = [x.split("] ", 1)[-1] for x in _read(base + "/stack").splitlines()][:12]
            out[int(tid)] = row
    return out


def _procs() -> dict[int, tuple]:
    out = {}
    for proc in Path("/proc").glob("[0-9]*"):
        text = _read(f"/proc/{proc.name}/stat")
        if text:
            comm, f = _stat_fields(text)
            out[int(proc.name)] = (comm, f[0], int(f[11]) + int(f[12]))
    return out


def _window(spec: str) -> tuple[float, float]:
    a, b = spec.split("-")
    return float(a), float(b)


def watch(args) -> int:
    if args.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        except OSError as e:
            print(f"stallwatch: SCHED_FIFO {args.priority} refused ({e}); normal scheduler", file=sys.stderr)
    pattern, me = re.compile(args.match), os.getpid()
    lo, hi = _window(args.window)
    end = time.monotonic() + args.minutes * 60
    period = args.period_ms / 1e3
    pids, next_scan = [], 0.0
    with open(args.out, "a") as out:
        while time.monotonic() < end:
            now = time.time()
            sec = now % 60
            even = not args.even or int(now // 60) % 2 == 0
            if not (even and lo <= sec < hi):
                if time.monotonic() >= next_scan:
                    pids, next_scan = _matching(pattern, me), time.monotonic() + 1.0
                time.sleep(min(0.25, (lo - sec) % 60 or 0.25))
                continue
            pids = _matching(pattern, me)
            vm, psi, cpu, th, ps = _vmstat(), _psi(), _cpustat(), _threads(pids), _procs()
            out.write(json.dumps({"window": round(now - sec + lo, 3), "pids": pids}) + "\n")
            nxt, last_ps = time.monotonic(), time.monotonic()
            while lo <= time.time() % 60 < hi or time.time() - now < 0.1:
                nxt += period
                d = nxt - time.monotonic()
                if d > 0:
                    time.sleep(d)
                t, w = time.monotonic(), time.time()
                rec = {"t": round(t, 4), "w": round(w, 4), "late_ms": round((t - nxt) * 1e3, 2)}
                vm2, psi2, cpu2, th2 = _vmstat(), _psi(), _cpustat(), _threads(pids)
                rec["vm"], rec["psi"], rec["cpu"] = _diff(vm2, vm), _diff(psi2, psi), _diff(cpu2, cpu)
                rec["th"] = [r for tid, r in th2.items() if th.get(tid, [None] * 11)[3:10] != r[3:10]
                             or r[3] in "RD"]
                if t - last_ps >= args.ps_ms / 1e3:
                    ps2 = _procs()
                    rec["ps"] = [[pid, c, s, n - ps.get(pid, (0, 0, n))[2]] for pid, (c, s, n)
                                 in ps2.items() if s in "RD" or n != ps.get(pid, (0, 0, n))[2]]
                    ps, last_ps = ps2, t
                vm, psi, cpu, th = vm2, psi2, cpu2, th2
                out.write(json.dumps(rec, separators=(",", ":")) + "\n")
                if t > nxt + 0.05:
                    nxt = t
            out.flush()
    return 0


def report(args) -> int:
    lines = [json.loads(x) for x in Path(args.file).read_text().splitlines() if x.strip()]
    windows: list[list[dict]] = []
    for rec in lines:
        if "window" in rec:
            windows.append([rec])
        elif windows:
            windows[-1].append(rec)
    for win in windows:
        head, recs = win[0], win[1:]
        if args.at is not None:
            recs = [r for r in recs if abs(r["w"] - args.at) <= args.span]
            if not recs:
                continue
        print(f"== window {time.strftime('%H:%M:%S', time.gmtime(head['window']))} pids {head['pids']}"
              f" samples {len(recs)}")
        gaps = [(r["w"], r["late_ms"]) for r in recs if r["late_ms"] > 5]
        if gaps:
            print("  watcher late > 5 ms:", [(_hms(w), ms) for w, ms in gaps][:20])
        since: dict[int, tuple[float, str]] = {}
        for r in recs:
            for row in r["th"]:
                tid, state = row[1], row[3]
                if state in "RD" and tid not in since:
                    since[tid] = (r["w"], state)
                if state in "RD" and (row[10] or row[5]):
                    print(f"  {_hms(r['w'])} {row[0]}/{tid} {row[2]} {state} majflt={row[5]} "
                          f"wchan={row[8]} sys={row[9]} stack={row[10]}")
                if state not in "RD" and tid in since:
                    t0, s0 = since.pop(tid)
                    if r["w"] - t0 > 0.005:
                        print(f"  {_hms(t0)} {row[0]}/{tid} {row[2]} {s0} for "
                              f"{(r['w'] - t0) * 1e3:.1f} ms (then {state} wchan={row[8]} sys={row[9]})")
            moved = {k: v for k, v in {**r["vm"], **r["psi"]}.items()
                     if not k.startswith(("nr_", "pgalloc", "pgfree", "pgfault", "numa", "pgactivate",
                                          "workingset_nodes", "cpu_some", "pgdeactivate"))}
            big = {k: v for k, v in moved.items() if not k.endswith(("_some", "_full")) or v > 2000}
            if big:
                print(f"  {_hms(r['w'])} moved {big}")
            for p in r.get("ps", []):
                if p[3] >= 2 or p[2] == "D":
                    print(f"  {_hms(r['w'])} cpu {p[0]} {p[1]} {p[2]} +{p[3]} ticks")
    return 0


def canary(args) -> int:
    """One kind of work every ``--period-ms`` at SCHED_FIFO ``--priority``, pinned to ``--cpu``:
    every cycle later than ``--stall-ms`` (wall-clock stamp, ms) written to ``--out`` at the end.
    ``sleep``: nothing (bench_can_runs' probe); ``tcp``: a round trip of 16 bytes to a child on
    127.0.0.1 (the hub's transport); ``mem``: touch 64 fresh pages (mmap, write, munmap: page
    faults and the mmap lock); ``file``: write 64 bytes to a file in ``--dir`` (the records)."""
    import mmap
    import signal
    import socket

    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    peer = None
    if args.kind == "tcp":
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        peer = os.fork()
        if peer == 0:  # the echo side, same priority and CPU
            if args.priority:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            c, _ = srv.accept()
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            while (d := c.recv(64)):
                c.sendall(d)
            os._exit(0)
        sock = socket.create_connection(srv.getsockname())
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    if args.priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
    if args.kind == "file":
        f = open(Path(args.dir) / f"canary-{os.getpid()}.txt", "w")
    done = []
    signal.signal(signal.SIGTERM, lambda *_: done.append(1))
    period, stall = args.period_ms / 1e3, args.stall_ms / 1e3
    events, end = [], time.monotonic() + args.minutes * 60
    nxt = time.monotonic() + period
    while not done and time.monotonic() < end:
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        t0 = time.monotonic()
        if args.kind == "tcp":
            sock.sendall(b"x" * 16)
            got = 0
            while got < 16:
                got += len(sock.recv(64))
        elif args.kind == "mem":
            m = mmap.mmap(-1, 64 * 4096)
            for i in range(0, 64 * 4096, 4096):
                m[i] = 1
            m.close()
        elif args.kind == "file":
            f.write("x" * 63 + "\n")
            f.flush()
        t1 = time.monotonic()
        if t1 - nxt > stall:
            events.append([round(time.time() - (t1 - nxt), 4), round((t0 - nxt) * 1e3, 2),
                           round((t1 - t0) * 1e3, 2)])
        nxt += period
        if t1 > nxt:
            nxt = t1 + period
    Path(args.out).write_text(json.dumps({"kind": args.kind, "priority": args.priority,
                                          "cpu": args.cpu, "events": events}))
    if peer:
        sock.close()
        os.waitpid(peer, 0)
    return 0



TRACEFS = Path("/sys/kernel/tracing")
TRACE_EVENTS = (  # what ran, what woke whom, and everything that could take a CPU or a lock
    "sched:sched_switch sched:sched_wakeup sched:sched_process_fork sched:sched_process_exec "
    "sched:sched_process_exit sched:sched_migrate_task task:task_newtask cgroup:* vmscan:* "
    "compaction:mm_compaction_begin compaction:mm_compaction_end huge_memory:mm_collapse_huge_page "
    "migrate:mm_migrate_pages damon:damos_before_apply workqueue:workqueue_execute_start "
    "irq:irq_handler_entry irq:softirq_entry tcp:tcp_retransmit_skb skb:kfree_skb net:netif_rx "
    "net:net_dev_xmit writeback:writeback_start block:block_rq_issue block:block_rq_complete "
    "filemap:mm_filemap_add_to_page_cache mmap_lock:mmap_lock_start_locking").split()


def _tw(inst: Path, name: str, val: str, append: bool = False) -> None:
    fd = os.open(inst / name, os.O_WRONLY | (os.O_APPEND if append else os.O_TRUNC))
    try:
        os.write(fd, val.encode())
    finally:
        os.close(fd)


def trace(args) -> int:
    """The kernel's own record (ftrace, an instance of its own: nobody else's tracing is
    touched) of the window of each minute, one file per window: every context switch and
    wake-up on both CPUs, with the kernel stack of every task that blocks uninterruptibly, and
    the memory, cgroup, block, network and workqueue events. Needs root and tracefs."""
    if not (TRACEFS / "instances").exists():
        os.system("mount -t tracefs nodev /sys/kernel/tracing")
    inst = TRACEFS / "instances" / "stallwatch"
    inst.mkdir(exist_ok=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _tw(inst, "tracing_on", "0")
    _tw(inst, "trace_clock", "mono")  # the probes' and the runs' monotonic clock
    _tw(inst, "buffer_size_kb", "40960")
    _tw(inst, "set_event", "")
    for e in TRACE_EVENTS:
        try:
            _tw(inst, "set_event", e + "\n", append=True)
        except OSError as x:
            print(f"stallwatch: no event {e} ({x})", file=sys.stderr)
    trig = inst / "events/sched/sched_switch/trigger"
    _tw(inst, "events/sched/sched_switch/trigger", "stacktrace if prev_state & 2")
    lo, hi = _window(args.window)
    end = time.time() + args.minutes * 60
    try:
        while time.time() < end:
            _tw(inst, "trace", "")
            while not (lo <= time.time() % 60 < hi):
                time.sleep(0.01)
            t0 = time.time()
            _tw(inst, "tracing_on", "1")
            time.sleep(max(0.0, hi - time.time() % 60))
            _tw(inst, "tracing_on", "0")
            path = out / f"t{time.strftime('%H%M', time.gmtime(t0))}.txt"
            with open(path, "w") as f, open(inst / "trace") as g:
                f.write(f"# wall_minus_mono={time.time() - time.monotonic():.6f}\n")
                while (b := g.read(1 << 20)):
                    f.write(b)
            print(f"stallwatch: {path}", file=sys.stderr, flush=True)
    finally:
        _tw(inst, "tracing_on", "0")
        _tw(inst, "set_event", "")
        if "stacktrace" in trig.read_text():
            _tw(inst, "events/sched/sched_switch/trigger", "!stacktrace if prev_state & 2")
        _tw(inst, "trace", "")
    return 0


_EV = re.compile(r"^\s*(.+?)-(\d+)\s+\[(\d+)\]\s+\S+\s+([\d.]+): (\w+): (.*)$")
_SW = re.compile(r"prev_comm=(.*?) prev_pid=(\d+) prev_prio=(\d+) prev_state=(\S+) ==> "
                 r"next_comm=(.*?) next_pid=(\d+) next_prio=(\d+)")


def sched(args) -> int:
    """Per ``--bin-ms`` of a trace file (``trace``), from ``--from`` to ``--to`` (seconds of the
    minute): the context switches on both CPUs, the wake-ups and mean run length of the
    SCHED_FIFO 90 probes (kernel priority 9: bench_can_runs' and bench/probe.py's at 90), and
    who ran longest. A slow-down of the whole machine shows as fewer switches and probe runs
    tens of times longer, with nobody else taking the CPUs."""
    import collections

    lines = Path(args.file).read_text().splitlines()
    off = float(lines[0].split("wall_minus_mono=")[1].split()[0])
    b = args.bin_ms / 1e3
    switches, probe, busy = collections.Counter(), collections.defaultdict(list), collections.defaultdict(collections.Counter)
    cur, started = {}, {}
    for line in lines:
        m = _EV.match(line)
        if not m or m[5] != "sched_switch":
            continue
        t, cpu, s = float(m[4]), int(m[3]), _SW.search(m[6])
        k = int(((t + off) % 60) / b)
        switches[k] += 1
        if cpu in cur:
            t0, who = cur[cpu]
            busy[int(((t0 + off) % 60) / b)][who] += t - t0
        cur[cpu] = (t, f"{s[5]}-{s[6]}/{s[7]}")
        if s[3] == str(args.probe_prio) and s[2] in started:
            probe[k].append(t - started.pop(s[2]))
        if s[7] == str(args.probe_prio):
            started[s[6]] = t
    for k in sorted(switches):
        if args.lo <= k * b < args.hi:
            runs = probe[k]
            top = ", ".join(f"{w} {v * 1e3:.1f}" for w, v in busy[k].most_common(3))
            print(f"{k * b:7.3f} switches {switches[k]:4d}  probe runs {len(runs):3d} mean "
                  f"{1e3 * sum(runs) / max(1, len(runs)):6.3f} ms  ran most (ms): {top}")
    return 0


def _hms(w: float) -> str:
    return time.strftime("%H:%M:%S", time.gmtime(w)) + f"{w % 1:.3f}"[1:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("watch")
    w.add_argument("--out", required=True)
    w.add_argument("--match", default=DEFAULT_MATCH)
    w.add_argument("--window", default="45.5-50.5", help="seconds of each minute, UTC")
    w.add_argument("--period-ms", type=float, default=3.0)
    w.add_argument("--minutes", type=float, default=10.0)
    w.add_argument("--even", action="store_true", help="only in even minutes")
    w.add_argument("--ps-ms", type=float, default=10.0, help="every process's CPU, every N ms")
    w.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority (0: normal)")
    r = sub.add_parser("report")
    r.add_argument("file")
    r.add_argument("--at", type=float)
    r.add_argument("--span", type=float, default=0.5)
    c = sub.add_parser("canary")
    c.add_argument("kind", choices=("sleep", "tcp", "mem", "file"))
    c.add_argument("--out", required=True)
    c.add_argument("--priority", type=int, default=50)
    c.add_argument("--cpu", type=int)
    c.add_argument("--period-ms", type=float, default=2.0)
    c.add_argument("--stall-ms", type=float, default=5.0)
    c.add_argument("--minutes", type=float, default=10.0)
    c.add_argument("--dir", default="/tmp")
    t = sub.add_parser("trace")
    t.add_argument("--out", required=True, help="a directory: one tHHMM.txt per window")
    t.add_argument("--window", default="48.3-50.3", help="seconds of each minute, UTC")
    t.add_argument("--minutes", type=float, default=10.0)
    d = sub.add_parser("sched")
    d.add_argument("file")
    d.add_argument("--from", dest="lo", type=float, default=0.0)
    d.add_argument("--to", dest="hi", type=float, default=60.0)
    d.add_argument("--bin-ms", type=float, default=20.0)
    d.add_argument("--probe-prio", type=int, default=9, help="kernel priority (99 - SCHED_FIFO)")
    args = ap.parse_args()
    return {"watch": watch, "report": report, "canary": canary, "trace": trace,
            "sched": sched}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
