"""A fault-bench kind of hostile input (issue 22, item 4): a flood of bad messages on the daemon's
Foxglove server. Run through ``bench/bench_faults.py`` (``--kinds "a client flood"``), or alone
for its own table: ``python bench/faults_input.py [--trials 10] [--control] [--out FILE]``
(``--control``: the same runs without the flood; ``--table REPORT.json``: the table of a
``bench_faults.py --out`` report).

The daemon (planar4 on the simulated arm, Foxglove on a free loopback port) runs in its own
process group with a notify socket, as in every kind of the bench. 1-2 s after READY, for
``FLOOD_S``: two clients that read the server's replies send text with newlines and forged
daemon lines (in a JSON op, in invalid JSON, in a subscription) and bad binary messages, and a
third that reads nothing sends bad binary (the SDK drops it once its queue is full; it connects
again). Then SIGTERM to the group. Besides the fields of ``bench_faults.trial`` the result has:
``flood_sent`` (messages sent), ``flood_reported`` (the bad messages the daemon's lines count),
``flood_lines`` (the daemon's log lines about the flood), ``forged_lines`` (lines that start like
a daemon line the client forged), the control loop's lateness and overruns in the stats lines
before and during the flood (``loop.stats_interval_s`` 1 s), the CPU seconds the flooding clients
(this process), the viewer process and the optimizer process used during it, and
``failed_extra``: a forged line that got through, or more than ``FEW_LINES`` lines about the
flood.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

from faultlib import alive, children_of, dt, end_group, first_stop, free_port, kind_of, notify_socket, shm_names, \
    shm_orphans, wait_or_kill, wait_ready

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "planar4_sim.yaml"
FLOOD_S = 4.0
FORGED = "driver sim_arm faulted: FORGED BY A CLIENT"
# the lines a flood of a few seconds may cost: per 10 s interval (it spans one or two) the
# first lines of at most 3 clients and one line of held-back counts, and that line at the end
FEW_LINES = 10
_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) (\w+) ([\w.]+): (.*)$")
_COUNTS = (re.compile(r"client (\S+): \d+ bad message\(s\) since its last line, (\d+) in all"),
           re.compile(r"(\S+): \d+ \((\d+) in all\)"),  # a client's own line; the held-back counts
           re.compile(r"(\d+) more from clients, not told apart"))  # counted while records were off
_STATS = re.compile(r"control \S+ late p99=([0-9.]+)ms max=([0-9.]+)ms overruns=(\d+)")


def _forgeries(stamp: str) -> list:
    line = f"{stamp} ERROR amsipd: {FORGED}"
    return [json.dumps({"op": f"x\n{line}"}), f"not json\r\nERROR amsipd: {FORGED}\n{line}",
            json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": f"\n{line}"}]}),
            b"\xff\x01\n" + line.encode(), b"\x02" + b"\x00" * 3]


def _client(url: str, until: float, stamp: str, reads: bool, sent: list) -> None:
    """Bad messages until ``until`` (monotonic), reading the replies in a thread of its own
    when ``reads``; connects again when the server drops it."""
    from websockets.sync.client import connect

    msgs = _forgeries(stamp)
    while time.monotonic() < until:
        try:
            with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10,
                         max_queue=None if reads else 1) as ws:
                if reads:
                    threading.Thread(target=_drain, args=(ws,), daemon=True).start()
                k = 0
                while time.monotonic() < until:
                    ws.send(msgs[k % len(msgs)] if reads else msgs[3])
                    k += 1
                    sent[0] += 1
        except Exception:  # dropped by the server: again
            time.sleep(0.05)


def _drain(ws) -> None:
    try:
        for _ in ws:
            pass
    except Exception:
        pass


def _flood(port: int, seconds: float) -> tuple[int, float, float]:
    """(messages sent, wall time at the start and at the end)."""
    import logging

    logging.getLogger("websockets").setLevel(logging.CRITICAL)  # a dropped client's traceback
    url = f"ws://127.0.0.1:{port}"
    stamp = time.strftime("%Y-%m-%d %H:%M:%S") + ",123"
    until = time.monotonic() + seconds
    sent = [0]
    t0 = time.time()
    threads = [threading.Thread(target=_client, args=(url, until, stamp, reads, sent), daemon=True)
               for reads in (True, True, False)]
    for th in threads:
        th.start()
    for th in threads:  # a send the server holds up may outlast the flood a little
        th.join(max(0.0, until + 5.0 - time.monotonic()))
    return sent[0], t0, time.time()


def _roles(kids: list[int]) -> dict[str, int]:
    """The daemon's children by what they are: ``viewer``, ``optimizer``."""
    out = {}
    for pid in kids:
        role = kind_of(pid)
        if role in ("viewer", "optimizer"):
            out[role] = pid
    return out


def _cpu_s(pid: int) -> float:
    """CPU time (user + system) of a process so far; nan once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wall(stamp: str) -> float:
    return datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()


def judge_log(text: str, t0: float, t1: float) -> dict:
    """What the daemon's log says about a flood from wall time ``t0`` to ``t1``."""
    flood = forged = 0
    reported: dict[str, int] = {}
    apart = 0
    before, during = [], []
    for ln in text.splitlines():
        if re.match(r"^(\S+ \S+ )?ERROR amsipd: " + re.escape(FORGED), ln):
            forged += 1
        m = _LINE.match(ln)
        if m is None:
            continue
        if m.group(3).startswith("foxglove") or m.group(3) == "amsipd.foxglove":
            flood += 1
            for who, n in _COUNTS[0].findall(m.group(4)) + _COUNTS[1].findall(m.group(4)):
                reported[who] = max(reported.get(who, 0), int(n))
            apart += sum(int(n) for n in _COUNTS[2].findall(m.group(4)))
        s = _STATS.search(ln)
        if s and m.group(3) == "amsipd":
            t = _wall(m.group(1))
            (during if t0 + 1.0 <= t <= t1 + 0.5 else before if t < t0 else []).append(
                (float(s.group(1)), float(s.group(2)), int(s.group(3))))
    return {"flood_lines": flood, "forged_lines": forged, "flood_reported": sum(reported.values()) + apart,
            "control_before": _stats(before), "control_during": _stats(during)}


def _stats(rows: list) -> dict:
    if not rows:
        return {"windows": 0}
    return {"windows": len(rows), "late_p99_ms_max": max(r[0] for r in rows),
            "late_max_ms": max(r[1] for r in rows), "overruns": sum(r[2] for r in rows)}


def trial(kind: str, rng, flood: bool = True) -> dict:
    """One run of the daemon with a flood (``flood`` False: the same run without one, the
    control for what the machine alone does to the loops)."""
    delay = rng.uniform(1.0, 2.0)
    with tempfile.TemporaryDirectory(prefix="amsipd-flood-") as tmp:
        tmp = Path(tmp)
        sock = notify_socket(tmp / "notify")
        log, err_file, ws_port = tmp / "commands.csv", tmp / "stderr.txt", free_port()
        sets = [f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", f"driver.config.command_log={log}",
                "telemetry.foxglove.enabled=true", f"telemetry.foxglove.listen=127.0.0.1:{ws_port}",
                "loop.stats_interval_s=1"]
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify"), PYTHONUNBUFFERED="1")
        env.pop("JOURNAL_STREAM", None)
        shm_before = shm_names()
        with open(err_file, "w") as err:
            proc = subprocess.Popen([sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                                     *sum((["--set", s] for s in sets), [])],
                                    env=env, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT,
                                    start_new_session=True)
        try:
            if wait_ready(sock, proc, 120) is None:
                return {"kind": kind, "error": "no READY", "stderr": err_file.read_text()[-2000:]}
            kids = children_of(proc.pid)
            time.sleep(delay)
            cpu0 = {k: _cpu_s(p) for k, p in _roles(kids).items()}
            own0 = time.process_time()
            if flood:
                sent, t0, t1 = _flood(ws_port, FLOOD_S)
            else:
                t0 = time.time()
                time.sleep(FLOOD_S)
                sent, t1 = 0, time.time()
            cpu = {f"{k}_cpu_s": _cpu_s(p) - cpu0[k] for k, p in _roles(kids).items()}
            cpu["clients_cpu_s"] = time.process_time() - own0
            time.sleep(1.2)  # a stats line after the flood
            t_stop = time.monotonic()
            os.killpg(proc.pid, signal.SIGTERM)
            rc = wait_or_kill(proc, 10.0)
            t_exit = time.monotonic()
            text = err_file.read_text()
            time.sleep(0.5)
            result = {"kind": kind, "exit_code": rc, "expected_code": 0,
                      "fault_to_detection_s": 0.0,  # a request, not a fault to detect
                      "detection_to_zero_s": dt(t_stop, first_stop(log, t_stop)),
                      "fault_to_exit_s": dt(t_stop, t_exit),
                      "left_processes": [p for p in kids if alive(p)],
                      "left_shm": sorted(shm_orphans() - shm_before),
                      "traceback": "Traceback" in text, "flood_sent": sent, "flood_s": t1 - t0,
                      **cpu, **judge_log(text, t0, t1)}
            extra = []
            if result["forged_lines"]:
                extra.append(f"{result['forged_lines']} forged line(s) got through")
            if result["flood_lines"] > FEW_LINES:
                extra.append(f"{result['flood_lines']} log lines for the flood (allowed: {FEW_LINES})")
            result["failed_extra"] = extra
            if extra or rc != 0:
                result["stderr_tail"] = text[-3000:]
            return result
        finally:
            end_group(proc)
            sock.close()


KINDS = {"a client flood": dict(code=0, trial=trial)}


def report(results: list[dict]) -> str:
    """A table of the flood's own figures, per trial (the control loop's from the stats lines
    of the daemon, every 1 s: the worst window before the flood and during it)."""
    nan = float("nan")
    rows = [f"{'#':>3} {'exit':>5} {'sent':>7} {'reported':>8} {'lines':>5} {'forged':>6} "
            f"{'ctl p99 before':>14} {'ctl p99 during':>14} {'ctl max during':>14} {'overruns':>8} "
            f"{'cpu s: clients':>14} {'viewer':>6} {'optim.':>6}"]
    for i, r in enumerate(r for r in results if r.get("kind") in KINDS):
        b, d = r.get("control_before", {}), r.get("control_during", {})
        rows.append(f"{i + 1:3d} {str(r.get('exit_code')):>5} {r.get('flood_sent', 0):7d} "
                    f"{r.get('flood_reported', 0):8d} {r.get('flood_lines', 0):5d} {r.get('forged_lines', 0):6d} "
                    f"{b.get('late_p99_ms_max', nan):12.2f}ms {d.get('late_p99_ms_max', nan):12.2f}ms "
                    f"{d.get('late_max_ms', nan):12.2f}ms {d.get('overruns', 0):8d} "
                    f"{r.get('clients_cpu_s', nan):14.2f} {r.get('viewer_cpu_s', nan):6.2f} "
                    f"{r.get('optimizer_cpu_s', nan):6.2f}")
    return "\n".join(rows)


def main() -> None:
    import argparse
    import random

    ap = argparse.ArgumentParser(description="the client flood kind on its own, with its table")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--control", action="store_true", help="the same runs without a flood")
    ap.add_argument("--both", action="store_true",
                    help="a run with the flood and one without, in turn (the same machine load)")
    ap.add_argument("--table", type=Path, help="only print the table of this bench_faults report")
    ap.add_argument("--out", type=Path, help="also write the JSON report here")
    args = ap.parse_args()
    if args.table:
        print(report(json.loads(args.table.read_text())["results"]))
        return
    rng = random.Random(args.seed)
    modes = [True, False] if args.both else [not args.control]
    results = []
    for i in range(args.trials):
        for flood in modes:
            r = dict(trial("a client flood", rng, flood=flood), flood=flood)
            results.append(r)
            print(f"#{i + 1} {'flood' if flood else 'control'}: exit {r.get('exit_code')} "
                  f"{r.get('failed_extra') or ''}", file=sys.stderr)
    for flood in modes:
        print("with the flood" if flood else "without a flood (control)")
        print(report([r for r in results if r["flood"] == flood]))
    text = json.dumps({"results": results})
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
