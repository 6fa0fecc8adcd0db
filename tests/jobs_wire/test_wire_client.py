"""The jobs wire as a client in another language would use it: this client is written with
zenoh-python and the JSON Schema files of schemas/ alone (no amsipd import), and validates
everything it sends and receives against them. It runs against the fake daemon of
jobs_fake.py (the contract's keys and replies on a clock the test drives), and against the
real daemon (``amsipd run --idle`` of the planar simulation, a process of its own)."""

from __future__ import annotations

import json
import threading

import pytest

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("jsonschema")

from helpers.net import free_port, wait_for  # noqa: E402
from jobs_fake import FakeDaemon, peer_config, problems, real_daemon  # noqa: E402

ROBOT = "wire-arm"
LINE = {"kind": "line", "start_m": [1.0, 0.5], "velocity_m_s": [0.0, 0.05], "duration_s": 4.0}
POLY = {"kind": "polyline", "points_m": [[0.1, 1.4], [0.85, 1.4], [0.85, 0.65]], "speed_m_s": 0.075}


class WireClient:
    """A client session on ``endpoint`` asking the daemon of ``robot``; every reply is checked
    against its schema file and kept with its kind, key and the replier's zid."""

    def __init__(self, endpoint: str, robot: str = ROBOT):
        self.robot = robot
        self.session = zenoh.open(peer_config([], [endpoint], mode="client"))
        self.topic: list[dict] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(f"amsip/{robot}/job", self._on_topic)

    def _on_topic(self, sample) -> None:
        with self._lock:
            self.topic.append(json.loads(sample.payload.to_string()))

    def ask(self, suffix: str, payload: str | bytes | None = None, ok_schema: str = "job-status",
            timeout_s: float = 3.0) -> list[tuple[bool, str, dict]]:
        out = []
        for r in self.session.get(f"amsip/{self.robot}/{suffix}", payload=payload,
                                  target=zenoh.QueryTarget.ALL,
                                  consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s):
            ok = r.ok is not None
            sample = r.ok if ok else r.err
            doc = json.loads(sample.payload.to_string())
            assert problems(ok_schema if ok else "error-reply", doc) == [], (suffix, doc)
            out.append((ok, str(r.ok.key_expr) if ok else "", doc))
        return out

    def submit(self, job) -> dict:
        """Submit a job document (checked against schemas/job.schema.json first) or raw text."""
        if isinstance(job, dict):
            assert problems("job", job) == [], job
            job = json.dumps(job)
        (ok, key, reply), = self.ask("jobs", job, ok_schema="submit-reply", timeout_s=20.0)
        assert ok and key == f"amsip/{self.robot}/jobs"
        return reply

    def status(self, jid: str) -> dict:
        (ok, key, st), = self.ask(f"jobs/{jid}")
        assert ok and key == f"amsip/{self.robot}/jobs/{jid}" and st["id"] == jid
        return st

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def frozen(endpoint):
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d:
        yield d


@pytest.fixture
def running(endpoint):
    with FakeDaemon(endpoint, ROBOT, speed=1.0) as d:
        yield d


@pytest.fixture
def client(endpoint):
    """Asked for after the daemon's fixture: a client session needs its peer up to open."""
    c = WireClient(endpoint)
    try:
        yield c
    finally:
        c.close()


def test_a_job_runs_from_queued_to_done_and_the_topic_follows_it(running, client):
    reply = client.submit({"name": "first", "path": LINE})
    assert reply == {"accepted": True, "id": "j0001", "errors": []}
    seen = []
    assert wait_for(lambda: seen.append(client.status("j0001")) or seen[-1]["state"] == "done",
                    timeout_s=10.0, step_s=0.02)
    final = seen[-1]
    assert final["progress_m"] == pytest.approx(final["length_m"]) and final["length_m"] == pytest.approx(0.2)
    assert final["exit_code"] == 0 and final["queue_position"] is None and final["ended_t"] is not None
    assert {"approaching", "tracking"} <= {s["state"] for s in seen}
    assert wait_for(lambda: client.topic and client.topic[-1]["state"] == "idle", timeout_s=5.0)
    with client._lock:
        topic = list(client.topic)
    for sample in topic:
        assert problems("job-topic", sample) == [], sample
    assert any(s["id"] == "j0001" and s["state"] == "tracking" for s in topic)
    assert topic[-1]["id"] is None and [s["seq"] for s in topic] == sorted(s["seq"] for s in topic)


def test_the_list_is_one_status_per_job_each_on_its_key(frozen, client):
    ids = [client.submit({"name": f"n{i}", "path": POLY})["id"] for i in range(3)]
    assert ids == ["j0001", "j0002", "j0003"]
    listed = client.ask("jobs/*")
    assert [k for _, k, _ in listed] == [f"amsip/{ROBOT}/jobs/{j}" for j in ids]
    assert [s["queue_position"] for _, _, s in listed] == [1, 2, 3]
    frozen.advance(0.01)  # the first starts
    st = {s["id"]: s for _, _, s in client.ask("jobs/*")}
    assert st["j0001"]["state"] == "approaching" and st["j0001"]["queue_position"] == 0
    assert [st[j]["queue_position"] for j in ids[1:]] == [1, 2]


def test_a_cancel_mid_path_is_taken_then_the_hand_stops(frozen, client):
    jid = client.submit({"name": "c", "path": LINE})["id"]
    frozen.advance(0.01)
    frozen.advance(frozen.approach_s + frozen.track_s / 2)
    assert client.status(jid)["state"] == "tracking"
    (ok, key, st), = client.ask(f"jobs/{jid}/cancel", "", ok_schema="cancel-reply")
    assert ok and key == f"amsip/{ROBOT}/jobs/{jid}/cancel"
    assert st["state"] == "tracking" and st["cancel_requested"] is True  # slowing down
    frozen.advance(frozen.brake_s)
    st = client.status(jid)
    assert st["state"] == "cancelled" and 0 < st["progress_m"] < st["length_m"]
    assert st["exit_code"] is None and st["reason"]


def test_an_unknown_id_gets_an_error_reply(frozen, client):
    for suffix in ("jobs/j0042", "jobs/j0042/cancel"):
        (ok, _, err), = client.ask(suffix)
        assert not ok and "j0042" in err["error"]
    assert [k for k, _ in frozen.queries] == [f"amsip/{ROBOT}/jobs/j0042",
                                              f"amsip/{ROBOT}/jobs/j0042/cancel"]


@pytest.mark.parametrize("payload, says", [
    ("{\"name\": \"a\", \"path\": ", "<document>"),  # malformed JSON
    (json.dumps({"name": "a", "path": LINE, "colour": "red"}), "colour"),
    (json.dumps({"name": "a", "path": {**LINE, "start_m": [float("nan"), 0.5]}}), "NaN"),
    (json.dumps({"name": "a", "path": LINE, "pad": "x" * (1 << 20)}), "bytes"),
])
def test_a_bad_job_is_refused_with_its_reason(frozen, client, payload, says):
    reply = client.submit(payload)
    assert reply["accepted"] is False and reply["id"] is None
    assert reply["errors"] and all(e.startswith("job: ") for e in reply["errors"])
    assert says in " ".join(reply["errors"])
    assert frozen.jobs == {}


def test_a_job_beyond_the_queue_is_refused(frozen, client):
    for i in range(4):
        assert client.submit({"name": f"q{i}", "path": LINE})["accepted"]
    reply = client.submit({"name": "q4", "path": LINE})
    assert not reply["accepted"] and "queue" in reply["errors"][0]
    assert len(frozen.jobs) == 4


# ------------------------------------------------------------------ against the real daemon
# `amsipd run --idle` of the shipped planar simulation, started as a process (this module still
# imports no amsipd: the client stays the schema files' and zenoh-python's alone)

REAL_JOB = {"name": "real", "speed_scale": 2.0,
            "path": {"kind": "polyline", "points_m": [[0.10, 1.40], [0.40, 1.40]], "speed_m_s": 0.075}}


@pytest.fixture
def real_client(tmp_path):
    with real_daemon(tmp_path / "daemon.log") as endpoint:
        c = WireClient(endpoint, "planar4-sim")
        try:
            yield c
        finally:
            c.close()


@pytest.mark.integration
@pytest.mark.untimed  # the replies and samples against the schema files, the job done
def test_the_real_daemon_speaks_the_schema_files(real_client):
    c = real_client
    (ok, _, err), = c.ask("jobs/j0999")
    assert not ok and "j0999" in err["error"]
    bad = {**REAL_JOB, "path": {**REAL_JOB["path"], "points_m": [[3.5, 3.5], [3.6, 3.5]]}}
    reply = c.submit(bad)  # out of reach: refused with its reason, nothing queued
    assert reply["accepted"] is False and "cannot reach" in " ".join(reply["errors"]), reply
    reply = c.submit(REAL_JOB)
    assert reply["accepted"] is True, reply
    jid = reply["id"]
    seen = []
    assert wait_for(lambda: seen.append(c.status(jid)) or seen[-1]["state"] in ("done", "cancelled", "failed"),
                    timeout_s=60.0, step_s=0.2)
    assert seen[-1]["state"] == "done" and seen[-1]["exit_code"] == 0, seen[-1]
    assert seen[-1]["progress_m"] == pytest.approx(0.3, abs=2e-3)
    listed = c.ask("jobs/*")
    assert [k for _, k, _ in listed] == [f"amsip/{c.robot}/jobs/{jid}"]
    with c._lock:
        topic = list(c.topic)
    assert topic and all(problems("job-topic", s) == [] for s in topic)
    assert any(s["id"] == jid and s["state"] == "tracking" for s in topic)
