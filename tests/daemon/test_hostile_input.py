"""Hostile input, each against the real thing:

- foreign text never reaches a log line raw: a Foxglove client's message that carries a forged
  daemon line (a real WebSocket client against a running daemon's Foxglove server) leaves no line
  that starts like the daemon's, and 2,000 bad binary messages give a few lines with the count;
  the formatter and :func:`hal.text.foreign` make one bounded line of any text (hypothesis);
- ``watch`` and ``record`` follow no impostor: two real Zenoh sessions under one robot id on free
  loopback ports (scouting off, explicit tcp/127.0.0.1 endpoints);
- image bombs (a PNG that claims 40000 x 40000 px, a real 20000 x 20000 PNG of a few hundred KB)
  are refused from their headers by ``surface`` and ``calibrate``: exit 2, one line, a small peak
  memory (measured with getrusage in the child).
"""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import ROOT
from helpers.net import free_port, wait_for

CONFIG = ROOT / "config" / "planar4_sim.yaml"
# a line of the daemon's log: "2026-12-17 07:54:34,037 ERROR amsipd...: " or, under journald,
# "ERROR amsipd...: "
DAEMON_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} )?(DEBUG|INFO|WARNING|ERROR|CRITICAL) "
                         r"amsipd[\w.]*: ")
FORGED = "driver sim_arm faulted: FORGED"
FLOOD = 20_000  # the filter's own test: over 25 s of its clock, every interval's rule
# the daemon's: 20 x ClientErrors.flood_messages, so the SDK's records go off and the count goes
# on apart; the rule across intervals is the filter's test above (20,000 took 10-40 s here)
DAEMON_FLOOD = 2_000


# -- item 4: foreign text in the log -------------------------------------------------------------
class FoxgloveDaemon:
    """``amsipd run`` of the shipped simulation with the Foxglove server on a free port; its
    stderr (the viewer process's included) in a file."""

    def __init__(self, tmp: Path):
        self.ws_port = free_port()
        self.err_path = tmp / "daemon.log"
        self.err = open(self.err_path, "w+")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("NOTIFY_SOCKET", None)
        env.pop("JOURNAL_STREAM", None)
        cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
               "--set", f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]",
               "--set", "telemetry.foxglove.enabled=true",
               "--set", f"telemetry.foxglove.listen=127.0.0.1:{self.ws_port}",
               "--set", "realtime.sched_fifo_priority=0", "--duration", "120",
               # the flood loads the machine: the test is about the log, the bench
               # (bench/faults_input.py) about the daemon's timing under it
               "--set", "supervisor={control_s: 2, frames_s: 2, optimizer_s: 10, camera_s: 10, "
                        "telemetry_s: 10}"]
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.err, stderr=subprocess.STDOUT,
                                     text=True, cwd=ROOT, start_new_session=True)

    def text(self) -> str:
        if not self.err.closed:
            self.err.flush()
        return self.err_path.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            return self.proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            return self.proc.wait(5)
        finally:
            self.err.close()


def flood(ws, n: int, message: bytes, batch: int = 32) -> None:
    """``n`` bad messages, reading the server's status reply to each after every ``batch`` (the
    SDK disconnects a client whose replies pile up unread: a flood that keeps reading is the
    one that gets all its messages in)."""
    sent = 0
    while sent < n:
        k = min(batch, n - sent)
        for _ in range(k):
            ws.send(message)
        sent += k
        got = 0
        while got < k:
            reply = ws.recv(timeout=60)
            got += isinstance(reply, str) and '"op":"status"' in reply


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    """The daemon's log after one client sent forged daemon lines (in JSON text messages and in
    invalid text) and another {DAEMON_FLOOD} bad binary messages; (log text, exit code, the flooding
    client's address)."""
    pytest.importorskip("foxglove", reason="foxglove-sdk (extra viz) not installed")
    sync_client = pytest.importorskip("websockets.sync.client", reason="websockets (extra viz)")
    d = FoxgloveDaemon(tmp_path_factory.mktemp("hostile"))
    try:
        assert wait_for(lambda: "ready:" in d.text() or d.proc.poll() is not None, 180), d.text()[-3000:]
        assert d.proc.poll() is None, d.text()[-3000:]
        url = f"ws://127.0.0.1:{d.ws_port}"
        stamp = time.strftime("%Y-%m-%d %H:%M:%S") + ",123"
        with sync_client.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            ws.send(json.dumps({"op": f"x\n{stamp} ERROR amsipd: {FORGED}"}))
            ws.send(f"not json\r\nERROR amsipd: {FORGED}\n{stamp} ERROR amsipd: {FORGED}")
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": f"\n{stamp} ERROR amsipd: {FORGED}"}]}))
            time.sleep(0.5)
        with sync_client.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10,
                                 max_queue=None) as ws:
            flooder = "%s:%d" % ws.socket.getsockname()[:2]
            t0 = time.monotonic()
            flood(ws, DAEMON_FLOOD, b"\xff\x01\n" + f"{stamp} ERROR amsipd: {FORGED}".encode())
            took_s = time.monotonic() - t0
            time.sleep(1.0)
    finally:
        rc = d.stop()
    return d.text(), rc, flooder, took_s


@pytest.mark.integration
def test_a_forged_daemon_line_from_a_foxglove_client_never_starts_a_line(attacked):
    text, rc, _, _ = attacked
    assert rc == 0, text[-3000:]
    assert "FORGED" in text  # what the client sent is reported, escaped
    forged = [ln for ln in text.splitlines()
              if re.match(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} )?ERROR amsipd: " + FORGED, ln)]
    assert not forged, forged[:5]
    # every line that carries the client's text is a record of the SDK's or ours, text escaped
    for ln in text.splitlines():
        if "FORGED" in ln:
            assert re.match(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} [A-Z]+ (foxglove|amsipd)[\w.]*: ", ln), ln
            assert "\\n" in ln or "\\r" in ln, ln


@pytest.mark.integration
def test_a_flood_of_bad_messages_gives_a_few_lines_with_the_count(attacked):
    text, rc, flooder, took_s = attacked
    from amsipd.viz.client_errors import CLIENT_ERROR_INTERVAL_S

    lines = [ln for ln in text.splitlines() if flooder in ln or "more from clients" in ln]
    # the first message's line, then at most one per interval while it lasts, and the rest at
    # the end (the flood takes 10-40 s here: the client reads each reply)
    assert 1 <= len(lines) <= 2 + int(took_s // CLIENT_ERROR_INTERVAL_S) + 1, (took_s, lines)
    # every message counted: the flooder's own (its records), and those counted while the
    # SDK's records were off (only the flooder was sending then)
    own = [int(n) for ln in lines for n in re.findall(re.escape(flooder) + r":? [^;]*?(\d+) in all", ln)]
    apart = [int(n) for ln in lines for n in re.findall(r"(\d+) more from clients", ln)]
    assert max(own, default=0) + sum(apart) == DAEMON_FLOOD, lines


UNSAFE_CATEGORIES = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}


def _one_safe_line(text: str) -> bool:
    import unicodedata

    return len(text.splitlines()) <= 1 and not any(
        unicodedata.category(c) in UNSAFE_CATEGORIES for c in text)


@given(value=st.one_of(st.text(), st.binary(), st.integers()), limit=st.integers(0, 400))
@settings(max_examples=400, deadline=None)
def test_foreign_text_is_one_bounded_line(value, limit):
    from hal.text import foreign

    out = foreign(value, limit)
    assert _one_safe_line(out) and len(out) <= limit + 32, repr(out)
    if isinstance(value, str) and len(value) <= limit and value.isascii() and value.isprintable() \
            and "\\" not in value:
        assert out == value  # plain text comes through as it is


def test_foreign_escapes_what_would_split_or_steer_a_line():
    from hal.text import foreign

    assert foreign("a\nb\rc\x1b[2Jd\u2028e\u202ef\\g") == "a\\nb\\rc\\x1b[2Jd\\u2028e\\u202ef\\\\g"
    assert foreign(b"\xff\x00ok") == "\\xff\\x00ok"
    assert foreign("x" * 1000, 10) == "x" * 10 + "...(1000 chars)"


@given(msg=st.text(), arg=st.text(), name=st.text(min_size=1))
@settings(max_examples=300, deadline=None)
def test_the_formatter_makes_one_line_of_any_record(msg, arg, name):
    from hal.text import OneLineFormatter

    fmt = OneLineFormatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    rec = logging.LogRecord(name, logging.ERROR, __file__, 1, "%s " + msg.replace("%", "%%"), (arg,), None)
    assert _one_safe_line(fmt.format(rec))


def test_the_formatter_keeps_a_traceback_apart():
    from hal.text import OneLineFormatter

    fmt = OneLineFormatter("%(levelname)s %(name)s: %(message)s")
    try:
        raise ValueError("x\nERROR amsipd: FORGED")
    except ValueError:
        rec = logging.LogRecord("amsipd", logging.ERROR, __file__, 1, "failed: %s", ("a\nb",), sys.exc_info())
    first, *rest = fmt.format(rec).splitlines()
    assert first == "ERROR amsipd: failed: a\\nb" and rest
    assert all(ln.startswith("  | ") for ln in rest), rest


def test_the_cli_installs_the_formatter(capfd):
    code = ("import logging; from amsipd.cli import setup_logging; setup_logging(); "
            "logging.getLogger('amsipd').error('x %s', 'a\\nERROR amsipd: FORGED\\x1b[2J')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].endswith("ERROR amsipd: x a\\nERROR amsipd: FORGED\\x1b[2J"), r.stderr


def test_a_long_value_quoted_in_an_error_is_one_bounded_line(tmp_path, capsys):
    """A configuration value of 100,000 characters with line separators in it, quoted by the
    schema's error: one line of at most LINE_LIMIT characters and the length it had."""
    import yaml

    from amsipd.cli import main
    from hal.text import LINE_LIMIT

    data = yaml.safe_load(CONFIG.read_text())
    data["robot_id"] = "x\u2028" * 50_000 + "\n"
    bad = tmp_path / "long.yaml"
    bad.write_text(yaml.safe_dump(data))
    assert main(["check-config", str(bad)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and len(lines[0]) <= LINE_LIMIT + 32 and lines[0].endswith(" chars)"), lines[0][-80:]
    assert "robot_id" in lines[0] and "\u2028" not in lines[0]


def test_client_errors_let_one_line_per_client_per_interval_through():
    """The filter on foxglove-sdk's loggers, with a clock of our own: 20,000 bad messages of one
    client in 25 s give three lines (t = 0, 10, 20 s) and the rest at the flush; each carries the
    client's count; another client has lines of its own; the text is escaped."""
    from amsipd.viz.client_errors import ClientErrors

    now = [0.0]
    f = ClientErrors(interval_s=10.0, clock=lambda: now[0])
    passed = []

    def sdk(text: str) -> None:
        rec = logging.LogRecord("foxglove.websocket.connected_client", logging.ERROR, "", 0, text, None, None)
        if f.filter(rec):
            passed.append(rec.getMessage())

    for i in range(FLOOD):
        now[0] = 25.0 * i / FLOOD
        sdk("Invalid message from 127.0.0.1:40000: Unknown binary opcode 255")
    sdk(f"Invalid message from 127.0.0.1:40001: unknown variant `x\n2026-01-01 00:00:00,000 ERROR amsipd: {FORGED}`")
    assert len(passed) == 4 and all("\n" not in p for p in passed), passed
    assert [re.search(r"(\d+) in all", p).group(1) for p in passed[:3]] == ["1", "8001", "16001"]
    assert "127.0.0.1:40001" in passed[3] and "x\\n2026" in passed[3]
    with _records("amsipd.foxglove") as got:
        now[0] = 30.0
        f.flush()
        f.flush()  # nothing more to say
    assert len(got) == 1 and "127.0.0.1:40000: 3999 (20000 in all)" in got[0], got


def test_a_flood_turns_the_sdk_records_off_and_still_counts_them():
    """Past ``flood_messages`` in an interval the SDK's loggers say they are off for its
    records (pyo3-log then builds none: 50 us a message saved), each such question counted;
    the flush at the interval's end reports the count and turns them on again."""
    from amsipd.viz.client_errors import ClientErrors

    now = [0.0]
    f = ClientErrors(interval_s=10.0, flood_messages=100, clock=lambda: now[0])
    lg = logging.getLogger("test_hostile_input.sdk")
    for _ in range(100):
        f.filter(logging.LogRecord(lg.name, logging.ERROR, "", 0, "Invalid message from 127.0.0.1:1: x", None, None))
    assert f.flooding
    assert not any(f.is_enabled_for(lg, logging.ERROR) for _ in range(900))
    assert f.is_enabled_for(lg, logging.INFO) == lg.isEnabledFor(logging.INFO)
    with _records("amsipd.foxglove") as got:
        now[0] = 5.0
        f.flush()  # the flood's interval is not over
        assert not got and f.flooding
        now[0] = 10.5
        f.flush()
    assert len(got) == 1 and "127.0.0.1:1: 99 (100 in all); and 900 more from clients" in got[0], got
    assert not f.flooding and f.is_enabled_for(lg, logging.ERROR) == lg.isEnabledFor(logging.ERROR)


class _records:
    """The messages logged on ``name`` inside the block."""

    def __init__(self, name: str):
        self.logger, self.got = logging.getLogger(name), []
        self.handler = logging.Handler()
        self.handler.emit = lambda r: self.got.append(r.getMessage())

    def __enter__(self) -> list[str]:
        self.logger.addHandler(self.handler)
        return self.got

    def __exit__(self, *exc) -> None:
        self.logger.removeHandler(self.handler)


# -- item 5: watch and record follow no impostor -------------------------------------------------
ROBOT = "hostile-arm"


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


class Publisher:
    """A session publishing under amsip/ROBOT/ at 50 Hz: the daemon's own Telemetry (token,
    config queryable, its zid in every payload), or with ``impostor`` a bare Zenoh session that
    stamps its own zid into the same payloads, declares the liveliness token of its zid and
    answers no config query."""

    def __init__(self, endpoint: str, *, listen: bool, impostor: bool = False):
        import threading

        zenoh = pytest.importorskip("zenoh")
        from amsipd.runtime.telemetry import Telemetry, TelemetrySettings
        from amsipd.schema.network import session_config
        from amsipd.schema.telemetry import SCHEMA, alive_key, key

        self.lifecycle = "IMPOSTOR" if impostor else "active"
        if impostor:
            self.session = zenoh.open(session_config("peer", [endpoint] if listen else [],
                                                     [] if listen else [endpoint]))
            self.zid = str(self.session.zid())
            self.token = self.session.liveliness().declare_token(alive_key(ROBOT, self.zid))
            seq = iter(range(10**9))

            def put(topic: str, payload: dict) -> None:
                self.session.put(key(ROBOT, topic), json.dumps(
                    {**payload, "schema": SCHEMA, "robot_id": ROBOT, "zid": self.zid, "seq": next(seq)}))
            self.put, self.tel = put, None
        else:
            settings = TelemetrySettings(listen=(endpoint,)) if listen else \
                TelemetrySettings(listen=(), connect=(endpoint,))
            self.tel = Telemetry(settings, ROBOT, {"robot_id": ROBOT, "daemon": {"scene": "paper-planar4"}})
            self.zid, self.put = self.tel.zid, self.tel.publish
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        i = 0
        while not self.stop.is_set():
            t = 0.02 * i
            self.put("status", {"t": t, "lifecycle": self.lifecycle, "faults": [], "message": self.lifecycle})
            self.put("index", {"t": t, "actual": {"E": 1.0, "U": 0.5, "S": 0.4},
                               "imaginary": {"E": 1.0, "U": 0.6, "S": 0.5}})
            i += 1
            time.sleep(0.02)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        if self.tel is not None:
            self.tel.close()
        else:
            self.token.undeclare()
            self.session.close()


@pytest.fixture
def sessions():
    made: list[Publisher] = []

    def make(*a, **k) -> Publisher:
        made.append(Publisher(*a, **k))
        return made[-1]
    try:
        yield make
    finally:
        for p in reversed(made):
            p.close()


class Lines:
    """A non-terminal stream that keeps what ``watch`` writes (from its thread)."""

    def __init__(self):
        self.parts: list[str] = []

    def write(self, text: str) -> None:
        self.parts.append(text)

    def flush(self) -> None:
        pass

    def lines(self) -> list[str]:
        return "".join(self.parts).splitlines()


def test_watch_with_two_daemons_answering_names_both_and_shows_nothing(capsys, endpoint, sessions):
    """A second session with the daemon's robot id, its own zid, token and config queryable
    (another daemon), started first: ``watch`` names both, asks for --zid, exits 2; with --zid it
    shows the one chosen, its zid on every line."""
    from amsipd.cli import main

    first = sessions(endpoint, listen=True)
    daemon = sessions(endpoint, listen=False)
    time.sleep(0.3)
    rc = main(["watch", "--connect", endpoint, "--robot", ROBOT, "--duration", "2"])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and out == "", (rc, out, err)
    assert len(lines) == 1 and first.zid in lines[0] and daemon.zid in lines[0] and "--zid" in lines[0], lines
    rc = main(["watch", "--connect", endpoint, "--robot", ROBOT, "--duration", "2.5", "--zid", daemon.zid])
    out, err = capsys.readouterr()
    shown = [ln for ln in out.splitlines() if ROBOT in ln]
    assert rc == 0 and shown and all(ln.endswith(f"zid={daemon.zid}") for ln in shown), out
    assert first.zid not in out


def test_record_with_two_daemons_answering_writes_nothing(capsys, endpoint, sessions, tmp_path):
    from amsipd.cli import main

    first = sessions(endpoint, listen=True)
    daemon = sessions(endpoint, listen=False)
    time.sleep(0.3)
    out_file = tmp_path / "rec.jsonl"
    rc = main(["record", "--connect", endpoint, "--robot", ROBOT, "--duration", "2", "--out", str(out_file)])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and not out_file.exists(), (rc, out, err)
    assert len(lines) == 1 and first.zid in lines[0] and daemon.zid in lines[0] and "--zid" in lines[0], lines


def test_watch_follows_the_daemon_not_an_impostor_that_came_first(endpoint, sessions):
    """An impostor publishes under the robot id with its own zid and token (no config
    queryable), alone, while ``watch`` prints two pages; then the daemon comes. ``watch`` shows
    the daemon (its zid on the line), never the impostor."""
    import threading

    from amsipd.clients.watch import watch

    impostor = sessions(endpoint, listen=True, impostor=True)
    buf, stop = Lines(), threading.Event()
    th = threading.Thread(target=watch, kwargs=dict(connect=endpoint, robot=ROBOT, duration_s=60,
                                                    stream=buf, stop_event=stop), daemon=True)
    th.start()
    try:
        assert wait_for(lambda: len(buf.lines()) >= 2, 15), buf.lines()  # the impostor alone
        daemon = sessions(endpoint, listen=False)
        assert wait_for(lambda: any(ln.endswith(f"zid={daemon.zid}") for ln in buf.lines()), 15), buf.lines()
    finally:
        stop.set()
        th.join(10)
    text = "\n".join(buf.lines())
    assert impostor.zid not in text and "IMPOSTOR" not in text, text


def test_record_follows_the_daemon_not_an_impostor_that_came_first(endpoint, sessions, tmp_path):
    import threading

    from amsipd.clients.record import record

    impostor = sessions(endpoint, listen=True, impostor=True)
    out_file, stop, note = tmp_path / "rec.jsonl", threading.Event(), Lines()
    th = threading.Thread(target=record, kwargs=dict(connect=endpoint, robot=ROBOT, out=out_file,
                                                     stop_event=stop, progress=note), daemon=True)
    th.start()
    try:
        time.sleep(2.0)  # the impostor alone, publishing at 50 Hz
        daemon = sessions(endpoint, listen=False)
        assert wait_for(lambda: out_file.exists() and daemon.zid in out_file.read_text(), 15)
    finally:
        stop.set()
        th.join(10)
    recs = [json.loads(ln) for ln in out_file.read_text().splitlines()]
    assert recs and all(r["payload"].get("zid") == daemon.zid or r["key"].endswith(daemon.zid) for r in recs)
    assert impostor.zid in "".join(note.parts)  # counted and named, not written


# -- item 6: image bombs -------------------------------------------------------------------------
def _png(width: int, height: int, idat: bytes) -> bytes:
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)  # 8-bit grey
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


@pytest.fixture(scope="module")
def bombs(tmp_path_factory):
    """A PNG whose header claims 40000 x 40000 px with a body of a few bytes, and a real
    20000 x 20000 grey PNG (every row there, all zero) compressed to a few hundred KB."""
    import zlib

    tmp = tmp_path_factory.mktemp("bombs")
    claim = tmp / "claims_40000.png"
    claim.write_bytes(_png(40000, 40000, zlib.compress(b"\x00" * 64)))
    z, row, parts = zlib.compressobj(9), bytes(20001), []
    for _ in range(20000):
        parts.append(z.compress(row))
    parts.append(z.flush())
    real = tmp / "real_20000.png"
    real.write_bytes(_png(20000, 20000, b"".join(parts)))
    assert real.stat().st_size < 1 << 20
    return {"claims 40000 x 40000": claim, "real 20000 x 20000": real}


MEASURED = """
import json, resource, subprocess, sys
p = subprocess.run([sys.executable, "-m", "amsipd.cli", *sys.argv[1:]], capture_output=True, text=True)
print(json.dumps({"rc": p.returncode, "stdout": p.stdout, "stderr": p.stderr,
                  "peak_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))
"""


def measured(*argv: str) -> dict:
    """``amsipd ARGV`` in a child of a child: its exit code, output and peak resident memory
    (getrusage of the waiting process's children: that one command)."""
    r = subprocess.run([sys.executable, "-c", MEASURED, *argv], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.parametrize("bomb", ["claims 40000 x 40000", "real 20000 x 20000"])
@pytest.mark.parametrize("command", ["surface", "calibrate"])
def test_an_image_bomb_is_refused_from_its_header(bombs, command, bomb, tmp_path):
    path = bombs[bomb]
    extra = ["--calib", str(ROOT / "config" / "cameras" / "sim_camera.yaml")] if command == "surface" \
        else ["--pattern", "chessboard:9x6:0.025", "--out", str(tmp_path / "cal.yaml")]
    r = measured(command, str(path), *extra)
    lines = [ln for ln in r["stderr"].splitlines() if ln.strip()]
    assert r["rc"] == 2 and len(lines) == 1 and "Traceback" not in r["stderr"], r
    assert lines[0].startswith(f"{path}: image: ") and "above the limit of 50 megapixels" in lines[0], lines
    # the interpreter with numpy, OpenCV and numba loaded peaks at 190-210 MB on these machines;
    # the smaller bomb decoded would add 400 MB (20000 x 20000 grey bytes) on top
    assert r["peak_mb"] < 330, r["peak_mb"]
    assert not (tmp_path / "cal.yaml").exists()


def test_images_within_the_limit_and_other_formats(tmp_path, capsys):
    """A good image still goes through; a format that is not sized before decoding (JPEG 2000
    here) is one line and exit 2; so is a file over the byte limit, refused before it is read."""
    import cv2
    import numpy as np

    from amsipd.cli import main
    from hal import MAX_FILE_BYTES

    calib = str(ROOT / "config" / "cameras" / "sim_camera.yaml")
    board = ROOT / "config" / "cameras" / "sim_camera_chessboard.png"
    assert main(["calibrate", str(board), "--pattern", "chessboard:9x6:0.025", "--out",
                 str(tmp_path / "c.yaml")]) in (0, 2)  # the image is read; the board is another matter
    assert "megapixels" not in capsys.readouterr().err
    jp2 = tmp_path / "x.jp2"
    cv2.imwrite(str(jp2), np.full((480, 640), 100, np.uint8))
    assert main(["surface", str(jp2), "--calib", calib]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"{jp2}: image: not an image format sized before decoding (allowed: PNG, JPEG"), err
    big = tmp_path / "big.png"
    with open(big, "wb") as fh:
        fh.write(_png(640, 480, b""))
        fh.truncate(MAX_FILE_BYTES + 1)
    assert main(["surface", str(big), "--calib", calib]) == 2
    err = capsys.readouterr().err.strip()
    assert "above the limit of 64 MiB" in err and len(err.splitlines()) == 1, err


def test_the_opencv_camera_sizes_an_image_source_before_it_opens_it(bombs):
    """The daemon's one image reader: a camera whose source is an image file (OpenCV opens it
    as a one-frame sequence) does not start on a bomb, and says why; a good image still plays."""
    pytest.importorskip("cv2")
    from drivers.opencv_camera import OpenCVCamera
    from hal import DriverConfigError, DriverFault

    for path in bombs.values():
        cam = OpenCVCamera({"source": str(path)})
        with pytest.raises(DriverFault, match="above the limit of 50 megapixels") as e:
            cam.start()
        assert len(str(e.value).splitlines()) == 1
    good = OpenCVCamera({"source": str(ROOT / "config" / "cameras" / "sim_camera_chessboard.png")})
    good.start()
    try:
        assert good.grab(None).image.shape[:2] == (480, 640)
    finally:
        good.stop()
    with pytest.raises(DriverConfigError, match="megapixels"):
        OpenCVCamera({"source": 0, "size": [20000, 20000]})


@pytest.mark.parametrize("ext, params", [(".png", []), (".jpg", []), (".jpg", ["progressive"]),
                                         (".bmp", []), (".pgm", []), (".ppm", []), (".pbm", []),
                                         (".pfm", []), (".webp", []), (".webp", ["lossless"]),
                                         (".tiff", [])])
def test_headers_give_the_size_opencv_decodes(ext, params):
    cv2 = pytest.importorskip("cv2")
    import numpy as np

    from hal.image_size import is_image, read_header

    img = (np.random.default_rng(1).random((37, 53, 3)) * 255).astype(np.uint8)
    if ext in (".pgm", ".pbm"):
        img = img[:, :, 0]
    if ext == ".pfm":
        img = img.astype(np.float32) / 255
    flags = {"progressive": [cv2.IMWRITE_JPEG_PROGRESSIVE, 1],
             "lossless": [cv2.IMWRITE_WEBP_QUALITY, 101]}.get(params[0] if params else "", [])
    ok, buf = cv2.imencode(ext, img, flags)
    data = buf.tobytes()
    h = read_header(data)
    assert (h.width, h.height) == (53, 37) == cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).shape[1::-1]
    assert is_image(data[:64])


def test_formats_not_sized_are_refused_and_videos_are_not_images(tmp_path):
    cv2 = pytest.importorskip("cv2")
    import numpy as np

    from hal.image_size import ImageRefused, is_image, read_header

    img = np.zeros((64, 64, 3), np.uint8)
    for ext in (".jp2", ".ras", ".pam", ".gif"):
        ok, buf = cv2.imencode(ext, img)
        assert ok and is_image(buf.tobytes()[:64]), ext
        with pytest.raises(ImageRefused, match="not an image format sized before decoding"):
            read_header(buf.tobytes())
    video = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    for _ in range(3):
        w.write(img)
    w.release()
    assert not is_image(video.read_bytes()[:64])
    with pytest.raises(ImageRefused, match="JPEG cut short"):
        read_header(b"\xff\xd8\xff\xe0\x00\x10JFIF")
