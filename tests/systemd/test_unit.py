"""The systemd unit a lab installs (config/amsipd@.service): the template rendered for an instance
holds the hardening docs/install.md promises, systemd's own tools accept it, and the daemon still
works inside the sandbox the unit builds, as a user with no privilege but the real-time grant.

This machine runs systemd's tools but is no booted systemd host, so the sandbox is built here
the way the unit asks for it, from the rendered unit's own lines: a private mount namespace with
the whole file system read-only but the unit's State/Cache/LogsDirectory (ProtectSystem=strict;
/tmp and /dev/shm read-only too, stricter than PrivateTmp), /root and /home hidden
(ProtectHome=), a network namespace with the loopback only (IPAddressAllow=localhost, stricter),
then nice, rlimits, uid 65534 with the unit's groups, no_new_privs, an empty capability bounding
set, the umask, the environment and working directory, and the system call filter
(SystemCallFilter= expanded by systemd-analyze, RestrictAddressFamilies=) loaded with libseccomp.
"""

from __future__ import annotations

import errno
import grp
import json
import os
import re
import resource
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import yaml

from faultlib import kind_of

from helpers import ROOT

pytestmark = pytest.mark.integration  # every test here runs the daemon or its unit

TEMPLATE = ROOT / "config" / "amsipd@.service"
INSTANCE = "pa10"
VENV_AMSIPD = Path(sys.executable).parent / "amsipd"
SECCOMP_EXEC = ROOT / "tests" / "helpers" / "seccomp_exec.py"
NOBODY = 65534
MAX_EXPOSURE = 2.5  # the acceptance of issue 13
COLD_COMPILE_S = 30  # numba's cold compile of every kernel (docs/daemon.md, "Real-time measures")

# systemd's directories for a system unit (systemd.unit(5), "Specifiers")
SYSTEM_DIRS = {"C": "/var/cache", "S": "/var/lib", "L": "/var/log", "t": "/run", "E": "/etc"}
DIRECTORY_SETTINGS = {"StateDirectory": "S", "CacheDirectory": "C", "LogsDirectory": "L",
                      "RuntimeDirectory": "t"}
FAMILIES = {"AF_UNIX": socket.AF_UNIX, "AF_INET": socket.AF_INET, "AF_INET6": socket.AF_INET6,
            "AF_NETLINK": socket.AF_NETLINK, "AF_CAN": getattr(socket, "AF_CAN", 29),
            "AF_PACKET": getattr(socket, "AF_PACKET", 17)}


# --------------------------------------------------------------------------- the unit as systemd reads it

def render(text: str, instance: str, dirs: dict[str, str] | None = None) -> str:
    """The template's text with the specifiers resolved as systemd resolves them for
    ``amsipd@INSTANCE.service``; comments are left alone. An unknown specifier is an error."""
    values = {"i": instance, "I": instance, "n": f"amsipd@{instance}.service",
              "N": f"amsipd@{instance}", "p": "amsipd", "P": "amsipd", "%": "%",
              **SYSTEM_DIRS, **(dirs or {})}

    def one(m):
        if m.group(1) not in values:
            raise ValueError(f"specifier %{m.group(1)} is not resolved by this test")
        return values[m.group(1)]

    out = []
    for line in text.splitlines():
        out.append(line if line.lstrip().startswith(("#", ";")) else re.sub(r"%(.)", one, line))
    return "\n".join(out) + "\n"


def parse(text: str) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> the values in order (an empty assignment resets the list, as systemd
    does for list settings, and is kept as "")."""
    units: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in text.replace("\\\n", " ").splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = units.setdefault(line.strip("[]"), {})
            continue
        key, _, value = line.partition("=")
        value = value.strip()
        vals = section.setdefault(key.strip(), [])
        if value == "":
            vals.clear()
        vals.append(value)
    return units


def one(svc: dict[str, list[str]], key: str) -> str:
    assert key in svc, f"{key}= is missing from the unit"
    return svc[key][-1]


def seconds(value: str) -> float:
    units = {"ms": 1e-3, "s": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0}
    total = 0.0
    for num, unit in re.findall(r"([\d.]+)\s*([a-z]*)", value):
        total += float(num) * units[unit or "s"]
    return total


def exec_line(value: str) -> list[str]:
    """An Exec*= value as argv, its systemd prefixes (-, @, :, +, !) taken off."""
    argv = value.split()
    argv[0] = argv[0].lstrip("-@:+!")
    return argv


def shipped_daemon_configs() -> list[dict]:
    out = []
    for f in sorted((ROOT / "config").glob("*.yaml")):
        data = yaml.safe_load(f.read_text())
        if isinstance(data, dict) and "robot_id" in data:
            out.append(data)
    return out


def syscall_groups() -> dict[str, list[str]]:
    """Every @group systemd knows, with its members (names or @groups), from systemd-analyze."""
    out = subprocess.run(["systemd-analyze", "syscall-filter", "--no-pager"], capture_output=True,
                         text=True, check=True).stdout
    groups: dict[str, list[str]] = {}
    current = None
    for line in out.splitlines():
        if line.startswith("@"):
            current = groups.setdefault(line.strip(), [])
        elif current is not None and line.strip() and not line.strip().startswith("#"):
            current.append(line.strip())
    return groups


def allowed_syscalls(svc: dict[str, list[str]]) -> set[str]:
    """SystemCallFilter= as systemd applies it: the first line is an allow list (asserted), the
    next lines add names or, with ~, take them away."""
    groups = syscall_groups()

    def expand(name: str) -> set[str]:
        if name.startswith("@"):
            return set().union(*(expand(m) for m in groups[name]))
        return {name}

    lines = svc["SystemCallFilter"]
    assert not lines[0].startswith("~"), "SystemCallFilter= must start with an allow list"
    allowed: set[str] = set()
    for line in lines:
        deny = line.startswith("~")
        names = set().union(*(expand(n) for n in line.lstrip("~").split()))
        allowed = allowed - names if deny else allowed | names
    return allowed


def rendered_service(dirs: dict[str, str] | None = None) -> dict[str, list[str]]:
    return parse(render(TEMPLATE.read_text(), INSTANCE, dirs))["Service"]


# --------------------------------------------------------------------------- test 1: the template

@pytest.mark.alongside  # no daemon: the unit file rendered and read
def test_template_rendered_for_an_instance_holds_the_hardening(tmp_path):
    text = render(TEMPLATE.read_text(), INSTANCE)
    assert "%" not in "".join(l for l in text.splitlines() if not l.lstrip().startswith("#"))
    unit = parse(text)
    svc = unit["Service"]
    conf = f"/etc/amsipd/{INSTANCE}.yaml"

    # the service as the daemon needs it (docs/daemon.md, "systemd")
    assert one(svc, "Type") == "notify" and one(svc, "NotifyAccess") == "main"
    pre = [exec_line(v) for v in svc["ExecStartPre"]]
    assert pre[0][1:] == ["check-config", conf], "a bad file must fail the start first"
    assert ["warm-up", "--config", conf] in [p[1:] for p in pre]
    assert exec_line(one(svc, "ExecStart"))[1:] == ["run", "--config", conf]
    assert {Path(p[0]).name for p in pre} | {Path(exec_line(one(svc, "ExecStart"))[0]).name} == {"amsipd"}
    assert "-HUP" in one(svc, "ExecReload") and "$MAINPID" in one(svc, "ExecReload")
    assert one(svc, "KillMode") == "mixed" and one(svc, "KillSignal") == "SIGTERM"
    assert 0 < seconds(one(svc, "WatchdogSec")) <= 10
    assert 1 <= seconds(one(svc, "TimeoutStopSec")) <= 30
    assert seconds(one(svc, "TimeoutStartSec")) >= 3 * COLD_COMPILE_S

    # real time from the limits, no capability; SCHED_FIFO not refused
    prios = [c.get("realtime", {}).get("sched_fifo_priority", 0) for c in shipped_daemon_configs()]
    assert prios and int(one(svc, "LimitRTPRIO")) >= max(prios) > 0
    assert one(svc, "LimitMEMLOCK") == "infinity"
    assert one(svc, "RestrictRealtime") == "no"
    assert one(svc, "CapabilityBoundingSet") == "" and one(svc, "AmbientCapabilities") == ""
    assert one(svc, "NoNewPrivileges") == "yes"
    assert one(svc, "MemoryDenyWriteExecute") == "no"  # numba makes its machine code executable

    # who, and what it may write
    assert svc.get("DynamicUser", ["no"])[-1] == "yes" or svc.get("User", ["root"])[-1] not in ("root", "0")
    assert "video" in one(svc, "SupplementaryGroups").split()
    assert one(svc, "ProtectSystem") == "strict" and one(svc, "ProtectHome") == "yes"
    assert one(svc, "PrivateTmp") == "yes" and one(svc, "UMask") == "0077"
    for key in ("StateDirectory", "CacheDirectory", "LogsDirectory"):
        assert one(svc, key) == f"amsipd/{INSTANCE}"
    env = dict(e.split("=", 1) for line in svc["Environment"] for e in line.split())
    cache = Path("/var/cache") / one(svc, "CacheDirectory")
    assert cache in Path(env["NUMBA_CACHE_DIR"]).parents, "numba's cache must be writable"
    assert one(svc, "WorkingDirectory") == "/etc/amsipd"
    for key in ("ProtectKernelTunables", "ProtectKernelModules", "ProtectKernelLogs",
                "ProtectControlGroups", "ProtectClock", "ProtectHostname", "LockPersonality",
                "RestrictNamespaces", "PrivateMounts"):
        assert one(svc, key) == "yes", key

    # the network: the loopback telemetry and the CAN bus only
    assert set(one(svc, "RestrictAddressFamilies").split()) == {
        "AF_UNIX", "AF_INET", "AF_INET6", "AF_CAN", "AF_NETLINK"}
    assert one(svc, "IPAddressDeny") == "any" and one(svc, "IPAddressAllow") == "localhost"

    # system calls: a service's set, with what SCHED_FIFO, the optimizer's memfd and its
    # parent-death signal, mlockall need, and nothing privileged
    assert svc["SystemCallFilter"][0] == "@system-service"
    allowed = allowed_syscalls(svc)
    for call in ("sched_setscheduler", "memfd_create", "prctl", "mlockall", "pipe2", "mmap",
                 "clone3", "execve", "socket", "kill", "getrandom"):
        assert call in allowed, call
    for call in ("setuid", "mount", "reboot", "init_module", "ptrace", "swapon", "settimeofday"):
        assert call not in allowed, call
    assert one(svc, "SystemCallArchitectures") == "native"


def systemd_analyze() -> str:
    path = shutil.which("systemd-analyze")
    if path is None:
        pytest.skip("systemd-analyze is not installed here")
    return path


def instance_file(tmp_path: Path) -> Path:
    """The instance as systemd would load it, with this venv's amsipd in place of /opt's (the
    tools check that the executables exist)."""
    text = TEMPLATE.read_text().replace("/opt/amsipd/bin/amsipd", str(VENV_AMSIPD))
    p = tmp_path / f"amsipd@{INSTANCE}.service"
    p.write_text(text)
    return p


@pytest.mark.alongside  # no daemon: systemd-analyze on the unit file
def test_systemd_verify_and_security_accept_the_unit(tmp_path):
    tool = systemd_analyze()
    unit = instance_file(tmp_path)
    r = subprocess.run([tool, "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", r.stdout + r.stderr
    r = subprocess.run([tool, "security", "--offline=yes", "--no-pager", str(unit)],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: ([\d.]+)", r.stdout)
    assert m, r.stdout[-2000:] + r.stderr
    assert float(m.group(1)) <= MAX_EXPOSURE, r.stdout


# --------------------------------------------------------------------------- test 2: the daemon in the sandbox

SANDBOX_SH = r"""
set -e
base=$1; shift
rw=""; while [ "$1" != "--" ]; do rw="$rw $1"; shift; done; shift
mount --make-rprivate /
ip link set lo up
for d in $rw; do mount --bind "$d" "$d"; done
hide() {  # ProtectHome=: an empty, read-only directory over $1, $2 (the interpreter) kept
    [ -d "$1" ] || return 0
    if [ -n "$2" ]; then mkdir -p "$base/hold"; mount --bind "$2" "$base/hold"; fi
    mount -t tmpfs -o mode=0755 tmpfs "$1"
    if [ -n "$2" ]; then
        mkdir -p "$2"; mount --move "$base/hold" "$2"; mount -o remount,bind,ro "$2"
    fi
    mount -o remount,ro "$1"
}
hide /root "$KEEP_ROOT"
hide /home "$KEEP_HOME"
mount -o remount,bind,ro /
mount -o remount,bind,ro /dev/shm
umask "$UNIT_UMASK"
cd "$UNIT_CWD"
exec "$@"
"""


class NotifyListener:
    """The notify socket, with the sender's credentials of each datagram (SO_PASSCRED), as
    systemd checks NotifyAccess=main."""

    def __init__(self, path: Path):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        self.sock.bind(str(path))
        os.chmod(path, 0o777)
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, int, int, str]] = []  # (time, pid, uid, line)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _loop(self):
        size = socket.CMSG_SPACE(struct.calcsize("3i"))
        while not self._stop.is_set():
            try:
                data, anc, _, _ = self.sock.recvmsg(4096, size)
            except socket.timeout:
                continue
            except OSError:
                return
            pid = uid = -1
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    pid, uid, _gid = struct.unpack("3i", payload[:12])
            for line in data.decode().splitlines():
                self.messages.append((time.monotonic(), pid, uid, line))

    def first(self, prefix: str) -> tuple[float, int, int, str] | None:
        return next((m for m in self.messages if m[3].startswith(prefix)), None)

    def close(self):
        self._stop.set()
        self._t.join(1)
        self.sock.close()


def can_raise_rtprio(prio: int) -> str | None:
    """Why RLIMIT_RTPRIO cannot be raised to ``prio`` here (None: it can)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if hard != resource.RLIM_INFINITY and hard >= prio:
        return None
    r = subprocess.run(["prlimit", f"--rtprio={prio}:{prio}", "true"], capture_output=True,
                       text=True)
    if r.returncode == 0:
        return None
    return (f"RLIMIT_RTPRIO cannot be raised to {prio} here (hard limit {hard}, and "
            f"CAP_SYS_RESOURCE is not in this sandbox's bounding set: {r.stderr.strip()}); on a "
            "systemd host PID 1 sets LimitRTPRIO= before it drops to the service's user")


def sandbox_problem() -> str | None:
    if os.geteuid() != 0:
        return "needs root: mount namespaces and a switch to an unprivileged user"
    for tool in ("unshare", "setpriv", "prlimit", "ip", "nice"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    r = subprocess.run(["unshare", "--mount", "--net", "--propagation", "private", "sh", "-c",
                        "mount -o remount,bind,ro / && ip link set lo up && setpriv "
                        f"--reuid={NOBODY} --regid={NOBODY} --clear-groups true"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return f"no private mount/network namespace or no user switch here: {r.stderr.strip()}"
    return None


def under(path: Path, top: str) -> bool:
    return path == Path(top) or Path(top) in path.parents


def keep_interpreter(top: str) -> str:
    """The interpreter's real prefix when it lives under /root or /home (pyenv here): the venv
    links to it, so it must stay readable. A lab's venv comes from a Python outside both."""
    real = Path(os.path.realpath(sys.base_prefix))
    return str(real) if under(real, top) else ""


def seed_numba_cache(cache_dir: Path) -> None:
    """Copy the kernels this test process has compiled (amsipd.core.jit.CACHE_DIR: the
    fingerprint of the kernel sources under the tests' own cache) into NUMBA_CACHE_DIR under the
    same name, where the unit's daemon looks for them, so that its warm-up does not compile for
    30 s. (This copied from next to the sources, where the cache no longer is: the warm-up
    compiled every time.) Should the layout change, the warm-up compiles: slower, not wrong."""
    from amsipd.core import jit

    if jit.CACHE_DIR is None or not Path(jit.CACHE_DIR).is_dir():
        return
    shutil.copytree(jit.CACHE_DIR, cache_dir / Path(jit.CACHE_DIR).name, dirs_exist_ok=True)


def threads_sched(pid: int) -> list[tuple[int, int]]:
    """(policy, rt_priority) of every thread of ``pid`` (/proc/PID/task/TID/stat, fields 41, 40)."""
    out = []
    for t in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = t.joinpath("stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out.append((int(fields[38]), int(fields[37])))
    return out


def status_field(pid: int, key: str) -> str:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return line.split(":", 1)[1].strip()
    raise KeyError(key)


def children(pid: int) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int(p.joinpath("stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p.name))
            except OSError:
                pass
    return out


class Sandbox:
    """The rendered unit's sandbox under BASE: /etc/amsipd, /var/{lib,cache,log} there."""

    def __init__(self, base: Path, grant: str):
        self.base = base
        self.dirs = {k: str(base / v.lstrip("/")) for k, v in SYSTEM_DIRS.items()}
        self.svc = rendered_service(self.dirs)
        self.etc = base / "etc" / "amsipd"
        self.grant = grant
        self.rw = []
        for key, spec in DIRECTORY_SETTINGS.items():
            for value in self.svc.get(key, []):
                for d in value.split():
                    p = Path(self.dirs[spec]) / d
                    p.mkdir(parents=True, exist_ok=True)
                    for q in [p, *p.parents]:
                        if q == Path(self.dirs[spec]):
                            break
                        os.chown(q, NOBODY, NOBODY)
                    self.rw.append(str(p))
        self.filter = base / "filter.json"
        allowed = sorted(allowed_syscalls(self.svc))
        families = [FAMILIES[f] for f in one(self.svc, "RestrictAddressFamilies").split()]
        errno_name = self.svc.get("SystemCallErrorNumber", ["EPERM"])[-1]
        self.filter.write_text(json.dumps({"allow": allowed, "families": families,
                                           "errno": getattr(errno, errno_name)}))
        self.env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8", "HOME": "/",
                    "PYTHONUNBUFFERED": "1"}
        self.env.update({k: v for k, v in os.environ.items() if k.startswith("OPENBLAS_")})
        for line in self.svc.get("Environment", []):
            self.env.update(e.split("=", 1) for e in line.split())

    def path(self, arg: str) -> str:
        """/opt's amsipd is this venv's; /etc/amsipd is BASE's."""
        if arg == "/opt/amsipd/bin/amsipd":
            return str(VENV_AMSIPD)
        return re.sub(r"^/etc/amsipd", str(self.etc), arg)

    def argv(self, value: str) -> list[str]:
        cmd = [self.path(a) for a in exec_line(value)]
        svc = self.svc
        caps = "-all,+sys_nice" if self.grant == "cap_sys_nice" else "-all"
        for key in ("CapabilityBoundingSet", "AmbientCapabilities"):
            assert one(svc, key) == "", "the sandbox here gives no capability the unit keeps"
        groups = []
        for g in one(svc, "SupplementaryGroups").split():
            try:
                groups.append(str(grp.getgrnam(g).gr_gid))
            except KeyError:
                pass
        limits = []
        if self.grant == "rlimit":
            rt = one(svc, "LimitRTPRIO")
            mem = one(svc, "LimitMEMLOCK").replace("infinity", "unlimited")
            limits = ["prlimit", f"--rtprio={rt}:{rt}", f"--memlock={mem}:{mem}", "--"]
        assert one(svc, "NoNewPrivileges") == "yes"
        user = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}",
                f"--groups={','.join(groups)}" if groups else "--clear-groups", "--no-new-privs",
                f"--bounding-set={caps}", f"--inh-caps={caps}", f"--ambient-caps={caps}"]
        return (["unshare", "--mount", "--net", "--propagation", "private", "sh", "-c",
                 SANDBOX_SH, "sandbox", str(self.base), *self.rw, "--",
                 "nice", "-n", one(svc, "Nice"), *limits, *user,
                 sys.executable, str(SECCOMP_EXEC), str(self.filter), "--", *cmd])

    def popen_env(self, extra: dict[str, str]) -> dict[str, str]:
        return {**self.env, **extra, "UNIT_UMASK": one(self.svc, "UMask"),
                "UNIT_CWD": self.path(one(self.svc, "WorkingDirectory")),
                "KEEP_ROOT": keep_interpreter("/root"), "KEEP_HOME": keep_interpreter("/home")}


@pytest.fixture
def sandbox_base():
    base = Path(tempfile.mkdtemp(prefix="amsipd-unit-"))
    base.chmod(0o755)  # the unprivileged user walks through it
    try:
        yield base
    finally:
        shutil.rmtree(base, ignore_errors=True)


@pytest.mark.untimed  # who it runs as and what it holds, READY, a reload, the stop: no cycle timing
@pytest.mark.parametrize("grant", ["rlimit", "cap_sys_nice"])
def test_daemon_as_unprivileged_user_in_the_units_sandbox_gets_sched_fifo(grant, sandbox_base):
    """``rlimit`` is the unit's own grant (LimitRTPRIO=, no capability). ``cap_sys_nice`` is the
    stand-in where RLIMIT_RTPRIO cannot be raised (this machine): the same sandbox with ambient
    CAP_SYS_NICE instead, so that everything else about running unprivileged is still checked."""
    why = sandbox_problem()
    if why:
        pytest.skip(why)
    box = Sandbox(sandbox_base, grant)
    cfg = yaml.safe_load((ROOT / "config" / "planar4_sim.yaml").read_text())
    prio = cfg["realtime"]["sched_fifo_priority"]
    rtprio = int(one(box.svc, "LimitRTPRIO"))
    if grant == "rlimit" and (why := can_raise_rtprio(rtprio)):
        pytest.skip(why)

    # /etc/amsipd/pa10.yaml with names resolved from /etc/amsipd/config (docs/install.md, "The service")
    state = Path(box.dirs["S"]) / one(box.svc, "StateDirectory")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    cfg["driver"]["config"]["command_log"] = str(state / "commands.csv")
    box.etc.joinpath("config").mkdir(parents=True)
    for sub in ("scenes", "robots"):
        shutil.copytree(ROOT / "config" / sub, box.etc / "config" / sub)
    box.etc.joinpath(f"{INSTANCE}.yaml").write_text(yaml.safe_dump(cfg))
    numba_cache = box.env.get("NUMBA_CACHE_DIR")
    if numba_cache:
        seed_numba_cache(Path(numba_cache))
    subprocess.run(["chown", "-R", f"{NOBODY}:{NOBODY}", box.dirs["C"] + "/amsipd"], check=True)
    shm_before = sorted(os.listdir("/dev/shm"))
    notify = NotifyListener(sandbox_base / "notify")
    env = box.popen_env({"NOTIFY_SOCKET": str(sandbox_base / "notify"),
                         "WATCHDOG_USEC": str(int(seconds(one(box.svc, "WatchdogSec")) * 1e6))})
    proc = None
    try:
        for pre in box.svc["ExecStartPre"]:  # check-config, warm-up: as the daemon runs
            r = subprocess.run(box.argv(pre), env=env, capture_output=True, text=True,
                               timeout=3 * COLD_COMPILE_S)
            assert r.returncode == 0, f"{pre}: exit {r.returncode}\n{r.stdout}{r.stderr}"
            if " warm-up " in pre and numba_cache:  # the kernels go to the unit's cache directory
                assert f"(cache: {Path(numba_cache)}/amsipd-" in r.stdout, r.stdout

        proc = subprocess.Popen(box.argv(one(box.svc, "ExecStart")), env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        err: list[str] = []
        reader = threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True)
        reader.start()
        t_end = time.monotonic() + 3 * COLD_COMPILE_S
        while notify.first("READY=1") is None and proc.poll() is None and time.monotonic() < t_end:
            time.sleep(0.05)
        ready = notify.first("READY=1")
        assert ready is not None, f"no READY=1 (exit {proc.poll()}):\n{''.join(err)}"
        pid = proc.pid  # every step of the chain execs: this is the daemon
        assert ready[1] == pid and ready[2] == NOBODY, "READY=1 must come from the main process"

        # who it is and what it holds
        assert status_field(pid, "Uid").split() == [str(NOBODY)] * 4
        assert status_field(pid, "NoNewPrivs") == "1"
        assert status_field(pid, "Seccomp") == "2"  # a filter is loaded
        cap_eff = int(status_field(pid, "CapEff"), 16)
        assert cap_eff == (0 if grant == "rlimit" else 1 << 23), f"CapEff {cap_eff:#x}"
        limits = Path(f"/proc/{pid}/limits").read_text()
        rt_limit = int(re.search(r"Max realtime priority\s+(\d+)", limits).group(1))
        if grant == "rlimit":
            assert rt_limit == rtprio

        # the control process's control thread at its priority and its inbox thread two below;
        # in the daemon the frame loop one below and the telemetry thread three below (they
        # start just after READY), the rest normal
        kids = {kind_of(k): k for k in children(pid)}
        assert set(kids) == {"control", "optimizer"}, kids
        want = {pid: [prio - 3, prio - 1], kids["control"]: [prio - 2, prio]}
        t_end = time.monotonic() + 5
        while True:
            fifo = {p: sorted(pr for pol, pr in threads_sched(p) if pol == os.SCHED_FIFO) for p in want}
            if fifo == want or time.monotonic() > t_end:
                break
            time.sleep(0.05)
        assert fifo == want, f"SCHED_FIFO threads {fifo}\n{''.join(err)}"
        assert f"control thread runs SCHED_FIFO priority {prio}" in "".join(err)

        # the children share the daemon's anonymous memfds, nothing in /dev/shm
        memfd = [l.split()[4] for l in Path(f"/proc/{pid}/maps").read_text().splitlines()
                 if "/memfd:amsipd" in l]
        for kind, kid in kids.items():
            kid_memfd = [l.split()[4] for l in Path(f"/proc/{kid}/maps").read_text().splitlines()
                         if "/memfd:amsipd" in l]
            assert memfd and set(memfd) & set(kid_memfd), f"the {kind} process does not map a memfd"
            assert status_field(kid, "Uid").split()[0] == str(NOBODY)
        wd_t = ready[0] + 2 * seconds(one(box.svc, "WatchdogSec"))
        while time.monotonic() < wd_t and not any(
                m[3] == "WATCHDOG=1" and m[0] > ready[0] for m in notify.messages):
            time.sleep(0.05)
        assert any(m[3] == "WATCHDOG=1" and m[1] == pid for m in notify.messages)

        # a reload as systemctl reload sends it: the file read again, READY=1 again
        reload = one(box.svc, "ExecReload").replace("$MAINPID", str(pid))
        r = subprocess.run(box.argv(reload), env=env, capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, r.stderr
        t_end = time.monotonic() + 10
        while time.monotonic() < t_end and not any(
                m[3] == "READY=1" and m[0] > ready[0] for m in notify.messages):
            time.sleep(0.05)
        assert notify.first("RELOADING=1") is not None, "".join(err)
        assert [m for m in notify.messages if m[3] == "READY=1" and m[0] > ready[0]], "".join(err)

        # the stop as systemd sends it
        proc.send_signal(getattr(signal, one(box.svc, "KillSignal")))
        code = proc.wait(seconds(one(box.svc, "TimeoutStopSec")))
        reader.join(2)
        log = "".join(err)
        assert code == 0, log
        assert "Traceback" not in log and "not permitted" not in log, log
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5)
        notify.close()

    # it wrote inside its own directories only (everything else was read-only), with its umask
    assert sorted(os.listdir("/dev/shm")) == shm_before
    written = state / "commands.csv"
    assert written.stat().st_uid == NOBODY
    assert written.stat().st_mode & 0o777 == 0o666 & ~int(one(box.svc, "UMask"), 8)
    kinds = [line.split(",")[1] for line in written.read_text().splitlines()]
    assert "write" in kinds and "stop" in kinds[len(kinds) - kinds[::-1].index("write"):]
    assert numba_cache and any(Path(numba_cache).rglob("*.nbi")), "numba's cache not written"
