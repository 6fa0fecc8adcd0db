"""Faults a lab meets, each repeated: the daemon (planar4 on the simulated arm, optimizer in its
own process) in its own process group as systemd runs it, a fault injected 1-2 s after READY,
and what followed measured from outside.

    python bench/bench_faults.py [--trials 10] [--kinds K1,K2] [--json] [--out FILE.json]

Kinds: optimizer SIGKILL, optimizer SIGSTOP (2 s), optimizer exception, a camera that hangs in
grab(), a driver that stops answering, SIGTERM to the PID, SIGTERM to the group, SIGINT to the
group, SIGKILL of the daemon; a full disk under --out (faults_disk.py: its own trial and
criteria). Times on the system's monotonic clock, shared by all processes:
the fault (when the bench acted, or the injection's own log line), its detection (the daemon's
"(detected at monotonic T s)" line), the first zero command after it (the simulated arm's command
log), the exit (waitpid). Left behind: child processes alive 0.5 s after the exit, /dev/shm
entries new since the start that no process uses. Prints a table and a JSON report.
Criteria: detected within 0.5 s, zero command within one control cycle (10 ms) of detection,
exit within 1 s, nothing left.

A kind is a dict: ``code`` the exit expected; ``sets``/``env`` for the daemon (``DELAY``: the
trial's delay plus the start-up's 3 s, for knobs counted from the start; ``GRAB_DELAY``: the
delay alone, for the simulated cameras' knobs, counted from their first grab after READY);
optional ``config`` (default planar4_sim), ``duration`` (``--duration``), ``out`` (``--out`` a
temporary directory), ``prepare(tmp) -> [sets]``, ``fault_at`` ("ready": the fault is the
first thing after READY, e.g. a camera read that stalls from the start), ``judge`` ("run": a
condition to live through, not a fault: only the exit code, ``check`` and nothing left count),
``check(text, tmp, result) -> [failures]`` for what else must hold, or ``trial`` for a kind that
runs itself (``faults_*.py``).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


import faults_camera
import faults_can
import faults_disk
import faults_input
import reportlib
from faultlib import (DETECTED, INJECTED, alive, child_of_kind, children_of, dt, end_group, first_stop,
                      free_port, notify_socket, shm_names, shm_orphans, stamp, wait_or_kill, wait_ready)

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "planar4_sim.yaml"
CYCLE_S = 0.01  # the shipped control rate, 100 Hz
SLACK_S = 0.005

KINDS = {
    "optimizer SIGKILL": dict(code=4),
    "optimizer SIGSTOP 2 s": dict(code=4),
    "optimizer exception": dict(code=4, env={"AMSIPD_INJECT_OPTIMIZER_RAISE_S": "DELAY"}),
    "camera hangs": dict(code=6, sets=["camera.config.stall_after_s=GRAB_DELAY"]),
    "driver stops answering": dict(code=5, sets=["driver.config.stall_after_s=DELAY"]),
    "SIGTERM to the PID": dict(code=0),
    "SIGTERM to the group": dict(code=0),
    "SIGINT to the group": dict(code=0),
    "SIGKILL of the daemon": dict(code=-9),
    # the control process (issue 23): the simulated arm lives in it, so a killed or stopped one
    # takes its arm along (the CAN kinds of faults_can.py show a servo's own watchdog braking);
    # what must hold here is that nothing commands the arm after it (never resumes), the exit
    # and nothing left; a control process that cycles without telling takes the zero at its
    # next cycle like any fault
    "control process SIGKILL": dict(code=7, zero="gone"),
    "control process SIGSTOP 2 s": dict(code=7, zero="gone"),
    "control process silent": dict(code=7, env={"AMSIPD_INJECT_CONTROL_SILENT_S": "DELAY"}),
}


# Kinds of other benches' making (``faults_*.py``): each entry may bring its own ``trial(kind,
# rng) -> dict`` that returns the fields ``trial`` below returns; ``verdict`` and ``table`` judge
# them all alike.
PLUGINS: list[dict] = [faults_camera.KINDS, faults_can.KINDS, faults_disk.KINDS, faults_input.KINDS]
for _plugin in PLUGINS:
    KINDS.update(_plugin)


def trial(kind: str, rng: random.Random) -> dict:
    spec = KINDS[kind]
    if "trial" in spec:
        return spec["trial"](kind, rng)
    delay = rng.uniform(1.0, 2.0)
    with tempfile.TemporaryDirectory(prefix="amsipd-fault-") as tmp:
        tmp = Path(tmp)
        sock = notify_socket(tmp / "notify")
        log, err_file = tmp / "commands.csv", tmp / "stderr.txt"
        sets = [f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", f"driver.config.command_log={log}"]
        sets += [s.replace("GRAB_DELAY", f"{delay:.3f}").replace("DELAY", f"{delay + 3.0:.3f}")
                 for s in spec.get("sets", [])]
        sets += spec["prepare"](tmp) if "prepare" in spec else []
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify"), PYTHONUNBUFFERED="1")
        env.update({k: v.replace("DELAY", f"{delay:.3f}") for k, v in spec.get("env", {}).items()})
        shm_before = shm_names()
        args = (["--duration", str(spec["duration"])] if "duration" in spec else []) + \
            (["--out", str(tmp / "out")] if spec.get("out") else [])
        with open(err_file, "w") as err:
            cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(spec.get("config", CONFIG)),
                   *args, *sum((["--set", s] for s in sets), [])]
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT,
                                    start_new_session=True)
        try:
            t_ready = wait_ready(sock, proc, 120)
            if t_ready is None:
                return {"kind": kind, "error": "no READY", "stderr": err_file.read_text()[-2000:]}
            kids = children_of(proc.pid)
            time.sleep(0.0 if spec.get("fault_at") == "ready" else delay)
            t_fault = t_ready if spec.get("fault_at") == "ready" else act(kind, proc, kids)
            rc = wait_or_kill(proc, 10.0 + spec.get("duration", 0.0))
            t_exit = time.monotonic()
            text = err_file.read_text()
            t_fault = t_fault if t_fault is not None else stamp(INJECTED, text)
            t_detect = stamp(DETECTED, text)
            if spec["code"] in (0,) or kind == "SIGKILL of the daemon":
                t_detect = t_fault  # a request, not a fault to detect
            t_zero = first_stop(log, t_detect) if t_detect is not None else None

            time.sleep(0.5)
            left_procs = [p for p in kids if alive(p)]
            left_shm = sorted(shm_orphans() - shm_before)
            result = {"kind": kind, "exit_code": rc, "expected_code": spec["code"],
                      "fault_to_detection_s": dt(t_fault, t_detect),
                      "detection_to_zero_s": dt(t_detect, t_zero),
                      "fault_to_exit_s": dt(t_fault, t_exit),
                      "left_processes": left_procs, "left_shm": left_shm,
                      "traceback": "Traceback" in text or "KeyboardInterrupt" in text}
            if spec.get("zero") == "gone":  # its arm went with it: nothing may command it later
                after = last_command(log) - (t_fault if t_fault is not None else float("inf"))
                result["last_command_after_fault_s"] = after
                result["failed_extra"] = [] if after <= CYCLE_S else [f"a command {after:.3f} s after the fault"]
            if "check" in spec:
                result["failed_extra"] = result.get("failed_extra", []) + spec["check"](text, tmp, result)
            if verdict(result):  # what the daemon said, for the report of a trial that failed
                result["stderr_tail"] = text[-3000:]
            return result
        finally:
            end_group(proc)
            sock.close()


def act(kind: str, proc: subprocess.Popen, kids: list[int]) -> float | None:
    """Do what the kind says now; the monotonic time of it (None: the daemon logs it)."""
    t = time.monotonic()
    for part in ("optimizer", "control"):
        if kind.startswith(f"{part} SIG") or kind.startswith(f"{part} process SIG"):
            child = child_of_kind(proc.pid, part)  # reads /proc: milliseconds on a loaded machine
            t = time.monotonic()  # the fault is the kill, not the search for the child
            os.kill(child, signal.SIGKILL if "KILL" in kind else signal.SIGSTOP)
            if "STOP" in kind:  # continued after 2 s, if still there
                subprocess.Popen([sys.executable, "-c", f"import os,signal,time; time.sleep(2.0)\n"
                                  f"try: os.kill({child}, signal.SIGCONT)\nexcept OSError: pass"])
            return t
    if kind == "SIGTERM to the PID":
        proc.send_signal(signal.SIGTERM)
    elif kind == "SIGTERM to the group":
        os.killpg(proc.pid, signal.SIGTERM)
    elif kind == "SIGINT to the group":
        os.killpg(proc.pid, signal.SIGINT)
    elif kind == "SIGKILL of the daemon":
        os.kill(proc.pid, signal.SIGKILL)
    else:
        return None  # injected by the daemon's own knobs; it logs the time
    return t


def last_command(log: Path) -> float:
    """The time of the simulated arm's last command (write or stop) in its command log."""
    lines = log.read_text().splitlines() if log.exists() else []
    return float(lines[-1].split(",")[0]) if lines else float("-inf")


def verdict(r: dict) -> list[str]:
    """What failed the criteria in one trial ([] when every one held)."""
    bad = []
    if "error" in r:
        return [r["error"]]
    if r["exit_code"] != r["expected_code"]:
        bad.append(f"exit {r['exit_code']} (expected {r['expected_code']})")
    bad += r.get("failed_extra", [])  # a kind's own criteria (faults_*.py, check)
    if KINDS.get(r["kind"], {}).get("judge") == "run":  # a condition lived through, no fault
        if r["left_processes"] or r["left_shm"]:
            bad.append(f"left {r['left_processes']} {r['left_shm']}")
        return bad
    rides = "arm_went_on" in r  # a fault the arm rides through (faults_disk): no stop for it
    if r["kind"] != "SIGKILL of the daemon":
        if r["expected_code"] != 0 and not (r["fault_to_detection_s"] is not None
                                            and r["fault_to_detection_s"] <= 0.5):
            bad.append(f"detection {r['fault_to_detection_s']}")
        z = r["detection_to_zero_s"]
        if not rides and KINDS.get(r["kind"], {}).get("zero") != "gone" and \
                (z is None or z > CYCLE_S + SLACK_S):
            bad.append(f"zero command {z}")
    if rides and not r["arm_went_on"]:
        bad.append("the arm stopped before the end")
    many = {k: n for k, n in r.get("output_lines", {}).items() if n > 1}
    if many:  # one line per output that stops
        bad.append(f"lines {many}")
    e = r["fault_to_exit_s"]
    if not rides and (e is None or e > 1.0 + (r["fault_to_detection_s"] or 0.0)):
        bad.append(f"exit after {e}")
    if r["left_processes"] or r["left_shm"]:
        bad.append(f"left {r['left_processes']} {r['left_shm']}")
    if r["traceback"] and r["expected_code"] in (0, -9):  # a stop signal: no traceback
        bad.append("traceback")
    return bad


def table(results: list[dict]) -> str:
    rows = [f"{'kind':32} {'trials':>6} {'exit codes':>12} {'detect max':>10} {'zero max':>9} "
            f"{'exit max':>9} {'left':>5} {'failed':>6}"]

    def mx(vals, scale=1e3, unit="ms"):
        vals = [v for v in vals if v is not None]
        return f"{scale * max(vals):.1f}{unit}" if vals else "n/a"

    for kind in dict.fromkeys(r["kind"] for r in results):
        rs = [r for r in results if r["kind"] == kind]
        codes = ",".join(sorted({str(r.get("exit_code")) for r in rs}))
        det = mx([r.get("fault_to_detection_s") for r in rs]) if KINDS[kind]["code"] > 0 else "request"
        lived = KINDS[kind].get("judge") == "run"  # a condition lived through: no fault to time
        zero = "n/a" if kind == "SIGKILL of the daemon" or lived else \
            "gone" if KINDS[kind].get("zero") == "gone" else mx([r.get("detection_to_zero_s") for r in rs])
        left = sum(bool(r.get("left_processes") or r.get("left_shm")) for r in rs)
        failed = sum(bool(verdict(r)) for r in rs)
        rows.append(f"{kind:32} {len(rs):6d} {codes:>12} {det:>10} {zero:>9} "
                    f"{'n/a' if lived else mx([r.get('fault_to_exit_s') for r in rs]):>9} {left:5d} {failed:6d}")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--out", type=Path, help="also write the JSON report (with the common "
                    "header of bench/reportlib.py) here")
    args = ap.parse_args()
    run = reportlib.start()
    rng = random.Random(args.seed)
    results = []
    for kind in args.kinds.split(","):
        for i in range(args.trials):
            r = trial(kind, rng)
            r["failed"] = verdict(r)
            results.append(r)
            print(f"{kind} #{i + 1}: {r.get('exit_code')} {r['failed'] or 'ok'}", file=sys.stderr)
    report = {"trials": args.trials, "results": results,
              "all_held": not any(r["failed"] for r in results)}
    if not args.json:
        print(table(results))
        print(f"every criterion held in every trial: {report['all_held']}")
    report = run.finish(report)
    reportlib.write(report, args.out)
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
