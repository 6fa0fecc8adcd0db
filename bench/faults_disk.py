"""The fault bench's "a full disk" (issue 22, item 7), a kind with its own trial (bench_faults.py
imports :data:`KINDS`): ``amsipd run --out DIR`` with DIR on a real tmpfs of 256 kB to 1 MB (the
size drawn per trial) that the run's MCAP file and log.csv fill within seconds, the daemon in its
own process group as systemd runs it, ``--duration 15``, the supervisor's optimizer and camera
bounds at 2 s (:data:`SHARED_MACHINE`).

The fault is the first failed write (the earliest "at monotonic T s" of the daemon's
"output stopped" lines; the bench also watches the file system's free blocks every 5 ms,
``disk_full_at``); the detection is the daemon's first such line ("(detected at monotonic T
s)"). Criteria, beside bench_faults' own (exit code 1, detection within 0.5 s, nothing left, no
traceback): at most one log line per output that stops (run.mcap, log.csv, the report at the
end; a foxglove-sdk "error logging message" line counts for run.mcap), and the arm went on (the
simulated arm's command log, kept on the ordinary disk as the bench's instrument: commands up to
the end of --duration, no stop before it). ``fault_to_exit_s`` includes the rest of the run.

Needs the right to mount (root here): where ``mount`` is refused, the trial reports an error
rather than a result (the unit tests inject a writer instead: tests/daemon/test_full_disk.py).
"""

from __future__ import annotations

import os
import random
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from faultlib import alive, children_of, dt, end_group, free_port, notify_socket, shm_names, shm_orphans, wait_or_kill, wait_ready

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "planar4_sim.yaml"
DURATION_S = 15.0
SIZES_KB = (256, 512, 768, 1024)
# this kind is about the disk: on this shared 2-core machine the other sessions' load stalled the
# optimizer past the shipped 0.3 s (exit 4 in a first run's trial), and 15 s runs meet more of it
SHARED_MACHINE = ("supervisor.optimizer_s=2.0", "supervisor.camera_s=2.0")
READY_S = 300.0  # a cold numba cache compiles before READY, slower under load
FAILED = re.compile(r"output stopped: .*? at monotonic ([0-9.]+) s: ")  # the failed write's time
DETECTED = re.compile(r"output stopped: .*\(detected at monotonic ([0-9.]+) s\)")


def mount_tmpfs(path: Path, size_kb: int) -> str | None:
    """Mount a tmpfs of ``size_kb`` at ``path``; why not (None: mounted)."""
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)],
                       capture_output=True, text=True)
    return None if r.returncode == 0 else (r.stderr.strip() or f"mount exited {r.returncode}")


def watch_free(path: Path, stop: threading.Event, out: dict) -> None:
    """The monotonic time the file system at ``path`` first had no free block."""
    while not stop.is_set():
        try:
            if os.statvfs(path).f_bavail == 0:
                out["full_at"] = time.monotonic()
                return
        except OSError:
            return
        time.sleep(0.005)


def output_lines(text: str) -> dict[str, int]:
    """Log lines about each output that stopped (or the SDK's own error lines, for run.mcap)."""
    lines = text.splitlines()
    return {"run.mcap": sum(("run.mcap" in ln and "output stopped" in ln) or "McapError" in ln
                            or "error logging message" in ln for ln in lines),
            # the run's own log.csv, and each job's record (DIR/jobs/<id>/log.csv: the scene's
            # path is job j0001), one line per file that stopped
            "log.csv": sum("/run/log.csv" in ln and "output stopped" in ln for ln in lines),
            "jobs/j0001/log.csv": sum("/jobs/j0001/log.csv" in ln and "output stopped" in ln
                                      for ln in lines),
            "report": sum("the report at the end is incomplete" in ln for ln in lines)}


def commands(log: Path) -> list[tuple[float, str]]:
    out = []
    for line in log.read_text().splitlines() if log.exists() else []:
        t, kind, _ = line.split(",")
        out.append((float(t), kind))
    return out


def trial(kind: str, rng: random.Random) -> dict:
    size_kb = rng.choice(SIZES_KB)
    with tempfile.TemporaryDirectory(prefix="amsipd-disk-") as tmp:
        tmp = Path(tmp)
        mnt = tmp / "disk"
        mnt.mkdir()
        why = mount_tmpfs(mnt, size_kb)
        if why is not None:
            return {"kind": kind, "error": f"cannot mount a tmpfs ({why}): this kind needs root"}
        sock = notify_socket(tmp / "notify")
        log, err_file = tmp / "commands.csv", tmp / "stderr.txt"
        sets = [f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", f"driver.config.command_log={log}",
                *SHARED_MACHINE]
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify"), PYTHONUNBUFFERED="1")
        shm_before = shm_names()
        watch_stop, full = threading.Event(), {}
        watcher = threading.Thread(target=watch_free, args=(mnt, watch_stop, full), daemon=True)
        watcher.start()
        with open(err_file, "w") as err:
            cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
                   "--duration", f"{DURATION_S:g}", "--out", str(mnt / "run"),
                   *sum((["--set", s] for s in sets), [])]
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT,
                                    start_new_session=True)
        try:
            t_ready = wait_ready(sock, proc, READY_S)
            if t_ready is None:
                return {"kind": kind, "error": "no READY", "stderr": err_file.read_text()[-2000:]}
            kids = children_of(proc.pid)
            rc = wait_or_kill(proc, DURATION_S + 60.0)
            t_exit = time.monotonic()
            text = err_file.read_text()
            failed = [float(m.group(1)) for m in FAILED.finditer(text)]
            detected = [float(m.group(1)) for m in DETECTED.finditer(text)]
            t_fault = min(failed) if failed else None
            t_detect = min(detected) if detected else None
            t_end = t_ready + DURATION_S
            cmds = commands(log)
            stops = [t for t, k in cmds if k != "write"]
            writes = [t for t, k in cmds if k == "write"]
            went_on = bool(writes) and writes[-1] >= t_end - 0.2 and \
                not (stops and stops[0] < t_end - 0.2) and "stopping the arm" not in text
            time.sleep(0.5)
            left_procs = [p for p in kids if alive(p)]
            left_shm = sorted(shm_orphans() - shm_before)
            return {"kind": kind, "exit_code": rc, "expected_code": 1, "tmpfs_kb": size_kb,
                    "fault_to_detection_s": dt(t_fault, t_detect),
                    "detection_to_zero_s": None,  # the arm goes on: no zero command for this
                    "fault_to_exit_s": dt(t_fault, t_exit),
                    "ready_to_fault_s": dt(t_ready, t_fault),
                    "disk_full_to_failed_write_s": dt(full.get("full_at"), t_fault),
                    "end_to_exit_s": dt(t_end, t_exit),
                    "output_lines": output_lines(text), "arm_went_on": went_on,
                    "first_stop_after_end_s": dt(t_end, stops[0]) if stops else None,
                    "left_processes": left_procs, "left_shm": left_shm,
                    "traceback": "Traceback" in text or "KeyboardInterrupt" in text}
        finally:
            watch_stop.set()
            end_group(proc)
            sock.close()
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


KINDS = {"a full disk": dict(code=1, trial=trial)}
