"""The two commands on a fresh machine: ``git clone`` of a checkout, then ``make TARGET``
with an empty numba cache, timed from the clone to the end, with the CPU it took, the load
average before and after and the part each set-up step took.

    python bench/bench_fresh_clone.py --report docs/bench/bench_fresh_clone.json
    python bench/bench_fresh_clone.py --targets run,test-fast --report out/fresh.json

Each target gets a clone of its own (under ``--workdir``, removed afterwards unless ``--keep``)
and ``NUMBA_CACHE_DIR`` set to an empty folder inside it. The venv step installs from what pip
finds: its cache, as a user's second install would, where pip keeps one (the report says how
large the cache was before). The parts are read from the Makefile's stamp files' times
(``.venv/.installed``, ``.venv/.warm-run`` ...): the install, the warm-up, and the target's own
command after the last stamp. For ``make run``, the run's ``out/run/summary.json`` gives the
figures the report keeps (S of the actual arm, collisions, tracking, overruns).
``compiled_after_set_up`` names the kernels' cache files written after the last stamp: what the
target's command compiled that the set-up's warm-up did not (none for ``make run``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import reportlib

ROOT = Path(__file__).resolve().parents[1]
# the Makefile's stamps in the order a target makes them (a target makes those it needs)
STAMPS = (".installed", ".installed-test", ".warm-run", ".warm-test")


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.is_dir() else 0


def pip_cache_bytes() -> int:
    out = subprocess.run([sys.executable, "-m", "pip", "cache", "dir"], capture_output=True,
                         text=True)
    return _size(Path(out.stdout.strip())) if out.returncode == 0 and out.stdout.strip() else 0


def parts(clone: Path, t0: float, t_end: float) -> dict:
    """Seconds from the clone to each stamp the target made, then to the end."""
    made = sorted((p.stat().st_mtime, name) for name in STAMPS
                  if (p := clone / ".venv" / name).exists())
    out, last = {}, t0
    for mtime, name in made:
        out[name.lstrip(".")] = round(mtime - last, 1)
        last = mtime
    out["command"] = round(t_end - last, 1)
    return out


def compiled_after_set_up(clone: Path, cache: Path) -> list[str] | None:
    """numba's data files (one per kernel and signature) written after the last stamp."""
    stamps = [p.stat().st_mtime for name in STAMPS if (p := clone / ".venv" / name).exists()]
    if not stamps:
        return None
    return sorted(p.name for p in cache.rglob("*.nbc") if p.stat().st_mtime > max(stamps))


def run_summary(clone: Path) -> dict | None:
    path = clone / "out" / "run" / "summary.json"
    if not path.exists():
        return None
    s = json.loads(path.read_text())
    ctl, frm = s.get("control") or {}, s.get("frame") or {}
    return {"S_actual_min": s.get("S_actual_min"), "collisions": s.get("collisions"),
            "tracking_error_max_m": s.get("tracking_error_max_m"),
            "frame_overruns": frm.get("overruns"), "control_overruns": ctl.get("overruns"),
            "control_lateness_max_s": ctl.get("lateness_max_s")}


def measure(source: Path, target: str, workdir: Path, keep: bool) -> dict:
    clone = workdir / f"fresh-{target}"
    if clone.exists():
        shutil.rmtree(clone)
    log = workdir / f"make-{target}.log"
    load_before = list(os.getloadavg())
    usage0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    subprocess.run(["git", "clone", "-q", str(source), str(clone)], check=True)
    cache = clone / ".numba-cache"
    cache.mkdir()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env.pop("PYTHONPATH", None)  # the clone's code, not the caller's checkout
    with log.open("w") as f:
        rc = subprocess.run(["make", target], cwd=clone, env=env, stdout=f,
                            stderr=subprocess.STDOUT).returncode
    t_end = time.time()
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    result = {"target": target, "exit_code": rc, "seconds": round(t_end - t0, 1),
              # CPU of every process the clone and make started and waited for (the daemon's
              # children included): on a loaded machine the time is the load's, the CPU is not
              "cpu_s": round(usage.ru_utime - usage0.ru_utime + usage.ru_stime - usage0.ru_stime, 1),
              "parts_s": parts(clone, t0, t_end), "commit": reportlib.commit_of(clone),
              "compiled_after_set_up": compiled_after_set_up(clone, cache),
              "load_average": {"before": load_before, "after": list(os.getloadavg())},
              "log_tail": log.read_text(errors="replace").splitlines()[-15:]}
    if target == "run":
        result["run"] = run_summary(clone)
    if not keep:
        shutil.rmtree(clone, ignore_errors=True)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", type=Path, default=ROOT, help="the checkout to clone (default: this one)")
    ap.add_argument("--targets", default="run", help="make targets, comma-separated (default: run)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="where the clones go (default: a new folder under the temporary directory)")
    ap.add_argument("--keep", action="store_true", help="keep the clones")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    run = reportlib.start()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="amsipd-fresh-"))
    workdir.mkdir(parents=True, exist_ok=True)
    cache_before = pip_cache_bytes()
    runs = []
    for target in [t for t in args.targets.split(",") if t]:
        runs.append(measure(args.source.resolve(), target, workdir, args.keep))
        r = runs[-1]
        print(f"make {target}: exit {r['exit_code']}, {r['seconds']:.0f} s, CPU {r['cpu_s']:.0f} s "
              f"({', '.join(f'{k} {v:g} s' for k, v in r['parts_s'].items())}), load "
              f"{r['load_average']['before'][0]:.2f} before, {r['load_average']['after'][0]:.2f} after",
              flush=True)
    report = run.finish({"source_commit": reportlib.commit_of(args.source),
                         "pip_cache_bytes_before": cache_before, "runs": runs})
    print(reportlib.dumps(report, indent=1))
    reportlib.write(report, args.report)
    return 0 if all(r["exit_code"] == 0 for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
