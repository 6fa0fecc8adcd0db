"""Fault kinds of a second node on the PA10's CAN bus (issue 22, item 3), for bench_faults.py:
the daemon on config/pa10_can_sim.yaml, the python-can-remote hub and pa10-servo-sim each in a
process of its own (drivers/pa10_can/README.md, "Start it by hand, in this order"), and a rogue node in a process of its own on the
hub that acts from 1-2 s after READY on. The rogue's process joins the hub before the daemon
starts and only listens until then: started after READY, its start-up (2-4 s of imports on this
2-core machine, beside the daemon) went with a servo watchdog trip before it sent anything in 4 of
12 trials, against 2 of 12 quiet starts without it; that is not the fault under test. The hub runs at SCHED_FIFO 59, above the
daemon's threads, as the hub launcher runs it (drivers/pa10_can/hub.py; drivers/pa10_can/README.md, "Measured": at 45, below
the daemon's threads, it went silent for 3 cycles in runs where nothing failed; ``FAULTS_CAN_HUB_PRIORITY`` sets another); ``FAULTS_CAN_KEEP=DIR`` keeps each trial's files (logs, the servo's record, the rogue's log).

    python bench/bench_faults.py --trials 10 --kinds "second CAN controller,spoofed statuses"
    python bench/faults_can.py rogue KIND URL LOG   (the rogue; run by a trial)

"second CAN controller": the rogue copies each command of the controller one alive step ahead
at 0.55 rad/s, with a session of its own in odd trials and the controller's own (copied from the
bus) in even ones. "spoofed statuses": the rogue answers every sync with a forged status per
axis. Both expect exit 5 (DRIVER_FAULT) with the driver's "a second node is on the bus" line.

Times, on the system's monotonic clock: the fault is the rogue's first frame (its own log), the
detection the daemon's "(detected at monotonic T s)" line, "zero" the first sync after the
detection before which every axis received a zero-speed command, from the servo's own record
(``pa10-servo-sim --record``; the rogue never commands zero speed, so such a cycle is the
driver's), the exit waitpid. Beside bench_faults' fields a trial returns what the servo did with
the rogue's frames: the commands that took effect whose bytes are ones the rogue sent (from the
record and the rogue's log: none means the arm never moved on them), the frames it refused and the
conflicts it alarmed on (its JSON summary), and the daemon's fault line; ``failed_extra`` (judged
by bench_faults' verdict) says when the servo took a rogue command or the fault was not the
driver's "a second node is on the bus".
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

from faultlib import DETECTED, alive, children_of, dt, free_port, notify_socket, shm_names, shm_orphans, stamp, wait_ready

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "pa10_can_sim.yaml"
ROBOT = ROOT / "config" / "robots" / "pa10.yaml"
HUB_PRIORITY = int(os.environ.get("FAULTS_CAN_HUB_PRIORITY", "59"))  # drivers/pa10_can/hub.py's PRIORITY
SERVO_PRIORITY = 60
_EXE = Path(sys.executable).with_name("pa10-servo-sim")
SERVO_SIM = [str(_EXE)] if _EXE.exists() else [sys.executable, "-m", "drivers.pa10_can.servo_sim"]
ALL_AXES = 0x7F


def _fifo(priority: int):
    def set_it():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass
    return set_it


def _wait_port(port: int, proc: subprocess.Popen, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and proc.poll() is None:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return True
        except OSError:
            time.sleep(0.05)
    return False


def _wait_line(proc: subprocess.Popen, path: Path, text: str, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and proc.poll() is None:
        if path.exists() and text in path.read_text():
            return True
        time.sleep(0.05)
    return False


def _end(proc: subprocess.Popen | None, timeout_s: float = 5.0) -> bool:
    """SIGTERM, then SIGKILL after ``timeout_s``; True when it ended on the SIGTERM."""
    if proc is None or proc.poll() is not None:
        return True
    if proc.stdin is not None:
        proc.stdin.close()  # the rogue, waiting to be told when: told never
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
        return True
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
        return False


def _config(tmp: Path, hub_port: int) -> Path:
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["scene"] = str(ROOT / "config" / "scenes" / "paper-pa10.yaml")
    cfg["driver"]["config"]["bus"]["channel"] = f"ws://127.0.0.1:{hub_port}/"
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    path = tmp / "pa10_can_sim.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _record(path: Path) -> list[tuple[float, int, int, list[tuple[int, str]]]]:
    """The servo's record: (monotonic s, sync counter, zero mask, [(axis, data hex)] applied)."""
    out = []
    for line in path.read_text().splitlines() if path.exists() else []:
        t, k, zero, applied = line.split(",", 3)
        cmds = [(int(a), h) for a, h in (x.split(":", 1) for x in applied.split(";") if x)]
        out.append((float(t), int(k), int(zero), cmds))
    return out


def _rogue_log(path: Path) -> list[tuple[float, int, str]]:
    out = []
    for line in path.read_text().splitlines() if path.exists() else []:
        t, i, h = line.split(",", 2)
        out.append((float(t), int(i, 16), h))
    return out


def trial(kind: str, rng) -> dict:
    spec = KINDS[kind]
    delay = rng.uniform(1.0, 2.0)
    rogue_kind = spec["rogue"] if isinstance(spec["rogue"], str) else spec["rogue"][spec["n"] % 2]
    spec["n"] += 1
    procs: dict[str, subprocess.Popen] = {}
    with tempfile.TemporaryDirectory(prefix="amsipd-can-fault-") as tmp:
        tmp = Path(tmp)
        hub_port = free_port()
        config = _config(tmp, hub_port)
        url = f"ws://127.0.0.1:{hub_port}/"
        files = {n: tmp / f"{n}.txt" for n in ("hub", "servo_out", "servo_err", "daemon", "rogue_out")}
        record, rogue_log = tmp / "servo_record.csv", tmp / "rogue_frames.csv"
        shm_before = shm_names()
        sock = notify_socket(tmp / "notify")
        try:
            with open(files["hub"], "w") as f:
                procs["hub"] = subprocess.Popen(
                    [sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0", "-H",
                     "127.0.0.1", "-p", str(hub_port)], stdout=f, stderr=subprocess.STDOUT,
                    preexec_fn=_fifo(HUB_PRIORITY))
            if not _wait_port(hub_port, procs["hub"], 15):
                return {"kind": kind, "error": "the hub did not start"}
            with open(files["servo_out"], "w") as out, open(files["servo_err"], "w") as err:
                procs["servo"] = subprocess.Popen(
                    [*SERVO_SIM, "--config", str(config),
                     "--robot", str(ROBOT), "--priority", str(SERVO_PRIORITY), "--record", str(record)],
                    stdout=out, stderr=err, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
            if not _wait_line(procs["servo"], files["servo_err"], "axes on", 30):
                return {"kind": kind, "error": "pa10-servo-sim did not start",
                        "stderr": files["servo_err"].read_text()[-2000:]}
            with open(files["rogue_out"], "w") as out:  # joins the hub now, acts when told
                procs["rogue"] = subprocess.Popen(
                    [sys.executable, str(Path(__file__).resolve()), "rogue", rogue_kind, url,
                     str(rogue_log)], stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT,
                    cwd=ROOT, text=True)
            if not _wait_line(procs["rogue"], files["rogue_out"], "connected", 30):
                return {"kind": kind, "error": "the rogue did not connect",
                        "stderr": files["rogue_out"].read_text()[-2000:]}
            env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify"), PYTHONUNBUFFERED="1")
            with open(files["daemon"], "w") as err:
                procs["daemon"] = daemon = subprocess.Popen(
                    [sys.executable, "-m", "amsipd.cli", "run", "--config", str(config)], env=env,
                    stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT, start_new_session=True)
            t_ready = wait_ready(sock, daemon, 120)
            if t_ready is None:
                return {"kind": kind, "error": "no READY", "stderr": files["daemon"].read_text()[-2000:]}
            kids = children_of(daemon.pid)
            procs["rogue"].stdin.write(f"{t_ready + delay:.6f}\n")
            procs["rogue"].stdin.flush()
            try:
                rc = daemon.wait(t_ready + delay + 10.0 - time.monotonic())
            except subprocess.TimeoutExpired:
                os.killpg(daemon.pid, signal.SIGKILL)
                rc = f"hung ({daemon.wait(5.0)})"
            t_exit = time.monotonic()
            text = files["daemon"].read_text()
            rogue_clean = _end(procs["rogue"])
            servo_clean = _end(procs["servo"])
            hub_clean = _end(procs["hub"])
            time.sleep(0.5)
            left = [p for p in kids if alive(p)]
            left += [f"{n} (killed)" for n, ok in (("rogue", rogue_clean), ("servo", servo_clean),
                                                   ("hub", hub_clean)) if not ok]
            left_shm = sorted(shm_orphans() - shm_before)
            frames = _rogue_log(rogue_log)
            t_fault = frames[0][0] if frames else None
            t_detect = stamp(DETECTED, text)
            rec = _record(record)
            t_zero = next((t for t, _, zero, _ in rec if t_detect is not None and t >= t_detect
                           and zero == ALL_AXES), None)
            t_zero_any = next((t for t, _, zero, _ in rec if t_fault is not None and t >= t_fault
                               and zero == ALL_AXES), None)
            sent = {(i - 0x101, h) for _, i, h in frames if 0x101 <= i <= 0x107}
            taken = [(t, j, h) for t, _, _, cmds in rec for j, h in cmds if (j, h) in sent]
            servo = _summary(files["servo_out"])
            fault_line = next((line for line in text.splitlines() if "(detected at monotonic" in line), "")
            extra = [f"the servo took {len(taken)} of the rogue's commands"] if taken else []
            if "a second node is on the bus" not in fault_line:
                extra.append("the fault is not the second node" + ("" if frames else " (the rogue "
                             "had not sent anything yet)"))
            return {"kind": kind, "exit_code": rc, "expected_code": spec["code"],
                    "fault_to_detection_s": dt(t_fault, t_detect),
                    "detection_to_zero_s": dt(t_detect, t_zero),
                    "fault_to_exit_s": dt(t_fault, t_exit),
                    "left_processes": left, "left_shm": left_shm,
                    "traceback": "Traceback" in text or "KeyboardInterrupt" in text,
                    # beside bench_faults' fields: what became of the rogue's frames
                    "rogue": rogue_kind, "rogue_frames": len(frames),
                    "rogue_commands_taken": len(taken),
                    "fault_to_first_zero_s": dt(t_fault, t_zero_any),
                    "ready_to_fault_s": dt(t_ready, t_fault), "ready_to_detection_s": dt(t_ready, t_detect),
                    "servo_refused": servo.get("counters", {}).get("foreign_session"),
                    "servo_conflicts": servo.get("counters", {}).get("conflict"),
                    "servo_trips": [tr[2] for tr in servo.get("trips", [])][:3],
                    "fault_line": fault_line[:600],
                    "zero_source": "pa10-servo-sim --record (the servo's own record)",
                    "failed_extra": extra,  # judged by bench_faults.verdict
                    **({"stderr_tail": text[-3000:]} if extra or rc != spec["code"] else {})}
        finally:
            keep = os.environ.get("FAULTS_CAN_KEEP")  # a folder: this trial's files are copied there
            if keep:
                shutil.copytree(tmp, Path(keep) / f"{kind.replace(' ', '_')}-{spec['n']}", dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("notify"))
            for name, proc in procs.items():
                if proc.poll() is None:
                    if name == "daemon":
                        os.killpg(proc.pid, signal.SIGKILL)
                    else:
                        proc.kill()
                    proc.wait(5)
            sock.close()


def _summary(path: Path) -> dict:
    lines = [x for x in path.read_text().splitlines() if x.startswith("{")] if path.exists() else []
    try:
        return json.loads(lines[-1]) if lines else {}
    except json.JSONDecodeError:
        return {}


KINDS = {
    "second CAN controller": dict(code=5, trial=trial, rogue=("commands_own_session", "commands"), n=0),
    "spoofed statuses": dict(code=5, trial=trial, rogue="statuses", n=0),
}


# --------------------------------------------------------------------------- the rogue process


def rogue_main(kind: str, url: str, log: str) -> int:
    """A second node on the hub at ``url``: connect now, read a monotonic time (s) from stdin,
    act from then on until SIGTERM (at most 30 s); then write every frame it sent to ``log``
    (monotonic s,id,data hex)."""
    sys.path.insert(0, str(ROOT))
    from canlib import Rogue

    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    rogue = Rogue({"interface": "remote", "channel": url, "bitrate": 1_000_000}, kind)
    print(f"rogue {kind}: connected to {url}", flush=True)
    line = sys.stdin.readline()
    if line.strip():
        done.wait(max(0.0, float(line) - time.monotonic()))
    else:
        done.set()  # the trial ended before it told us when
    if not done.is_set():
        rogue.start()
        print(f"rogue {kind}: acting from monotonic {time.monotonic():.6f} s", flush=True)
        done.wait(30.0)
    rogue.close()
    with open(log, "w") as f:
        for t, i, data in rogue.sent:
            f.write(f"{t:.6f},{i:03X},{data.hex(' ').upper()}\n")
    print(f"rogue {kind}: {len(rogue.sent)} frames sent, {rogue.errors} errors", flush=True)
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "rogue":
        sys.exit(rogue_main(*sys.argv[2:]))
    print(__doc__.split("\n\n")[1], file=sys.stderr)
    sys.exit(2)
