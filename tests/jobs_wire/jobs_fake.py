"""A fake amsipd for the jobs wire (and the real one as a process), written from the contract (docs/telemetry.md, "Jobs") with
zenoh-python and the JSON Schema files of schemas/ alone: no amsipd import. It answers on the
same keys as the daemon (``amsip/<robot>/config``, ``amsip/<robot>/jobs/**``), publishes the
``job`` topic, and runs each job through queued, approaching, tracking and done on a clock of
its own that the test drives (``speed`` 0 freezes it; ``advance(dt)`` steps it by hand).

Everything it receives is kept in ``queries`` (key, payload) so that a test can show what did
not reach it. A job is checked against schemas/job.schema.json only (the real daemon checks
reach and the approach too). :func:`real_daemon` runs ``amsipd run --idle`` as a process: this
module imports no amsipd either way."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import zenoh
from faultlib import free_port, wait_or_kill

ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").exists())
SCHEMAS = ROOT / "schemas"
TELEMETRY_SCHEMA = "amsipd.telemetry/1"
MAX_JOB_BYTES = 1 << 20
QUEUE = 4
ENDED = ("done", "cancelled", "failed")


def schema(name: str) -> dict:
    """One of the repository's JSON Schema files, ``schemas/<name>.schema.json``."""
    return json.loads((SCHEMAS / f"{name}.schema.json").read_text())


def validator(name: str) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(schema(name))


def problems(name: str, doc) -> list[str]:
    """One line per way ``doc`` breaks schema ``name``, ``dotted.path: message``."""
    return [f"{'.'.join(map(str, e.absolute_path)) or '<document>'}: {e.message}"
            for e in validator(name).iter_errors(doc)]


def peer_config(listen: list[str], connect: list[str] = (), mode: str = "peer") -> zenoh.Config:
    """Loopback endpoints exactly as given, multicast and gossip scouting off, no shared memory."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def path_length_m(path: dict) -> float:
    """The length of a job's path (polyline, line or waypoints)."""
    kind = path.get("kind")
    if kind == "line":
        return math.hypot(*path["velocity_m_s"]) * path["duration_s"]
    pts = path["points_m"] if kind == "polyline" else [w["position_m"] for w in path["waypoints"]]
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))


class FakeDaemon:
    """The contract's queryables and topic for robot ``robot`` on a peer session listening on
    ``endpoint`` (or connected to ``connect``). A job spends ``approach_s`` approaching and ``track_s`` tracking (fake clock
    seconds); a cancel while running takes ``brake_s`` to stop."""

    def __init__(self, endpoint: str | None, robot: str = "fake-arm", *, speed: float = 1.0,
                 approach_s: float = 0.1, track_s: float = 0.4, brake_s: float = 0.05,
                 connect: str | None = None, config: bool = True):
        self.robot = robot
        self.speed = speed
        self.approach_s, self.track_s, self.brake_s = approach_s, track_s, brake_s
        self.queries: list[tuple[str, bytes]] = []
        self.jobs: dict[str, dict] = {}  # id -> status, in submission order
        self._elapsed: dict[str, float] = {}  # id -> fake seconds since its start
        self._braking: dict[str, float] = {}
        self._n = 0
        self.t = 0.0
        self._seq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.session = zenoh.open(peer_config([endpoint] if endpoint else [],
                                              [connect] if connect else []))
        self.zid = str(self.session.zid())
        self._decl = [
            self.session.declare_queryable(f"amsip/{robot}/jobs/**", self._on_jobs),
            self.session.liveliness().declare_token(f"amsip/{robot}/alive/{self.zid}"),
        ]
        if config:  # without: a forger, answering the jobs keys with no config queryable
            self._decl.append(self.session.declare_queryable(f"amsip/{robot}/config",
                                                             self._on_config))
        self._pub = self.session.declare_publisher(f"amsip/{robot}/job")
        self._thread = threading.Thread(target=self._run, name="fake-daemon", daemon=True)
        self._thread.start()

    # -- the queryables ----------------------------------------------------------------------
    def _on_config(self, query) -> None:
        query.reply(f"amsip/{self.robot}/config", json.dumps({"robot_id": self.robot}))

    def _on_jobs(self, query) -> None:
        key = str(query.key_expr)
        payload = bytes(query.payload.to_bytes()) if query.payload is not None else b""
        with self._lock:
            self.queries.append((key, payload))
        rest = key.split("/")[3:]  # after amsip/<robot>/jobs
        base = f"amsip/{self.robot}/jobs"
        with self._lock:
            if not rest:
                query.reply(base, json.dumps(self._submit(payload)))
            elif rest == ["*"]:
                for jid, st in self.jobs.items():
                    query.reply(f"{base}/{jid}", json.dumps(st))
            elif len(rest) in (1, 2) and rest[0] in self.jobs and rest[1:] in ([], ["cancel"]):
                if rest[1:]:
                    self._cancel(rest[0])
                query.reply(key, json.dumps(self.jobs[rest[0]]))
            else:
                query.reply_err(json.dumps({"error": f"unknown job id {rest[0]}"}))

    def _submit(self, payload: bytes) -> dict:
        if len(payload) > MAX_JOB_BYTES:
            return self._refused([f"job: <payload>: {len(payload)} bytes (allowed: at most "
                                  f"{MAX_JOB_BYTES} bytes)"])
        try:
            doc = json.loads(payload.decode("utf-8"), parse_constant=self._no_constant)
        except (ValueError, UnicodeDecodeError) as e:
            return self._refused([f"job: <document>: {e} (allowed: a JSON object)"])
        bad = problems("job", doc)
        if bad:
            return self._refused([f"job: {p}" for p in bad])
        waiting = sum(1 for s in self.jobs.values() if s["state"] == "queued")
        if waiting >= QUEUE:
            return self._refused([f"job: <queue>: {waiting} jobs wait (allowed: at most {QUEUE})"])
        self._n += 1
        jid = f"j{self._n:04d}"
        self.jobs[jid] = {"id": jid, "name": doc["name"], "state": "queued", "progress_m": 0.0,
                          "length_m": path_length_m(doc["path"]), "time_left_s": None,
                          "queue_position": waiting + 1, "submitted_t": self.t,
                          "started_t": None, "ended_t": None, "exit_code": None, "reason": None,
                          "cancel_requested": False}
        self._renumber()
        return {"accepted": True, "id": jid, "errors": []}

    @staticmethod
    def _no_constant(name: str):
        raise ValueError(f"{name} is not JSON")

    @staticmethod
    def _refused(errors: list[str]) -> dict:
        return {"accepted": False, "id": None, "errors": errors}

    def _cancel(self, jid: str) -> None:
        st = self.jobs[jid]
        if st["state"] == "queued":
            self._end(st, "cancelled", None, "cancelled while queued")
        elif st["state"] not in ENDED:
            st["cancel_requested"] = True
            self._braking.setdefault(jid, 0.0)

    # -- the fake clock ----------------------------------------------------------------------
    def _renumber(self) -> None:
        queued = [s for s in self.jobs.values() if s["state"] == "queued"]
        for k, s in enumerate(queued, 1):
            s["queue_position"] = k

    def _end(self, st: dict, state: str, code: int | None, reason: str) -> None:
        st.update(state=state, exit_code=code, reason=reason, ended_t=self.t,
                  queue_position=None, time_left_s=None)
        self._renumber()

    def advance(self, dt: float) -> None:
        """Step the fake clock by ``dt`` seconds: the running job moves on, the next one starts."""
        with self._lock:
            self.t += dt
            live = [s for s in self.jobs.values() if s["state"] not in ENDED]
            if not live:
                return
            st = live[0]
            jid = st["id"]
            if st["state"] == "queued":
                st.update(state="approaching", queue_position=0, started_t=self.t)
                self._elapsed[jid] = 0.0
                self._renumber()
            e = self._elapsed[jid] = self._elapsed[jid] + dt
            if jid in self._braking:
                self._braking[jid] += dt
                if self._braking[jid] >= self.brake_s:
                    self._end(st, "cancelled", None, "cancelled")
                return
            if e >= self.approach_s:
                st["state"] = "tracking"
                frac = min(1.0, (e - self.approach_s) / self.track_s)
                st["progress_m"] = frac * st["length_m"]
                st["time_left_s"] = (1.0 - frac) * self.track_s
                if frac >= 1.0:
                    self._end(st, "done", 0, "path complete")
            else:
                st["time_left_s"] = self.approach_s - e + self.track_s

    def topic_payload(self) -> dict:
        """The ``job`` topic's payload now (the running job, or idle), stamped."""
        with self._lock:
            running = [s for s in self.jobs.values() if s["state"] in ("approaching", "tracking")]
            body = dict(running[0]) if running else {
                "id": None, "name": None, "state": "idle", "progress_m": 0.0, "length_m": 0.0,
                "time_left_s": None, "queue_position": None, "submitted_t": None,
                "started_t": None, "ended_t": None, "exit_code": None, "reason": None,
                "cancel_requested": False}
            body.update(schema=TELEMETRY_SCHEMA, robot_id=self.robot, zid=self.zid, seq=self._seq)
            self._seq += 1
        return body

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(0.03):
            now = time.monotonic()
            if self.speed > 0:
                self.advance((now - last) * self.speed)
            last = now
            try:
                self._pub.put(json.dumps(self.topic_payload()))
            except Exception:  # the session closing under the thread
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for d in [*self._decl, self._pub]:
            try:
                d.undeclare()
            except Exception:
                pass
        self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def real_daemon(log_path: Path, config: str = "config/planar4_sim.yaml",
                robot: str = "planar4-sim", duration_s: float = 240.0, ready_s: float = 150.0):
    """``amsipd run --config CONFIG --idle`` in a process group of its own, telemetry on a free
    loopback port: yields its endpoint once its ``job`` topic comes (the frame loop runs, jobs
    are taken; a cold numba cache takes minutes). SIGTERM on the way out, SIGKILL if it hangs."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "amsipd.cli", "run", "--config", str(ROOT / config), "--idle",
             "--duration", str(duration_s), "--set", f"telemetry.listen=[{endpoint}]"],
            cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.DEVNULL,
            stderr=log, start_new_session=True)
        try:
            seen = threading.Event()
            end = time.monotonic() + ready_s
            while not seen.is_set() and proc.poll() is None and time.monotonic() < end:
                try:
                    probe = zenoh.open(peer_config([], [endpoint], mode="client"))
                except Exception:  # its session is not up yet
                    time.sleep(0.5)
                    continue
                sub = probe.declare_subscriber(f"amsip/{robot}/job", lambda _s: seen.set())
                seen.wait(max(0.0, end - time.monotonic()))
                sub.undeclare()
                probe.close()
            if not seen.is_set():
                raise RuntimeError(f"amsipd run did not come up: {log_path.read_text()[-3000:]}")
            yield endpoint
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                wait_or_kill(proc, 20.0)
