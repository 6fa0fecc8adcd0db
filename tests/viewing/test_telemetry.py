"""Telemetry over Zenoh on loopback only (docs/spec.md section 6): free ports, multicast scouting off."""

from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

from amsipd.errors import AmsipError, ConfigError  # noqa: E402
from amsipd.clients.plot import plot, read_recording  # noqa: E402
from amsipd.clients.record import record  # noqa: E402
from amsipd.clients.session import open_client  # noqa: E402
from amsipd.clients.watch import WatchView, watch  # noqa: E402
from amsipd.runtime.telemetry import NullTelemetry, Telemetry, TelemetrySettings  # noqa: E402
from amsipd.schema.network import zenoh_config  # noqa: E402
from amsipd.schema.telemetry import SCHEMA, TOPICS  # noqa: E402
from helpers.net import free_port, wait_for, zenoh_client as raw_session

ROBOT = "test-arm"
EFFECTIVE = {"robot_id": ROBOT, "loop": {"control_rate_hz": 100.0}, "telemetry": {"mode": "peer"}}


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def telemetry(endpoint):
    tel = Telemetry(TelemetrySettings(listen=(endpoint,)), ROBOT, EFFECTIVE)
    try:
        yield tel
    finally:
        tel.close()


@pytest.fixture
def sub_session(telemetry, endpoint):
    s = raw_session(endpoint)
    try:
        yield s
    finally:
        s.close()


def state(i: int) -> dict:
    return {"t": 0.01 * i, "q": [0.1 * i, 0.2], "qdot": [0.0, 0.0], "command": [0.0, 0.0],
            "hand": [0.5, 0.1 * i], "hand_desired": [0.5, 0.1 * i + 0.001],
            "hand_orientation": [0.0, 0.0, 0.0, 1.0], "hand_orientation_desired": [0.0, 0.0, 0.0, 1.0],
            "held": False}


# -- config -----------------------------------------------------------------------------------
def test_zenoh_config_sets_loopback_and_no_multicast():
    conf = zenoh_config(TelemetrySettings(listen=("tcp/127.0.0.1:7999",),
                                          connect=("tcp/[::1]:7998", "tcp/localhost:7997")))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]
    assert json.loads(conf.get_json("mode")) == "peer"
    # an empty listen is written out, not left to Zenoh's tcp/[::]:0 default
    conf = zenoh_config(TelemetrySettings(listen=()))
    assert json.loads(conf.get_json("listen/endpoints")) == []


@pytest.mark.parametrize("field,bad,why", [
    ("listen", "tcp/0.0.0.0:7447", "every interface"),
    ("listen", "tcp/[::]:7447", "every interface"),
    ("listen", "tcp/192.168.1.20:7447", "not a loopback"),
    ("connect", "tcp/10.0.0.5:7447", "not a loopback"),
    ("listen", "udp/127.0.0.1:7447", "only tcp"),
    ("listen", "tcp/127.0.0.1", "not an endpoint"),
    ("connect", "tcp/example.org:7447", "not an IP address"),
])
def test_zenoh_config_rejects(field, bad, why):
    kw = {field: ("tcp/127.0.0.1:7447", bad) if field == "listen" else (bad,)}
    with pytest.raises(ConfigError) as ei:
        zenoh_config(TelemetrySettings(**kw))
    idx = 1 if field == "listen" else 0
    (line,) = ei.value.problems
    assert line.startswith(f"<telemetry>: telemetry.{field}.{idx}: ")
    assert why in line and "allowed: tcp/127.0.0.1:PORT" in line


def test_zenoh_config_client_needs_connect():
    with pytest.raises(ConfigError, match="telemetry.connect"):
        zenoh_config(TelemetrySettings(mode="client"))
    with pytest.raises(ConfigError, match="telemetry.mode"):
        zenoh_config(TelemetrySettings(mode="router"))


# -- publisher / subscriber -------------------------------------------------------------------
def test_state_samples_reach_a_raw_subscriber(telemetry, sub_session):
    got = []
    sub = sub_session.declare_subscriber(f"amsip/{ROBOT}/state",
                                         lambda s: got.append((str(s.key_expr), str(s.encoding),
                                                               s.payload.to_string())))
    try:
        i = iter(range(10**6))
        assert wait_for(lambda: len(got) >= 3, action=lambda: telemetry.publish("state",
                                                                                state(next(i))))
    finally:
        sub.undeclare()
    k, enc, text = got[0]
    msg = json.loads(text)
    assert k == f"amsip/{ROBOT}/state"
    assert enc.startswith("application/json")
    assert msg["schema"] == SCHEMA and msg["robot_id"] == ROBOT
    assert set(TOPICS["state"]) <= set(msg)
    seqs = [json.loads(t)["seq"] for _, _, t in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert telemetry.errors == 0


def test_liveliness_token_and_config_queryable(telemetry, sub_session):
    alive = [str(r.ok.key_expr) for r in sub_session.liveliness().get(f"amsip/{ROBOT}/alive/*",
                                                                      timeout=2.0) if r.ok]
    assert alive == [f"amsip/{ROBOT}/alive/{telemetry.zid}"]
    assert telemetry.zid == str(telemetry.session.zid())
    replies = list(sub_session.get(f"amsip/{ROBOT}/config", timeout=2.0))
    assert len(replies) == 1 and replies[0].ok is not None
    assert json.loads(replies[0].ok.payload.to_string()) == EFFECTIVE
    # a wildcard query finds it too, answered on the concrete key
    replies = [r.ok for r in sub_session.get("amsip/*/config", timeout=2.0) if r.ok]
    assert [str(s.key_expr) for s in replies] == [f"amsip/{ROBOT}/config"]


def test_token_disappears_on_close(endpoint, sub_session, telemetry):
    telemetry.close()
    telemetry.close()  # idempotent
    assert wait_for(lambda: not [r for r in sub_session.liveliness().get(
        f"amsip/{ROBOT}/alive/*", timeout=0.5) if r.ok])
    telemetry.publish("state", state(0))  # after close: silently nothing


def test_publish_never_raises(telemetry):
    telemetry.publish("nonsense", {"x": 1})
    telemetry.publish("state", {"bad": object()})  # serialised via str(); no error
    assert telemetry.errors == 1


def test_port_in_use_is_an_amsip_error(telemetry, endpoint):
    with pytest.raises(AmsipError, match="cannot open the Zenoh session"):
        Telemetry(TelemetrySettings(listen=(endpoint,)), "other", {})


def test_open_client_errors():
    with pytest.raises(ConfigError, match="--connect"):
        open_client("tcp/0.0.0.0:7447")
    with pytest.raises(AmsipError, match="cannot connect"):
        open_client(f"tcp/127.0.0.1:{free_port()}")


# -- record / watch ---------------------------------------------------------------------------
def _publish_for(tel: Telemetry, stop: threading.Event) -> threading.Thread:
    def run():
        i = 0
        while not stop.is_set():
            tel.publish("state", state(i))
            tel.publish("index", {"t": 0.01 * i, "actual": {"E": 1.0, "U": 0.5, "S": 0.4},
                                  "imaginary": {"E": 1.0, "U": 0.6, "S": 0.5}})
            tel.publish("timing", {"t": 0.01 * i, "period_s": 0.01, "lateness_s": 1e-4})
            if i % 20 == 0:
                tel.publish("status", {"t": 0.01 * i, "lifecycle": "running", "faults": []})
            i += 1
            time.sleep(0.01)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def test_record_captures_samples(telemetry, endpoint, tmp_path):
    out = tmp_path / "sub" / "rec.jsonl"
    stop = threading.Event()
    th = _publish_for(telemetry, stop)
    try:
        n = record(connect=endpoint, robot=ROBOT, out=out, duration_s=1.0)
    finally:
        stop.set()
        th.join()
    recs = read_recording(out)
    assert n == len(recs) > 20
    keys = {r["key"] for r in recs}
    assert {f"amsip/{ROBOT}/state", f"amsip/{ROBOT}/index", f"amsip/{ROBOT}/timing"} <= keys
    assert {"key": f"amsip/{ROBOT}/alive/{telemetry.zid}", "payload": {"alive": True}}.items() <= \
        next(r for r in recs if "/alive/" in r["key"]).items()
    assert all(r["payload"].get("schema") == SCHEMA and r["payload"]["zid"] == telemetry.zid
               for r in recs if "/alive/" not in r["key"])


def test_record_stops_on_event(telemetry, endpoint, tmp_path):
    ev = threading.Event()
    threading.Timer(0.3, ev.set).start()
    t0 = time.monotonic()
    record(connect=endpoint, robot="*", out=tmp_path / "r.jsonl", duration_s=None, stop_event=ev)
    assert time.monotonic() - t0 < 2.0


def test_watch_prints_summaries(telemetry, endpoint):
    import io

    stop = threading.Event()
    th = _publish_for(telemetry, stop)
    buf = io.StringIO()
    try:
        watch(connect=endpoint, robot=ROBOT, duration_s=1.3, stream=buf)
    finally:
        stop.set()
        th.join()
    lines = buf.getvalue().splitlines()
    assert 1 <= len(lines) <= 3
    assert f"{ROBOT} running" in lines[-1] and "S_act=0.400" in lines[-1]


def stamped(payload: dict, zid: str = "z1", robot: str = ROBOT) -> dict:
    return {**payload, "schema": SCHEMA, "robot_id": robot, "zid": zid, "seq": 0}


def test_watch_view_lines():
    now = time.time()
    v = WatchView(start=now - 10)
    v.feed(f"amsip/{ROBOT}/alive/z1", now, {"alive": True})
    for i in range(10):
        v.feed(f"amsip/{ROBOT}/timing", now - 0.1 * i,
               stamped({"period_s": 0.01, "lateness_s": 1e-3 * i}))
    v.feed(f"amsip/{ROBOT}/status", now, stamped({"lifecycle": "fault", "faults": ["estop"]}))
    page = "\n".join(v.lines(now))
    assert "lifecycle fault" in page and "estop" in page and "[alive] zid z1" in page
    assert "max 9.00 ms" in page and re.search(r"timing +5\.0 Hz", page)


def test_watch_keeps_to_one_daemon_and_ignores_garbage():
    """Another session's samples under the same robot id, and garbage on amsip/**, never show:
    they are counted."""
    now = time.time()
    v = WatchView(start=now - 10)
    v.feed(f"amsip/{ROBOT}/alive/z1", now, {"alive": True})
    v.feed(f"amsip/{ROBOT}/status", now, stamped({"lifecycle": "active", "faults": []}))
    v.feed(f"amsip/{ROBOT}/status", now, stamped({"lifecycle": "FORGED", "faults": []}, zid="z9"))
    v.feed(f"amsip/{ROBOT}/alive/z9", now, {"alive": True})
    v.feed("amsip/ghost/state", now, {"t": 1})  # not of our schema
    v.feed("amsip/ghost2/state", now, "garbage")
    v.feed("amsip/ghost3/status", now, stamped({"lifecycle": "x"}, robot="someone-else"))
    page = "\n".join(v.lines(now))
    assert "lifecycle active" in page and "FORGED" not in page and "ghost" not in page.split("ignored")[0]
    assert list(v.robots) == [ROBOT]
    assert v.follower.foreign == 2 and v.follower.invalid == 3
    assert f"{ROBOT}: z9" in page


# -- plot -------------------------------------------------------------------------------------
def _synthetic(path: Path, topics=("state", "index", "timing")) -> None:
    with open(path, "w") as fh:
        for i in range(50):
            t = 0.03 * i
            pl = {"state": {"t": t, "hand": [0.5, 0.01 * i, 0.2],
                            "hand_desired": [0.5, 0.01 * i + 0.002, 0.2]},
                  "index": {"t": t, "actual": {"E": 1.0, "U": 0.5, "S": 0.3 + 0.001 * i},
                            "imaginary": {"E": 1.0, "U": 0.6, "S": 0.35 + 0.001 * i}},
                  "timing": {"t": t, "period_s": 0.03 + 1e-5 * (i % 3), "lateness_s": 1e-4 * (i % 7)}}
            for topic in topics:
                fh.write(json.dumps({"key": f"amsip/{ROBOT}/{topic}", "received_t": 1e9 + t,
                                     "payload": stamped(pl[topic])}) + "\n")


def test_plot_writes_three_figures(tmp_path):
    rec = tmp_path / "rec.jsonl"
    _synthetic(rec)
    files = plot(rec, tmp_path / "figs")
    assert sorted(p.name for p in files) == ["fig_index.png", "fig_state.png", "fig_timing.png"]
    for p in files:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_skips_missing_topics(tmp_path):
    rec = tmp_path / "rec.jsonl"
    _synthetic(rec, topics=("index",))
    notes = []
    files = plot(rec, tmp_path / "figs", note=notes.append)
    assert [p.name for p in files] == ["fig_index.png"]
    assert any("fig_timing.png skipped" in m and "'timing'" in m for m in notes)
    assert any("fig_state.png skipped" in m for m in notes)


def test_plot_skips_bad_lines_and_counts_them(tmp_path):
    """Garbage in a recording (not JSON, not a record, another schema, another session's
    samples) is skipped and counted; the rest is plotted."""
    rec = tmp_path / "bad.jsonl"
    _synthetic(rec, topics=("index",))
    with open(rec, "a") as fh:
        fh.write("{not json\n")
        fh.write('{"key": "amsip/x/state", "payload": {}}\n')
        fh.write(json.dumps({"key": f"amsip/{ROBOT}/index", "received_t": 1e9,
                             "payload": stamped({"t": 9.0}, zid="other")}) + "\n")
    notes = []
    files = plot(rec, tmp_path / "figs", note=notes.append)
    assert [p.name for p in files] == ["fig_index.png"]
    assert any("skipped 3 lines (1 not JSON, 1 not a telemetry record, 1 another session or not "
               "of our schema; the first at line 51)" in m for m in notes), notes


def test_plot_rejects_files_without_a_record(tmp_path):
    rec = tmp_path / "bad.jsonl"
    rec.write_text('{"key": "amsip/x/state", "payload": {}}\n{oops\n')
    with pytest.raises(AmsipError, match=r"bad\.jsonl: no telemetry record in it"):
        plot(rec, tmp_path, note=lambda m: None)
    empty = tmp_path / "empty.jsonl"
    empty.write_text("\n")
    with pytest.raises(AmsipError, match=r"empty\.jsonl: no telemetry record"):
        plot(empty, tmp_path)
    with pytest.raises(AmsipError, match="no such recording"):
        plot(tmp_path / "missing.jsonl", tmp_path)


def test_a_forged_config_queryable_is_not_believed(telemetry, endpoint, sub_session):
    """A second session declares the same queryable and token: a query keeps to the daemon's
    zid (the reply's replier id comes from Zenoh, not from the payload)."""
    from amsipd.clients.session import query_config

    forger = raw_session(endpoint)
    try:
        q = forger.declare_queryable(f"amsip/{ROBOT}/config",
                                     lambda query: query.reply(f"amsip/{ROBOT}/config", '{"forged": 1}'))
        tok = forger.liveliness().declare_token(f"amsip/{ROBOT}/alive/{telemetry.zid}")
        time.sleep(0.3)
        zid, conf = query_config(sub_session, ROBOT, telemetry.zid)
        assert zid == telemetry.zid and conf == EFFECTIVE
        with pytest.raises(AmsipError, match="2 sessions answer"):
            query_config(sub_session, ROBOT)
        q.undeclare()
        tok.undeclare()
    finally:
        forger.close()


# -- the fake ---------------------------------------------------------------------------------
def test_null_telemetry_records():
    import numpy as np

    with NullTelemetry(TelemetrySettings(every_n_frames=3), ROBOT, {}) as tel:
        tel.publish("state", {"t": 0.0, "q": np.zeros(3)})
        tel.publish("state", {"t": 0.1, "q": np.ones(3)})
        tel.publish("status", {"lifecycle": "running"})
        tel.publish("bogus", {})
        assert tel.count["state"] == 2 and tel.count["status"] == 1
        assert tel.last["state"]["q"] == [1.0, 1.0, 1.0] and tel.last["state"]["seq"] == 1
        assert tel.last["status"]["schema"] == SCHEMA and tel.last["status"]["robot_id"] == ROBOT
        assert tel.errors == 1
    tel.publish("state", {})
    assert tel.count["state"] == 2
