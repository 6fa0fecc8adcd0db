"""Memory on a long run (issue 22, item 9): ``amsipd run --out DIR`` with the Foxglove server on
and a client that subscribes to every channel and reads (bench/viz_clients.py, in a process of its
own, as a real viewer), the resident memory (``VmRSS`` of /proc/PID/status) of the daemon and of
each of its child processes (the optimizer, the viewer) sampled every few seconds.

    python bench/bench_memory.py [--seconds 1800] [--every 5] [--config FILE] [--set K=V ...]
                                 [--no-out] [--no-client] [--root DIR] [--json] [--out FILE.json]

The path of the shipped planar config ends after about 53 s; the arm then holds at its end, and
the daemon goes on (frames, optimizer, telemetry, viewing) until ``--duration``. Reported per
process: RSS at 1 min after READY and at the end of the run (the last sample before
``--duration``: the report written after it, with matplotlib, is not the run), the growth after
the first minute, the largest RSS, and the growth rate over the run's second half (kB/s). Acceptance (issue 22): each process
grows by less than 5 MB after the first minute of a 30-minute run. ``--root`` runs the daemon
from another checkout (for a before/after comparison with the same venv).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402
from faultlib import alive, children_of, free_port  # noqa: E402

ACCEPT_GROWTH_MB = 5.0
FIRST_MINUTE_S = 60.0


def rss_kb(pid: int) -> dict | None:
    """VmRSS, RssAnon and VmHWM (kB) of ``pid`` (None once it is gone)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    out = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "RssAnon", "VmHWM"):
            out[key] = int(value.split()[0])
    return out


def role(pid: int) -> str:
    """What a process of the daemon is, from its command line."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return f"pid {pid}"
    text = " ".join(c.decode(errors="replace") for c in cmd)
    for module, name in (("optimizer_process", "optimizer"), ("viewer_process", "viewer"),
                         ("control_process", "control")):
        if module in text:
            return name
    return text[:40]


def wait_for_line(path: Path, text: str, proc: subprocess.Popen, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        if text in path.read_text(errors="replace"):
            return True
        time.sleep(0.2)
    return False


def run(args) -> dict:
    root = Path(args.root).resolve()
    zport, wport = free_port(), free_port()
    tmp = Path(tempfile.mkdtemp(prefix="amsipd-memory-"))
    out_dir = tmp / "run"
    sets = [f"telemetry.listen=[tcp/127.0.0.1:{zport}]", "telemetry.foxglove.enabled=true",
            f"telemetry.foxglove.listen=127.0.0.1:{wport}", *args.set]
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(root / args.config),
           "--duration", f"{args.seconds:g}", *sum((["--set", s] for s in sets), [])]
    if not args.no_out:
        cmd += ["--out", str(out_dir)]
    err_path = tmp / "daemon.log"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("NOTIFY_SOCKET", None)
    with open(err_path, "w") as err:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=err, stderr=subprocess.STDOUT,
                                start_new_session=True)
    client = None
    samples: list[dict] = []
    try:
        if not wait_for_line(err_path, "ready:", proc, 300):
            return {"error": "no READY", "log": err_path.read_text()[-3000:]}
        t_ready = time.monotonic()
        if not args.no_client:
            client = subprocess.Popen(
                [sys.executable, str(ROOT / "bench" / "viz_clients.py"), "--ws", str(wport),
                 "--zenoh", str(zport), "--seconds", f"{args.seconds + 5:g}"],
                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        roles: dict[int, str] = {proc.pid: "daemon"}
        next_t, running = t_ready, True
        while proc.poll() is None:
            now = time.monotonic()
            for pid in children_of(proc.pid):
                roles.setdefault(pid, role(pid))
            # past --duration (or a fault) the daemon stops and writes the report (matplotlib):
            # not the run
            running = running and now - t_ready < args.seconds and \
                "control loop ended" not in err_path.read_text(errors="replace")
            row = {"t_s": round(now - t_ready, 2), "running": running}
            for pid, name in roles.items():
                m = rss_kb(pid) if alive(pid) else None
                if m is not None:
                    row[name] = m
            samples.append(row)
            if not args.json:
                print(f"{row['t_s']:8.0f} s  " + "  ".join(
                    f"{k} {v['VmRSS'] / 1024:7.1f} MB" for k, v in row.items()
                    if isinstance(v, dict)),
                      file=sys.stderr)
            next_t += args.every
            time.sleep(max(0.0, next_t - time.monotonic()))
        code = proc.wait()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        client_out = None
        if client is not None:
            if client.poll() is None:
                client.terminate()
            try:
                text = client.communicate(timeout=15)[0]
                client_out = json.loads(text.strip().splitlines()[-1]) if text.strip() else None
            except (subprocess.TimeoutExpired, json.JSONDecodeError, IndexError):
                client.kill()
    log_text = err_path.read_text(errors="replace")
    return {"exit_code": code, "command": cmd, "samples": samples, "client": client_out,
            "out_files": {p.name: p.stat().st_size for p in out_dir.iterdir()} if out_dir.is_dir() else {},
            "log_tail": log_text[-2000:], "tmp": str(tmp)}


def per_process(samples: list[dict]) -> dict:
    """RSS at 1 min and at the end, growth after the first minute, max, late growth rate."""
    names = sorted({k for s in samples for k in s if k not in ("t_s", "running")})
    out = {}
    for name in names:
        pts = [(s["t_s"], s[name]["VmRSS"]) for s in samples if name in s and s["running"]]
        if not pts:
            continue
        t_end = pts[-1][0]
        at_1min = next((kb for t, kb in pts if t >= FIRST_MINUTE_S), pts[-1][1])
        half = [(t, kb) for t, kb in pts if t >= t_end / 2]
        rate = (half[-1][1] - half[0][1]) / max(half[-1][0] - half[0][0], 1e-9) if len(half) > 1 else 0.0
        end_kb = pts[-1][1]
        out[name] = {"rss_1min_mb": at_1min / 1024, "rss_end_mb": end_kb / 1024,
                     "growth_after_1min_mb": (end_kb - at_1min) / 1024,
                     "rss_max_mb": max(kb for _, kb in pts) / 1024,
                     "growth_second_half_kb_s": rate, "samples": len(pts), "last_t_s": t_end,
                     "growth_ok": (end_kb - at_1min) / 1024 < ACCEPT_GROWTH_MB}
    return out


def table(procs: dict) -> str:
    rows = [f"{'process':10} {'RSS 1 min':>10} {'RSS end':>10} {'growth':>9} {'max':>9} "
            f"{'2nd half':>10} {'< 5 MB':>6}"]
    for name, p in procs.items():
        rows.append(f"{name:10} {p['rss_1min_mb']:8.1f}MB {p['rss_end_mb']:8.1f}MB "
                    f"{p['growth_after_1min_mb']:+7.2f}MB {p['rss_max_mb']:7.1f}MB "
                    f"{p['growth_second_half_kb_s']:+6.2f}kB/s {'yes' if p['growth_ok'] else 'NO':>6}")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1800.0, help="--duration of the run")
    ap.add_argument("--every", type=float, default=5.0, help="sampling period (s)")
    ap.add_argument("--config", default="config/planar4_sim.yaml")
    ap.add_argument("--set", action="append", default=[], metavar="DOTTED.KEY=VALUE")
    ap.add_argument("--no-out", action="store_true", help="run without --out")
    ap.add_argument("--no-client", action="store_true", help="no Foxglove client")
    ap.add_argument("--root", default=str(ROOT), help="the checkout to run the daemon from")
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--out", type=Path, help="also write the JSON report (with the common "
                    "header of bench/reportlib.py) here")
    args = ap.parse_args()
    run_ = reportlib.start()
    report = {"root": str(Path(args.root).resolve()), "root_commit": reportlib.commit_of(args.root)}
    report["args"] = vars(args) | {"out": str(args.out) if args.out else None}
    result = run(args)
    report.update(result)
    if "samples" in result:
        report["processes"] = per_process(result["samples"])
        report["all_ok"] = all(p["growth_ok"] for p in report["processes"].values())
    report = run_.finish(report)
    reportlib.write(report, args.out)
    text = reportlib.dumps(report)
    if not args.json and "processes" in report:
        print(table(report["processes"]))
        print(f"exit code {report['exit_code']}; every process grew < {ACCEPT_GROWTH_MB:g} MB "
              f"after the first minute: {report['all_ok']}")
    print(text)


if __name__ == "__main__":
    main()
