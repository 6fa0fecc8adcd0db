"""The common header of every bench's JSON report, and where the report goes.

Every bench calls it the same way::

    run = reportlib.start()                        # first thing in main(): time and load
    ...
    report = run.finish(report, probe=probe_out)   # the header added as report["header"]
    reportlib.write(report, args.report)           # --report FILE.json (reportlib.add_argument)

The header says what made the figures: the bench, the command, the commit (and whether the
tree had changes), the date, the machine (CPUs and their model, the kernel, Python, numpy,
numba), the load average before and after, and the machine probe's figures where the bench ran
one (``bench/probe.py``). ``bench/report.py`` renders ``docs/benchmarks.md`` from reports that
carry it.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = "amsipd.bench/1"


def _git(*args: str, root: Path = ROOT) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def commit_of(root: Path) -> str | None:
    """The commit checked out at ``root`` (for a bench that runs the daemon of another
    checkout)."""
    return _git("rev-parse", "--short=12", "HEAD", root=Path(root))


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def _version(module: str) -> str | None:
    mod = sys.modules.get(module)
    if mod is None:
        try:
            mod = __import__(module)
        except ImportError:
            return None
    return getattr(mod, "__version__", None)


def machine() -> dict:
    """What the figures were measured on."""
    return {"hostname": platform.node(), "cpus": os.cpu_count(), "cpu_model": _cpu_model(),
            "kernel": platform.release(), "python": platform.python_version(),
            "numpy": _version("numpy"), "numba": _version("numba")}


def probe_summary(probe: dict | None) -> dict | None:
    """The machine probe's figures (``bench/probe.py``'s output) for the header: its lateness
    p50 / p99 / max and its stalls of 2 ms or more."""
    if not probe:
        return None
    if "events" not in probe:  # already summarised by the bench (the worst of its runs)
        return probe
    events = probe.get("events") or []
    return {"cycles": probe.get("cycles"), "lateness_p50_ms": probe.get("lateness_p50_ms"),
            "lateness_p99_ms": probe.get("lateness_p99_ms"),
            "lateness_max_ms": probe.get("lateness_max_ms"),
            "stalls_ge_2ms": sum(1 for e in events if e[1] >= 2.0),
            "scheduler": probe.get("scheduler")}


def worst_probe(probes: list[dict]) -> dict | None:
    """For a bench of several runs, each beside its own probe: the worst p99 and max of them
    (a run's probe as ``bench/probe.py`` gives it, or summarised as ``p99_ms`` / ``max_ms``)."""
    probes = [p for p in probes if p]
    if not probes:
        return None
    pick = {k: [p.get(k, p.get(k.replace("lateness_", ""))) for p in probes]
            for k in ("lateness_p99_ms", "lateness_max_ms")}
    return {k: max((v for v in vs if v is not None), default=None) for k, vs in pick.items()} | {
        "of": "the runs' worst"}


def command(argv: list[str] | None = None) -> str:
    """The command line that made the report, as a reader would type it from the repository."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]).resolve() if argv else Path("?")
    try:
        script_text = script.relative_to(ROOT).as_posix()
    except ValueError:
        script_text = argv[0] if argv else "?"
    return shlex.join(["python", script_text, *argv[1:]])


class Run:
    """One bench run: its start (time and load), then its report with the header."""

    def __init__(self, bench: str | None = None, argv: list[str] | None = None):
        self.argv = list(sys.argv if argv is None else argv)
        self.bench = bench or Path(self.argv[0]).stem
        self.t0 = time.time()
        self.load_before = list(os.getloadavg())
        # the tree as the bench found it (what it writes itself, a figure or its report, is no
        # change of the code that made the figures)
        status = _git("status", "--porcelain", "--untracked-files=no")
        self.dirty = bool(status) if status is not None else None

    def header(self, probe: dict | None = None) -> dict:
        return {
            "schema": SCHEMA,
            "bench": self.bench,
            "command": command(self.argv),
            "commit": _git("rev-parse", "--short=12", "HEAD"),
            "dirty": self.dirty,
            "date": datetime.fromtimestamp(self.t0, timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "seconds": round(time.time() - self.t0, 1),
            "machine": machine(),
            "load_average": {"before": self.load_before, "after": list(os.getloadavg())},
            "probe": probe_summary(probe),
        }

    def finish(self, report: dict, probe: dict | None = None) -> dict:
        """``report`` with the header first."""
        return {"header": self.header(probe), **{k: v for k, v in report.items() if k != "header"}}


def start(bench: str | None = None, argv: list[str] | None = None) -> Run:
    return Run(bench, argv)


def add_argument(ap, flag: str = "--report") -> None:
    ap.add_argument(flag, type=Path, metavar="FILE.json", default=None,
                    help="also write the JSON report, with the common header, to this file "
                         "(docs/bench/NAME.json is what docs/benchmarks.md is rendered from)")


def _plain(o):
    item = getattr(o, "item", None)  # numpy scalars
    return item() if callable(item) else str(o)


def dumps(report: dict, indent: int | None = None) -> str:
    return json.dumps(report, indent=indent, default=_plain)


def write(report: dict, path: Path | None) -> None:
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(report, indent=1) + "\n")
