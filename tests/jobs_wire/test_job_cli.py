"""``amsipd job`` against the fake daemon of jobs_fake.py: submit (and --wait), status, list,
cancel, with their output and exit codes (amsipd.schema.jobs_wire.JobExit); and the job line
of ``amsipd watch``."""

from __future__ import annotations

import json
import threading

import pytest

pytest.importorskip("zenoh")

from amsipd.cli import build_parser, main  # noqa: E402
from amsipd.clients.watch import WatchView  # noqa: E402
from amsipd.schema.jobs_wire import JobExit  # noqa: E402
from amsipd.schema.telemetry import SCHEMA  # noqa: E402
from helpers import ROOT  # noqa: E402
from helpers.net import free_port, wait_for  # noqa: E402
from jobs_fake import FakeDaemon, problems  # noqa: E402

ROBOT = "cli-arm"
EXAMPLES = ROOT / "config" / "jobs"  # the shipped job files, run on the real daemon below
JOB_YAML = """name: tour
path:
  kind: polyline
  points_m: [[0.10, 1.40], [0.85, 1.40], [0.85, 0.65]]
  speed_m_s: 0.075
"""


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def job_file(tmp_path):
    p = tmp_path / "tour.yaml"
    p.write_text(JOB_YAML)
    return p


def job(*argv, endpoint):
    return main(["job", *argv, "--connect", endpoint, "--timeout", "2"])


def test_submit_prints_the_id_and_the_job_is_sent_as_json(endpoint, job_file, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d:
        assert job("submit", str(job_file), endpoint=endpoint) == JobExit.OK
        assert capsys.readouterr().out.strip() == f"accepted: j0001 on robot {ROBOT}"
        (key, sent), = d.queries
        doc = json.loads(sent)
        assert key == f"amsip/{ROBOT}/jobs" and problems("job", doc) == []
        assert doc == {"name": "tour", "path": {"kind": "polyline", "speed_m_s": 0.075,
                                                "points_m": [[0.1, 1.4], [0.85, 1.4], [0.85, 0.65]]}}


def test_submit_wait_json_ends_with_the_status_and_exit_0_for_done(endpoint, job_file, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=1.0):
        assert job("submit", str(job_file), "--wait", "--json", "--robot", ROBOT,
                   endpoint=endpoint) == JobExit.OK
    lines = capsys.readouterr().out.strip().splitlines()
    docs = [json.loads(x) for x in lines]  # every line is JSON
    assert docs[0] == {"accepted": True, "id": "j0001", "errors": []}  # the submit reply first
    last = docs[-1]
    assert problems("job-status", last) == [] and last["state"] == "done" and last["exit_code"] == 0


def test_submit_wait_exits_1_when_the_job_is_cancelled(endpoint, job_file, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d:
        codes = []
        t = threading.Thread(target=lambda: codes.append(
            job("submit", str(job_file), "--wait", endpoint=endpoint)))
        t.start()
        assert wait_for(lambda: "j0001" in d.jobs, timeout_s=5.0)
        assert job("cancel", "j0001", endpoint=endpoint) == JobExit.OK
        t.join(timeout=10)
    assert codes == [JobExit.NOT_DONE]
    out = capsys.readouterr().out
    assert "j0001  tour  cancelled" in out.strip().splitlines()[-1]


def test_status_and_cancel_of_an_unknown_id_exit_4(endpoint, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0):
        assert job("status", "j0099", endpoint=endpoint) == JobExit.UNKNOWN_JOB
        assert job("cancel", "j0099", endpoint=endpoint) == JobExit.UNKNOWN_JOB
    err = capsys.readouterr().err
    assert err.count("unknown job id j0099") == 2


def test_status_without_an_id_is_the_running_job_or_idle(endpoint, job_file, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d:
        assert job("status", "--json", endpoint=endpoint) == JobExit.OK
        assert json.loads(capsys.readouterr().out)["state"] == "idle"
        job("submit", str(job_file), endpoint=endpoint)
        d.advance(0.01)
        capsys.readouterr()
        assert job("status", "--json", endpoint=endpoint) == JobExit.OK
        st = json.loads(capsys.readouterr().out)
        assert st["id"] == "j0001" and st["state"] == "approaching"


def test_list_shows_every_job(endpoint, job_file, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0):
        assert job("list", endpoint=endpoint) == JobExit.OK
        assert capsys.readouterr().out.strip() == "no jobs"
        for _ in range(2):
            job("submit", str(job_file), endpoint=endpoint)
        capsys.readouterr()
        assert job("list", "--json", endpoint=endpoint) == JobExit.OK
        jobs = json.loads(capsys.readouterr().out)
        assert [j["id"] for j in jobs] == ["j0001", "j0002"]
        assert job("list", endpoint=endpoint) == JobExit.OK
        table = capsys.readouterr().out.splitlines()
        assert table[0].split() == ["id", "name", "state", "done_m", "length_m", "left_s", "queue",
                                    "reason"] and len(table) == 4


def test_a_refused_job_exits_2_with_each_reason(endpoint, job_file, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0):
        for _ in range(4):
            job("submit", str(job_file), endpoint=endpoint)
        capsys.readouterr()
        assert job("submit", str(job_file), "--json", endpoint=endpoint) == JobExit.REFUSED
    out, err = capsys.readouterr()
    assert json.loads(out)["accepted"] is False
    assert err.startswith("amsipd job: refused: job: <queue>:")


def test_a_bad_file_exits_2_naming_the_file_and_the_field_before_any_query(endpoint, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(JOB_YAML + "speed_scale: 3\ncolour: red\n")
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d:
        assert job("submit", str(bad), endpoint=endpoint) == JobExit.REFUSED
        assert job("submit", str(tmp_path / "none.yaml"), endpoint=endpoint) == JobExit.REFUSED
        assert d.queries == []
    err = capsys.readouterr().err.splitlines()
    assert any(line.startswith(f"{bad}: speed_scale:") for line in err)
    assert any(line.startswith(f"{bad}: colour:") for line in err)
    assert any(line.startswith(f"{tmp_path / 'none.yaml'}: <file>: cannot read it") for line in err)


def test_no_daemon_exits_3(endpoint, job_file, capsys):
    assert job("status", endpoint=endpoint) == JobExit.NO_DAEMON
    assert job("submit", str(job_file), endpoint=endpoint) == JobExit.NO_DAEMON
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d:
        assert job("status", "--robot", "other-arm", endpoint=endpoint) == JobExit.NO_DAEMON
        assert d.queries == []
    assert "no daemon answers for robot other-arm" in capsys.readouterr().err


def test_the_replies_of_a_session_no_config_queryable_vouches_for_are_dropped(endpoint, job_file,
                                                                              capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as d, \
            FakeDaemon(None, ROBOT, speed=0.0, connect=endpoint, config=False) as forger:
        for _ in range(2):  # the forger's j0001 is another job: two of its own
            forger._submit(b'{"name": "forged", "path": {"kind": "line", "start_m": [0, 0], '
                           b'"velocity_m_s": [0, 1], "duration_s": 1}}')
        assert wait_for(lambda: len(forger.jobs) == 2)
        assert job("submit", str(job_file), "--json", endpoint=endpoint) == JobExit.OK
        assert json.loads(capsys.readouterr().out)["id"] == "j0001"
        assert job("list", "--json", endpoint=endpoint) == JobExit.OK
        assert [j["name"] for j in json.loads(capsys.readouterr().out)] == ["tour"]
        assert job("status", "j0002", endpoint=endpoint) == JobExit.UNKNOWN_JOB  # the forger's
        assert [k for k, _ in forger.queries] and len(d.jobs) == 1  # it was asked, not heard


def test_two_daemons_for_one_robot_exit_2_naming_both(endpoint, capsys):
    with FakeDaemon(endpoint, ROBOT, speed=0.0) as a, \
            FakeDaemon(None, ROBOT, speed=0.0, connect=endpoint) as b:
        assert wait_for(lambda: job("list", endpoint=endpoint) == JobExit.REFUSED, timeout_s=5.0)
        err = capsys.readouterr().err
        assert a.zid in err and b.zid in err and a.queries == [] == b.queries


@pytest.mark.parametrize("path", sorted(EXAMPLES.iterdir()), ids=lambda p: p.name)
def test_the_shipped_job_files_are_jobs(path):
    from amsipd.clients.jobs import read_job_file

    doc = read_job_file(path)  # ConfigError naming the file and the field otherwise
    assert problems("job", doc) == []


def test_every_action_takes_json_and_the_common_options():
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    actions = next(a for a in sub.choices["job"]._actions if a.__class__.__name__ == "_SubParsersAction")
    assert set(actions.choices) == {"submit", "status", "cancel", "list"}
    for p in actions.choices.values():
        opts = {o for a in p._actions for o in a.option_strings}
        assert {"--robot", "--connect", "--json", "--timeout"} <= opts


def _job_sample(seq: int, **kw) -> dict:
    st = {"id": "j0007", "name": "tour", "state": "tracking", "progress_m": 0.5, "length_m": 2.0,
          "time_left_s": 20.0, "queue_position": 0, "submitted_t": 1.0, "started_t": 2.0,
          "ended_t": None, "exit_code": None, "reason": None, "cancel_requested": False}
    st.update(kw)
    return {**st, "schema": SCHEMA, "robot_id": "r1", "zid": "z1", "seq": seq}


def test_watch_shows_the_job_and_its_progress_bar():
    view = WatchView(start=0.0)
    view.feed("amsip/r1/job", 1.0, _job_sample(0))
    page = "\n".join(view.lines(1.0))
    assert "  job:    j0007 tour tracking [#####               ] 0.500/2.000 m (25%)  20.0 s left" in page
    assert "job=j0007:tracking:25%" in view.summary(1.0)[0]
    view.feed("amsip/r1/job", 1.1, _job_sample(1, id=None, name=None, state="idle",
                                                progress_m=0.0, length_m=0.0, time_left_s=None,
                                                queue_position=None))
    assert "  job:    idle" in view.lines(1.1) and "job=idle" in view.summary(1.1)[0]


@pytest.mark.integration
@pytest.mark.untimed  # the CLI's exit codes and the jobs' states
def test_the_cli_against_the_real_daemon(tmp_path, capsys):
    """``amsipd run --idle`` of the planar simulation: a job to done (--wait, exit 0), a job
    cancelled while it runs (--wait exits 1), an unknown id (exit 4)."""
    from jobs_fake import real_daemon

    short, long = EXAMPLES / "planar4-underside.yaml", EXAMPLES / "planar4-first-corner.json"
    with real_daemon(tmp_path / "daemon.log") as ep:
        assert job("submit", str(short), "--wait", "--json", endpoint=ep) == JobExit.OK
        last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert last["state"] == "done" and last["exit_code"] == 0
        assert problems("job-status", last) == []
        codes = []
        t = threading.Thread(target=lambda: codes.append(job("submit", str(long), "--wait",
                                                             "--json", endpoint=ep)))
        t.start()

        def state() -> str | None:
            job("status", "--json", endpoint=ep)
            lines = capsys.readouterr().out.strip().splitlines()
            return json.loads(lines[-1]).get("state") if lines else None
        assert wait_for(lambda: state() == "tracking", timeout_s=30.0, step_s=0.3)
        assert job("cancel", "j0002", endpoint=ep) == JobExit.OK
        t.join(timeout=60)
        assert codes == [JobExit.NOT_DONE]
        assert job("status", "j0002", "--json", endpoint=ep) == JobExit.OK
        st = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert st["state"] == "cancelled" and 0 < st["progress_m"] < st["length_m"]
        assert job("status", "j0999", endpoint=ep) == JobExit.UNKNOWN_JOB
