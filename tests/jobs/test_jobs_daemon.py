"""Jobs on real daemons over the wire (a Zenoh client of the test's own, multicast off, free
loopback ports): started ``--idle`` the arm holds still (every command zero) and READY; jobs of
different paths submitted one after another are each tracked within 0.5 mm (0.5 deg on the
Panda) with S > 0 throughout, approaches included; a cancel stops the hand on the path; every
bad job is answered with its reason while nothing moves that should not. One daemon per arm:
the cases share it where they can, in the order a lab would meet them."""

from __future__ import annotations

import json
import math
import signal
import threading
import time

import numpy as np
import pytest

from amsipd.schema.job import MAX_JOB_BYTES, MAX_WAYPOINTS

from helpers import ROOT
from helpers.daemon import NotifySocket, read_command_log, start_daemon
from helpers.net import free_port, wait_for, zenoh_client

pytestmark = pytest.mark.integration  # every test here runs the daemon

TRACK_M = 0.5e-3
TRACK_DEG = 0.5


class Wire:
    """A client of the daemon's jobs and telemetry: every sample of every topic kept with its
    receipt time (monotonic), queries answered as (ok, key, payload)."""

    def __init__(self, port: int, robot: str, listen: bool = True):
        self.session = zenoh_client(port)
        self.robot, self.base = robot, f"amsip/{robot}/jobs"
        self.samples: dict[str, list] = {}
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber(f"amsip/{robot}/*", self._on) if listen else None

    def _on(self, sample) -> None:
        topic = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            self.samples.setdefault(topic, []).append(
                (time.monotonic(), json.loads(sample.payload.to_string())))

    def last(self, topic: str) -> dict | None:
        with self._lock:
            got = self.samples.get(topic)
            return got[-1][1] if got else None

    def by_seq(self, topic: str) -> dict[int, dict]:
        with self._lock:
            return {p["seq"]: p for _, p in self.samples.get(topic, [])}

    def query(self, key: str, payload: bytes | str | None = None, timeout_s: float = 20.0):
        out = []
        for r in self.session.get(key, payload=payload, timeout=timeout_s):
            if r.ok is not None:
                out.append((True, str(r.ok.key_expr), json.loads(r.ok.payload.to_string())))
            else:
                out.append((False, None, json.loads(r.err.payload.to_string())))
        return out

    def submit(self, doc) -> dict:
        data = doc if isinstance(doc, (bytes, str)) else json.dumps(doc)
        replies = self.query(self.base, data)
        assert len(replies) == 1 and replies[0][0], replies
        return replies[0][2]

    def job(self) -> dict:
        return self.last("job") or {}

    def wait_job(self, cond, timeout_s: float) -> bool:
        return wait_for(lambda: cond(self.job()), timeout_s, step_s=0.02)

    def close(self) -> None:
        self.session.close()


def _refused(r: dict, words: str) -> None:
    assert r["accepted"] is False and r["id"] is None, r
    assert any(words in e for e in r["errors"]), r
    assert all(e.startswith("job: ") for e in r["errors"]), r


def _worst(track: list, key: str, limit: float) -> list:
    """The frames of a phase over ``limit`` in the status field ``key``: (t, value, path rate,
    message), the message of a failed check."""
    return [(round(s["t"], 2), s[key], s["path_rate"], s["message"]) for s, _ in track
            if s[key] is not None and s[key] > limit]


def _phases(w: Wire) -> dict[str, dict[str, list]]:
    """Per job id: the frames of each state (job topic) with that frame's status and index. The
    frame that orders a phase is left out of it: its status is the control loop's cycle before
    the order was taken (the phase before)."""
    status, index, jobs = w.by_seq("status"), w.by_seq("index"), w.by_seq("job")
    out: dict[str, dict[str, list]] = {}
    for seq in sorted(jobs):
        j, prev = jobs[seq], jobs.get(seq - 1)
        first = prev is None or (prev["id"], prev["state"]) != (j["id"], j["state"])
        if j["id"] is None or first or seq not in status or seq not in index:
            continue
        out.setdefault(j["id"], {}).setdefault(j["state"], []).append((status[seq], index[seq]))
    return out


def _start(tmp_path, config: str, *sets: str):
    port = free_port()
    notify = NotifySocket(tmp_path / "notify")
    extra = ["--idle", "--out", str(tmp_path / "out"), "--set", "jobs.approach_speed_m_s=0.1",
             *sum((["--set", s] for s in sets), [])]
    proc = start_daemon(tmp_path, port, *extra, config=ROOT / "config" / config)
    assert wait_for(lambda: notify.lines("READY=1") or proc.poll() is not None, 240), "no READY"
    assert proc.poll() is None, proc.stderr.read()[-3000:]
    return proc, notify, port


def _stop(proc, notify) -> str:
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(30)
    err = proc.stderr.read()
    notify.close()
    assert rc == 0, err[-3000:]
    return err


def _moves(commands, t0: float, t1: float) -> list:
    """The commands between t0 and t1 (monotonic s) that were not zero."""
    return [c for c in commands if t0 <= c[0] < t1 and c[1] == "write" and c[2] != 0.0]


def _line(start, v, duration):
    return {"kind": "line", "start_m": start, "velocity_m_s": v, "duration_s": duration}


PLANAR = {  # the hand starts at the scene path's start, (0.10, 1.40), under the workpiece; the
    # jobs run below it, where the arm's body can keep clear of the bands
    "A": {"name": "A", "path": _line([0.3, 0.8], [0.1, 0.0], 3.0)},
    "B": {"name": "B", "path": {"kind": "polyline", "speed_m_s": 0.1,
                                "points_m": [[0.6, 0.6], [0.4, 0.6], [0.4, 0.4]]}},
    "C": {"name": "C", "path": {"kind": "waypoints", "waypoints": [
        {"position_m": [0.5, 0.4], "t_s": 0.0}, {"position_m": [0.7, 0.4], "t_s": 2.0},
        {"position_m": [0.7, 0.7], "t_s": 5.0}]}},
    "E": {"name": "E", "path": _line([0.7, 0.7], [-0.1, 0.0], 5.0)},  # starts where C ends
}


def _bad_planar(w: Wire) -> None:
    """Every bad job of a lab's day, each refused with its reason."""
    _refused(w.submit('{"name": "x", "path": {"kind": '), "bad JSON")
    for word in ("NaN", "Infinity"):
        _refused(w.submit('{"name": "n", "path": {"kind": "line", "start_m": [0.5, %s], '
                          '"velocity_m_s": [0.1, 0], "duration_s": 2}}' % word), "is not finite")
    _refused(w.submit(json.dumps({"name": "x" * (MAX_JOB_BYTES + 10), "path": PLANAR["A"]["path"]})),
             f"(allowed: at most {MAX_JOB_BYTES} bytes)")
    million = ('{"name": "m", "path": {"kind": "waypoints", "speed_m_s": 0.1, "waypoints": ['
               + ",".join(['{"position_m":[0.3,1.2]}'] * 1_000_000) + "]}}")  # 24 MB
    _refused(w.submit(million), "bytes (allowed: at most")
    many = {"name": "m", "path": {"kind": "polyline", "speed_m_s": 0.1, "points_m": [
        [0.3 + 1e-5 * i, 1.2] for i in range(MAX_WAYPOINTS + 1)]}}
    _refused(w.submit(json.dumps(many)), f"(allowed: at most {MAX_WAYPOINTS} items)")
    _refused(w.submit({"name": "t", "path": _line([0.5, 1.2], [0.0, 0.1], 6.0)}),
             "passes through the workpiece")
    _refused(w.submit({"name": "f", "path": _line([3.5, 1.2], [0.5, 0.0], 2.0)}), "cannot reach")
    # outside its own object and within reach, but deep in a slot 10 cm wide: no shape of the
    # arm with S > 0 there (tests/jobs/test_job_manager.py has the slot)
    slot = [[-0.6, 0.3], [0.45, 0.3], [0.45, 1.4], [0.55, 1.4], [0.55, 0.3], [1.6, 0.3],
            [1.6, 1.6], [-0.6, 1.6]]
    _refused(w.submit({"name": "s", "object": {"polygon_m": slot},
                       "path": _line([0.5, 1.3], [0.0, 0.025], 2.0)}),
             "the path has no shape of the arm with S > 0")
    for key in (f"{w.base}/j0099", f"{w.base}/j0099/cancel"):
        replies = w.query(key)
        assert replies == [(False, None, {"error": "unknown job id j0099"})], replies


def _path_distance(points, x) -> float:
    a, b = np.asarray(points[:-1], float), np.asarray(points[1:], float)
    e, d = b - a, np.asarray(x, float) - a
    u = np.clip(np.sum(d * e, axis=1) / np.sum(e * e, axis=1), 0, 1)
    return float(np.min(np.linalg.norm(d - u[:, None] * e, axis=1)))


def test_planar4_idle_jobs_cancel_and_bad_jobs(tmp_path):
    proc, notify, port = _start(tmp_path, "planar4_sim.yaml", "jobs.queue=2")
    w = w2 = None
    err = ""
    try:
        t_ready = notify.lines("READY=1")[0][0]
        w = Wire(port, "planar4-sim")
        assert w.wait_job(lambda j: j.get("state") == "idle", 5)
        time.sleep(1.0)
        _bad_planar(w)
        t_bad_done = time.monotonic()
        assert w.job()["state"] == "idle" and w.last("status")["lifecycle"] == "active"
        # three jobs one after another; a second client submits during the first's approach
        assert w.submit(PLANAR["A"]) == {"accepted": True, "id": "j0001", "errors": []}
        assert w.wait_job(lambda j: j.get("id") == "j0001" and j["state"] == "approaching", 5)
        first = w.job()
        w2 = Wire(port, "planar4-sim", listen=False)
        assert w2.submit(PLANAR["B"])["id"] == "j0002"
        assert w.submit(PLANAR["C"])["id"] == "j0003"
        _refused(w2.submit(PLANAR["E"]), "jobs wait already")
        (ok, _, st), = w2.query(f"{w.base}/j0002")
        assert ok and st["state"] == "queued" and st["queue_position"] == 1
        now = w.job()
        assert now["id"] == "j0001" and now["started_t"] == first["started_t"] and \
            now["state"] in ("approaching", "tracking")  # the running job went on untouched
        assert w.wait_job(lambda j: j.get("id") == "j0003" and j["state"] == "tracking", 60)
        # a cancel mid-path: E starts where C ends (no approach)
        assert w.submit(PLANAR["E"])["id"] == "j0004"
        assert w.wait_job(lambda j: j.get("id") == "j0004" and j["progress_m"] > 0.15, 30)
        (ok, _, st), = w.query(f"{w.base}/j0004/cancel")
        assert ok and st["cancel_requested"] and st["state"] == "tracking", st
        assert w.wait_job(lambda j: j.get("state") == "idle", 10)
        t_idle = time.monotonic()
        time.sleep(1.0)
        hand = w.last("state")["hand"]
        listed = {k.rsplit("/", 1)[-1]: st for ok, k, st in w.query(f"{w.base}/*") if ok}
    finally:
        for c in (w, w2):
            if c is not None:
                c.close()
        if proc.poll() is None:
            err = _stop(proc, notify)
        print(err[-6000:] or proc.stderr.read()[-6000:])  # shown when the test fails
    assert [listed[i]["state"] for i in sorted(listed)] == ["done", "done", "done", "cancelled"]
    e = listed["j0004"]
    assert 0.15 < e["progress_m"] < e["length_m"] - 0.1, e
    assert _path_distance([[0.7, 0.7], [0.2, 0.7]], hand) < TRACK_M, hand  # stopped on the path
    commands = read_command_log(tmp_path / "commands.csv")
    assert not _moves(commands, t_ready, t_bad_done), "the arm moved while idle"
    assert not _moves(commands, t_idle, t_idle + 1.0), "the arm moved after the cancel"
    phases = _phases(w)
    for i in ("j0001", "j0002", "j0003"):
        assert {"approaching", "tracking"} <= set(phases[i]), (i, set(phases[i]))
        bad = _worst(phases[i]["tracking"], "tracking_error_m", TRACK_M)
        assert not bad, (i, bad)
    S = [p["actual"]["S"] for p in w.by_seq("index").values()]
    assert min(S) > 0.0, min(S)
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["jobs"]["done"] == 3 and summary["jobs"]["cancelled"] == 1
    assert summary["jobs"]["refused"] == 10
    for i, state in (("j0001", "done"), ("j0004", "cancelled")):
        js = json.loads((out / "jobs" / i / "summary.json").read_text())
        assert js["job"]["state"] == state and js["frames"] > 10
        assert js["tracking_error_max_m"] <= TRACK_M or state == "cancelled", js
        assert (out / "jobs" / i / "log.csv").read_text().count("\n") == js["frames"] + 1
    assert "job j0001 (A) done" in err
    reader = pytest.importorskip("mcap.reader", reason="mcap (extra viz) not installed")
    with open(out / "run.mcap", "rb") as f:  # the job channel marks each job's start and end
        seen = [(m["id"], m["state"]) for m in (json.loads(x.data) for _, _, x in
                reader.make_reader(f).iter_messages(topics=["/amsip/job"]))]
    marks = [v for k, v in enumerate(seen) if k == 0 or v != seen[k - 1]]
    assert marks == [(None, "idle"), ("j0001", "approaching"), ("j0001", "tracking"),
                     ("j0002", "approaching"), ("j0002", "tracking"), ("j0003", "approaching"),
                     ("j0003", "tracking"), ("j0004", "tracking"), (None, "idle")], marks


PANDA = {  # the tool pointing down at the box (rpy 180, 0, 0), then tilted 15 deg about y
    "P1": {"name": "P1", "path": {**_line([0.5, -0.25, 0.5], [0.0, 0.05, 0.0], 2.0),
                                  "orientation": {"rpy_deg": [180.0, 0.0, 0.0]}}},
    "P2": {"name": "P2", "path": {**_line([0.5, -0.1, 0.5], [-0.05, 0.0, 0.0], 2.0),
                                  "orientation": {"rpy_deg": [180.0, 15.0, 0.0]}}},
    "P3": {"name": "P3", "path": {"kind": "waypoints", "speed_m_s": 0.05, "waypoints": [
        {"position_m": [0.4, -0.1, 0.5], "rpy_deg": [180.0, 15.0, 0.0]},
        {"position_m": [0.4, -0.2, 0.5], "rpy_deg": [180.0, 0.0, 0.0]}]}},
}


def test_panda_pose_idle_and_three_jobs(tmp_path):
    """The approach to P1's start brought the arm near the Panda's shoulder singularity (q2 ~ 0,
    the task Jacobian's smallest singular value 0.015 m/rad), the optimizer's target across it:
    the hand lagged 0.5-4.8 mm while the control law's null space leaked into the task, its
    damping dropped the path's velocity along the weak direction and the pull drove the arm
    through q2 = 0 (amsipd.preview.control: null_projector, SIGMA0_M, SINGULAR_GUARD_M)."""
    proc, notify, port = _start(tmp_path, "panda_pose_sim.yaml")
    w = None
    try:
        t_ready = notify.lines("READY=1")[0][0]
        w = Wire(port, "panda-pose-sim")
        assert w.wait_job(lambda j: j.get("state") == "idle", 5)
        time.sleep(1.0)
        t_idle = time.monotonic()
        # far out in front: the tool pointing away from the base reaches it, towards it not
        bad = {"name": "back", "path": {**_line([0.85, -0.05, 0.3], [0.0, 0.05, 0.0], 2.0),
                                        "orientation": {"rpy_deg": [0.0, -90.0, 0.0]}}}
        _refused(w.submit(bad), "cannot meet its pose task")
        _refused(w.submit({"name": "p", "path": _line([0.5, -0.1, 0.45], [0, 0.05, 0], 2.0)}),
                 "task pose needs the TCP's whole orientation")
        for k in ("P1", "P2", "P3"):
            assert w.submit(PANDA[k])["accepted"]
        assert wait_for(lambda: w.query(f"{w.base}/j0003")[0][2]["state"] == "done", 90, 0.5)
        listed = {k.rsplit("/", 1)[-1]: st for ok, k, st in w.query(f"{w.base}/*") if ok}
    finally:
        if w is not None:
            w.close()
        err = _stop(proc, notify) if proc.poll() is None else proc.stderr.read()
        print(err[-6000:])  # shown when the test fails
    assert [listed[i]["state"] for i in sorted(listed)] == ["done"] * 3, listed
    commands = read_command_log(tmp_path / "commands.csv")
    assert not _moves(commands, t_ready, t_idle), "the arm moved while idle"
    phases = _phases(w)
    for i in ("j0001", "j0002", "j0003"):
        track = phases[i]["tracking"]
        bad = _worst(track, "tracking_error_m", TRACK_M)
        assert not bad, (i, bad)
        bad = _worst(track, "tracking_error_deg", TRACK_DEG)
        assert not bad, (i, bad)
    assert "approaching" in phases["j0002"]  # a turn of 15 deg on the way
    S = [p["actual"]["S"] for p in w.by_seq("index").values()]
    assert min(S) > 0.0, min(S)
    assert math.isfinite(min(S))


def test_a_fault_during_a_job_fails_it_with_the_faults_code_and_ends_the_service(monkeypatch):
    """In process (the control loop as a thread): a servo fault while a job tracks ends the
    service as without jobs (exit 5), the job failed with that code and the fault's line, the
    job queued behind it cancelled."""
    from drivers.pa10_sim.arm import SimArm
    from hal import DriverFault

    from amsipd.runtime.exits import Exit
    from helpers.daemon import in_process

    trip = threading.Event()
    real = SimArm._write

    def failing(self, *a):
        if trip.is_set():
            raise DriverFault(self.name, "synthetic servo fault", "check the servo")
        return real(self, *a)

    monkeypatch.setattr(SimArm, "_write", failing)
    d = in_process("jobs.approach_speed_m_s=0.1", duration_s=60.0)
    d.idle = True
    codes: list = []
    runner = threading.Thread(target=lambda: codes.append(d.run()), daemon=True)
    runner.start()
    try:
        assert wait_for(lambda: d.t_ready is not None, 120), "no READY"

        def submit(doc) -> dict:
            got, done = {}, threading.Event()
            d.jobs.submit(json.dumps(doc).encode(), lambda r: (got.update(r), done.set()))
            assert done.wait(10)
            return got

        a, b = submit(PLANAR["A"]), submit(PLANAR["B"])
        assert a["accepted"] and b["accepted"]
        assert wait_for(lambda: d.jobs.status(a["id"])["state"] == "tracking", 30)
        trip.set()
        runner.join(30)
    finally:
        d.request_stop("test")
        runner.join(10)
    assert codes == [Exit.DRIVER_FAULT]
    st = d.jobs.status(a["id"])
    assert st["state"] == "failed" and st["exit_code"] == Exit.DRIVER_FAULT, st
    assert "synthetic servo fault" in st["reason"], st
    assert d.jobs.status(b["id"])["state"] == "cancelled"


def test_exit_after_job_ends_the_service_with_the_jobs_exit_code():
    """In process: --idle --exit-after-job, one job submitted: the service ends 0 when it is
    done, the job queued behind it cancelled by the stop."""
    from amsipd.runtime.exits import Exit
    from helpers.daemon import in_process

    d = in_process("jobs.approach_speed_m_s=0.1", duration_s=60.0)
    d.idle, d.exit_after_job = True, True
    codes: list = []
    runner = threading.Thread(target=lambda: codes.append(d.run()), daemon=True)
    runner.start()
    try:
        assert wait_for(lambda: d.t_ready is not None, 120), "no READY"
        ids = []
        for doc in (PLANAR["A"], PLANAR["B"]):
            got, done = {}, threading.Event()
            d.jobs.submit(json.dumps(doc).encode(), lambda r: (got.update(r), done.set()))
            assert done.wait(10) and got["accepted"], got
            ids.append(got["id"])
        runner.join(40)
        assert not runner.is_alive(), "the service did not end after its first job"
    finally:
        d.request_stop("test")
        runner.join(10)
    assert codes == [Exit.OK]
    assert d.jobs.status(ids[0])["state"] == "done"
    assert d.jobs.status(ids[1])["state"] == "cancelled"
