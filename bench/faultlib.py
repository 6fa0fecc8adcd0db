"""What the fault benches share: free ports, the processes and /dev/shm entries a run leaves, the
systemd notify socket, and the times read from the daemon's log and the simulated arm's
command log. Imported by ``bench_faults.py`` and by the kinds in ``faults_*.py``."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

DETECTED = re.compile(r"\(detected at monotonic ([0-9.]+) s\)")
INJECTED = re.compile(r"fault injection: .* at monotonic ([0-9.]+) s")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def children_of(pid: int) -> list[int]:
    """Every live process whose parent is ``pid``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    """Running (a zombie is gone for our purpose)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def shm_names() -> set[str]:
    try:
        return set(os.listdir("/dev/shm"))
    except FileNotFoundError:
        return set()


def shm_orphans() -> set[str]:
    """/dev/shm entries that no live process maps or holds open: what a process left behind.
    (The directory is shared with every other process on the machine.)"""
    names = shm_names()
    used = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            used.update(line.rsplit("/dev/shm/", 1)[1].strip() for line in
                        (d / "maps").read_text().splitlines() if "/dev/shm/" in line)
            used.update(os.readlink(f).rsplit("/dev/shm/", 1)[1] for f in (d / "fd").iterdir()
                        if "/dev/shm/" in os.readlink(f))
        except OSError:
            continue
    return {n for n in names if n not in used}


def notify_socket(path: Path) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(0.1)
    return s


def wait_ready(sock: socket.socket, proc: subprocess.Popen, timeout_s: float) -> float | None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and proc.poll() is None:
        try:
            if b"READY=1" in sock.recv(4096):
                return time.monotonic()
        except socket.timeout:
            continue
    return None


def first_stop(log: Path, after: float) -> float | None:
    for line in log.read_text().splitlines() if log.exists() else []:
        t, kind, _ = line.split(",")
        if kind == "stop" and float(t) >= after:
            return float(t)
    return None


def stamp(pattern, text: str) -> float | None:
    m = pattern.search(text)
    return float(m.group(1)) if m else None


def dt(a, b):
    return None if a is None or b is None else b - a


# the daemon's child processes: each runs ``python -m MODULE``
CHILD_MODULES = {"control": "amsipd.runtime.control_process",
                 "optimizer": "amsipd.runtime.optimizer_process",
                 "viewer": "amsipd.viz.viewer_process"}


def kind_of(pid: int) -> str:
    """"control", "optimizer" or "viewer": which of the daemon's child processes ``pid`` is, by
    its command line ("gone" when it is not there, "other" for anything else)."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return "gone"
    for kind, module in CHILD_MODULES.items():
        if module in cmd:
            return kind
    return "other"


def child_of_kind(pid: int, kind: str) -> int | None:
    """The daemon ``pid``'s child process of ``kind`` (None: it has none)."""
    kids = [k for k in children_of(pid) if kind_of(k) == kind]
    return kids[0] if kids else None


def wait_or_kill(proc: subprocess.Popen, timeout_s: float):
    """The daemon's exit code within ``timeout_s``; else its process group SIGKILLed and
    "hung (CODE)"."""
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return f"hung ({proc.wait(5.0)})"


def end_group(proc: subprocess.Popen) -> None:
    """At a trial's end: a daemon still running is SIGKILLed with its process group."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)
