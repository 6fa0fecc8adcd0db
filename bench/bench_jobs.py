"""How long a submitted job takes to start moving: from the submit (a Zenoh query on
``amsip/<robot>/jobs``) to the daemon's reply (the whole check: the path within reach, outside
the workpiece, the approach with S > 0) and to the first ``job`` topic sample that shows it
``approaching``. The target: submit-to-approaching p99 <= 200 ms on planar4.

    python bench/bench_jobs.py [--submissions 30] [--config FILE] [--set DOTTED.KEY=VALUE ...]
                               [--json] [--report FILE.json]

The daemon runs ``amsipd run --idle`` of config/planar4_sim.yaml (or ``--config``) in a process
of its own on a free loopback port; the bench is its Zenoh client (multicast off). Each
submission alternates between two paths under the workpiece, is cancelled once it approaches
(the hand brakes on the approach), and the next is submitted once the daemon is idle again, so
every submission is checked from where the hand stopped. Other processes on the machine move the
figures: the load average before and after is in the report's header.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import reportlib  # noqa: E402
from faultlib import free_port  # noqa: E402

TARGET_P99_MS = 200.0
JOBS = [  # two paths under the paper's workpiece, each reachable from where the other stops
    {"name": "left", "path": {"kind": "line", "start_m": [0.3, 1.2], "velocity_m_s": [0.1, 0.0],
                              "duration_s": 3.0}},
    {"name": "right", "path": {"kind": "polyline", "speed_m_s": 0.1,
                               "points_m": [[0.6, 1.1], [0.4, 1.1], [0.4, 0.9]]}},
]


def client(port: int):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)


def wait(cond, timeout_s: float, step_s: float = 0.002) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())


def stats(ms: list[float]) -> dict:
    a = np.asarray(ms, float)
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p90_ms": float(np.percentile(a, 90)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "mean_ms": float(a.mean())}


def run(config: Path, n: int, sets: list[str]) -> dict:
    import yaml

    robot = yaml.safe_load(config.read_text())["robot_id"]
    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench-jobs-"))
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(config), "--idle",
           "--set", f"telemetry.listen=[tcp/127.0.0.1:{port}]", *sum((["--set", s] for s in sets), [])]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=open(tmp / "log", "w"),
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    last: dict = {}
    seen: list[tuple[float, dict]] = []
    lock = threading.Lock()

    def on_job(sample):
        msg = json.loads(sample.payload.to_string())
        with lock:
            last.update(msg)
            seen.append((time.monotonic(), msg))

    session = None
    reply_ms, start_ms, refused = [], [], []
    try:
        session = None
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                session = session or client(port)
            except Exception:  # noqa: BLE001 - the daemon is not listening yet
                time.sleep(0.5)
                continue
            sub = session.declare_subscriber(f"amsip/{robot}/job", on_job)
            if wait(lambda: last.get("state") == "idle", 2.0):
                break
            sub.undeclare()
        if last.get("state") != "idle":
            sys.exit(f"the daemon did not come up idle: {(tmp / 'log').read_text()[-2000:]}")
        base = f"amsip/{robot}/jobs"
        for k in range(n):
            doc = json.dumps(JOBS[k % 2])
            with lock:
                seen.clear()
            t0 = time.monotonic()
            replies = list(session.get(base, payload=doc, timeout=10.0))
            t_reply = time.monotonic()
            r = json.loads(replies[0].ok.payload.to_string())
            if not r["accepted"]:
                refused.append(r["errors"])
                continue

            def started():
                with lock:
                    return next((t for t, m in seen if m.get("id") == r["id"] and
                                 m["state"] == "approaching"), None)

            if not wait(lambda: started() is not None, 5.0):
                sys.exit(f"job {r['id']} did not start approaching within 5 s")
            reply_ms.append(1e3 * (t_reply - t0))
            start_ms.append(1e3 * (started() - t0))
            list(session.get(f"{base}/{r['id']}/cancel", timeout=5.0))
            if not wait(lambda: last.get("state") == "idle", 20.0, 0.01):
                sys.exit(f"job {r['id']} did not end after its cancel")
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(30)
    rc = proc.returncode
    return {"exit_code": rc, "submissions": n, "refused": refused,
            "submit_to_reply": stats(reply_ms), "submit_to_approaching": stats(start_ms),
            "target_p99_ms": TARGET_P99_MS,
            "met": bool(stats(start_ms)["p99_ms"] <= TARGET_P99_MS)}


def table(r: dict) -> str:
    rows = ["| from the submit to | p50 ms | p90 ms | p99 ms | max ms |", "|---|---|---|---|---|"]
    for what, k in (("the reply (the check)", "submit_to_reply"),
                    ("`approaching` on the job topic", "submit_to_approaching")):
        s = r[k]
        rows.append(f"| {what} | {s['p50_ms']:.1f} | {s['p90_ms']:.1f} | {s['p99_ms']:.1f} | "
                    f"{s['max_ms']:.1f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--submissions", type=int, default=30)
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "planar4_sim.yaml")
    ap.add_argument("--set", action="append", default=[], metavar="DOTTED.KEY=VALUE")
    ap.add_argument("--json", action="store_true")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    rec = reportlib.start()
    r = run(args.config, args.submissions, args.set)
    report = rec.finish({"config": str(args.config), "sets": args.set, **r})
    print(table(r), file=sys.stderr)
    print(f"target: submit-to-approaching p99 <= {TARGET_P99_MS:g} ms: "
          f"{'met' if r['met'] else 'NOT met'}", file=sys.stderr)
    if args.json:
        print(reportlib.dumps(report))
    reportlib.write(report, args.report)
    return 0 if r["exit_code"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
