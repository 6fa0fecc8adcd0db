"""Who may submit: the router of config/zenoh/router-jobs-acl.json5, run with zenoh-python on
the loopback (its lab endpoint and certificate files replaced by the test's), in front of the
fake daemon of jobs_fake.py. Clients come in over TLS with client certificates the test makes
(openssl); the router's access_control lets the subject ``lab-submitter`` submit and cancel
and ``lab-watcher-1`` only watch. A watcher's submit gets no reply and never reaches the
daemon (its queryable saw no query, no job exists); the submitter's is accepted. The last test
puts the real daemon (``amsipd run --idle``) behind the same router."""

from __future__ import annotations

import json
import shutil
import subprocess
import threading

import pytest

zenoh = pytest.importorskip("zenoh")

from helpers import ROOT  # noqa: E402
from helpers.net import free_port, wait_for  # noqa: E402
from jobs_fake import FakeDaemon, real_daemon  # noqa: E402

ROUTER_FILE = ROOT / "config" / "zenoh" / "router-jobs-acl.json5"
ROBOT = "acl-arm"
JOB = {"name": "acl", "path": {"kind": "line", "start_m": [1.0, 0.5], "velocity_m_s": [0.0, 0.05],
                               "duration_s": 4.0}}

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


def _openssl(*args, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def _cert(d, name: str, cn: str, ext: str) -> None:
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}", cwd=d)
    (d / f"{name}.ext").write_text(ext)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
             "-CAcreateserial", "-out", f"{name}.pem", "-days", "1", "-extfile", f"{name}.ext",
             cwd=d)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    """A CA, the router's certificate (127.0.0.1) and a client certificate per common name."""
    d = tmp_path_factory.mktemp("pki")
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
             "-subj", "/CN=amsipd test CA", cwd=d)
    _cert(d, "router", "localhost", "subjectAltName=IP:127.0.0.1,DNS:localhost\n"
          "basicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n")
    for cn in ("lab-submitter", "lab-watcher-1", "intruder"):
        _cert(d, cn, cn, "basicConstraints=CA:FALSE\nextendedKeyUsage=clientAuth\n")
    return d


def _set(conf, path: str, value) -> None:
    conf.insert_json5(path, json.dumps(value))


def router(certs, daemon_ep: str, lab_ep: str):
    """The shipped router file, connected to ``daemon_ep``, listening with TLS on ``lab_ep``."""
    conf = zenoh.Config.from_json5(ROUTER_FILE.read_text())
    _set(conf, "connect/endpoints", [daemon_ep])
    _set(conf, "listen/endpoints", [lab_ep])
    for k, f in (("root_ca_certificate", "ca.pem"), ("listen_certificate", "router.pem"),
                 ("listen_private_key", "router.key")):
        _set(conf, f"transport/link/tls/{k}", str(certs / f))
    return zenoh.open(conf)


@pytest.fixture
def lab(certs):
    """(the fake daemon, the router's TLS endpoint): the daemon listens on its loopback tcp
    endpoint, the shipped router file connects to it and listens with TLS on 127.0.0.1."""
    daemon_ep, lab_ep = f"tcp/127.0.0.1:{free_port()}", f"tls/127.0.0.1:{free_port()}"
    daemon = FakeDaemon(daemon_ep, ROBOT, speed=0.0)
    r = router(certs, daemon_ep, lab_ep)
    try:
        yield daemon, lab_ep
    finally:
        r.close()
        daemon.close()


def client(certs, endpoint: str, cn: str):
    """A client session over TLS to the router with the client certificate of ``cn``."""
    conf = zenoh.Config()
    _set(conf, "mode", "client")
    _set(conf, "connect/endpoints", [endpoint])
    _set(conf, "listen/endpoints", [])
    _set(conf, "scouting/multicast/enabled", False)
    _set(conf, "scouting/gossip/enabled", False)
    _set(conf, "transport/shared_memory/enabled", False)
    for k, f in (("root_ca_certificate", "ca.pem"), ("connect_certificate", f"{cn}.pem"),
                 ("connect_private_key", f"{cn}.key")):
        _set(conf, f"transport/link/tls/{k}", str(certs / f))
    _set(conf, "transport/link/tls/enable_mtls", True)
    return zenoh.open(conf)


def ask(session, key: str, payload: str | None = None) -> list[tuple[bool, dict]]:
    out = []
    for r in session.get(key, payload=payload, target=zenoh.QueryTarget.ALL,
                         consolidation=zenoh.ConsolidationMode.NONE, timeout=10.0):
        sample = r.ok if r.ok is not None else r.err
        out.append((r.ok is not None, json.loads(sample.payload.to_string())))
    return out


def _subscribe(session, got: list):
    lock = threading.Lock()

    def on(sample):
        with lock:
            got.append(json.loads(sample.payload.to_string()))
    return session.declare_subscriber(f"amsip/{ROBOT}/job", on)


def test_a_watcher_watches_but_its_submit_never_reaches_the_daemon(certs, lab):
    daemon, ep = lab
    watcher = client(certs, ep, "lab-watcher-1")
    try:
        samples: list = []
        sub = _subscribe(watcher, samples)
        assert wait_for(lambda: samples, timeout_s=10.0), "the watcher sees no job topic"
        assert ask(watcher, f"amsip/{ROBOT}/config") == [(True, {"robot_id": ROBOT})]
        assert ask(watcher, f"amsip/{ROBOT}/jobs", json.dumps(JOB)) == []
        assert ask(watcher, f"amsip/{ROBOT}/jobs/j0001/cancel", "") == []
        assert ask(watcher, f"amsip/{ROBOT}/jobs/*") == []
        assert daemon.queries == [] and daemon.jobs == {}  # nothing reached it, nothing moved
        sub.undeclare()
    finally:
        watcher.close()


def test_the_submitter_submits_and_cancels(certs, lab):
    daemon, ep = lab
    submitter = client(certs, ep, "lab-submitter")
    try:
        assert wait_for(lambda: ask(submitter, f"amsip/{ROBOT}/config"), timeout_s=10.0)
        (ok, reply), = ask(submitter, f"amsip/{ROBOT}/jobs", json.dumps(JOB))
        assert ok and reply == {"accepted": True, "id": "j0001", "errors": []}
        (ok, st), = ask(submitter, f"amsip/{ROBOT}/jobs/j0001/cancel", "")
        assert ok and st["state"] == "cancelled"
        assert [k for k, _ in daemon.queries] == [f"amsip/{ROBOT}/jobs",
                                                   f"amsip/{ROBOT}/jobs/j0001/cancel"]
    finally:
        submitter.close()


def test_a_certificate_the_rules_do_not_name_gets_nothing(certs, lab):
    daemon, ep = lab
    other = client(certs, ep, "intruder")  # the lab CA signed it: it connects, and is denied all
    try:
        samples: list = []
        _subscribe(other, samples)
        assert ask(other, f"amsip/{ROBOT}/config") == []
        assert ask(other, f"amsip/{ROBOT}/jobs", json.dumps(JOB)) == []
        assert samples == [] and daemon.queries == []
    finally:
        other.close()


def test_a_client_without_a_certificate_of_the_lab_ca_is_not_let_in(certs, lab, tmp_path):
    _, ep = lab
    conf = zenoh.Config()
    for k, v in (("mode", "client"), ("connect/endpoints", [ep]), ("listen/endpoints", []),
                 ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False),
                 ("transport/link/tls/root_ca_certificate", str(certs / "ca.pem"))):
        _set(conf, k, v)
    with pytest.raises(Exception):  # no client certificate: the TLS handshake fails
        zenoh.open(conf).close()


@pytest.mark.integration
@pytest.mark.untimed  # who may submit: the replies and the jobs listed
def test_the_real_daemon_behind_the_router(certs, tmp_path):
    """``amsipd run --idle`` of the planar simulation behind the router: the watcher follows
    the job topic and its submit never becomes a job; the submitter's does."""
    robot, job = "planar4-sim", json.dumps({"name": "acl", "path": {
        "kind": "polyline", "points_m": [[0.10, 1.40], [0.20, 1.40]], "speed_m_s": 0.075}})
    lab_ep = f"tls/127.0.0.1:{free_port()}"
    with real_daemon(tmp_path / "daemon.log") as daemon_ep:
        r = router(certs, daemon_ep, lab_ep)
        watcher = client(certs, lab_ep, "lab-watcher-1")
        submitter = client(certs, lab_ep, "lab-submitter")
        try:
            samples: list = []
            watcher.declare_subscriber(f"amsip/{robot}/job", lambda s: samples.append(
                json.loads(s.payload.to_string())))
            assert wait_for(lambda: samples, timeout_s=10.0)
            assert ask(watcher, f"amsip/{robot}/jobs", job) == []
            assert ask(submitter, f"amsip/{robot}/jobs/*") == []  # no job came of it
            assert all(s["state"] == "idle" for s in samples)
            (ok, reply), = ask(submitter, f"amsip/{robot}/jobs", job)
            assert ok and reply["accepted"] is True, reply
            assert [st["id"] for _, st in ask(submitter, f"amsip/{robot}/jobs/*")] == [reply["id"]]
        finally:
            submitter.close()
            watcher.close()
            r.close()
