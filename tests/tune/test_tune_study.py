"""amsipd tune end to end on tiny studies (a few frames, 2-3 trials): the files it writes, a
study resumed and one killed mid-way, a cluster of two workers against this machine, and the
mistakes a user can make (issue 21)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from amsipd.cli import main
from amsipd.schema.check import check_file
from faultlib import free_port
from helpers import ROOT

# planar4's first 23 frames, GA / max at frames 0, 11 and 22: a trial is a second or so
TINY = ["--scene", "paper-planar4", "--seeds", "1", "--frames", "23", "--scan-every", "11",
        "--s-floor", "paper-planar4=2.5"]
VALUES = ("trial", "quality", "population", "feasible", "paper-planar4.ga_max_p05",
          "paper-planar4.ga_max_mean", "paper-planar4.S_min")


# one worker under pytest-xdist (--dist loadgroup): the module's reference cache and local study
# are made once
pytestmark = pytest.mark.xdist_group("tune-study")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("references")


def tune(tmp: Path, cache: Path, trials: int, *extra: str, name: str = "s") -> int:
    return main(["tune", *TINY, "--trials", str(trials), "--storage", str(tmp / f"{name}.journal"),
                 "--out", str(tmp / name), "--cache", str(cache), *extra])


def rows(out: Path) -> list[dict]:
    with open(out / "trials.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def local_two(tmp_path_factory, cache):
    """A study of 2 trials on this machine (the cluster test compares against it)."""
    tmp = tmp_path_factory.mktemp("local")
    assert tune(tmp, cache, 2) == 0
    return tmp, rows(tmp / "s")


def test_two_trials_then_resumed_to_three_leave_three_rows_and_keep_the_best(local_two, cache,
                                                                             tmp_path, capsys):
    tmp, first = local_two
    assert [r["trial"] for r in first] == ["0", "1"]
    summary = json.loads((tmp / "s" / "summary.json").read_text())
    assert summary["trials_complete"] == 2 and summary["baseline"]["trial"] == 0
    for name in ("pareto.png", "importances.png", "history.png"):
        assert (tmp / "s" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in (tmp / "s").iterdir() if p.name.startswith(".")]  # no temporary file
    best_before = summary["best"]
    # the best scene file is one check-config accepts, with the best block
    assert check_file(tmp / "s" / "best.yaml") == []
    assert main(["check-config", str(tmp / "s" / "best.yaml")]) == 0
    # resume to 3 (a copy: the module's study stays as it was for the cluster test)
    work = tmp_path / "w"
    work.mkdir()
    (work / "s.journal").write_bytes((tmp / "s.journal").read_bytes())
    assert tune(work, cache, 3) == 0
    after = rows(work / "s")
    assert len(after) == 3 and [r["trial"] for r in after] == ["0", "1", "2"]
    assert [[r[k] for k in VALUES] for r in after[:2]] == [[r[k] for k in VALUES] for r in first]
    # the resumed sampler does not draw the first study's random trial again
    params = [k for k in after[0] if k.split(".")[0] not in ("paper-planar4",) and k not in VALUES
              and not k.endswith("_s") and k not in ("frames", "ms_per_frame")]
    assert [after[2][k] for k in params] != [after[1][k] for k in params]
    best_after = json.loads((work / "s" / "summary.json").read_text())["best"]
    assert best_after["quality"] >= best_before["quality"]
    capsys.readouterr()
    assert tune(work, cache, 3, "--json") == 0  # nothing left to do: no new trial
    assert json.loads(capsys.readouterr().out)["trials_complete"] == 3 and len(rows(work / "s")) == 3


def _states(storage: Path) -> dict:
    """The study's trials by state (read while another process may write the journal)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if not storage.exists():
        return {}
    try:
        study = optuna.load_study(study_name="amsipd-tune",
                                  storage=JournalStorage(JournalFileBackend(str(storage))))
    except KeyError:
        return {}
    out: dict = {}
    for t in study.get_trials(deepcopy=False):
        out.setdefault(t.state.name, []).append(t)
    return out


def test_a_study_killed_mid_way_continues_where_it_stopped(local_two, tmp_path, cache):
    # after local_two: the reference is in the cache, the killed study's first trial is its own
    storage = tmp_path / "k.journal"
    cmd = [sys.executable, "-m", "amsipd.cli", "tune", *TINY, "--trials", "50", "--storage",
           str(storage), "--out", str(tmp_path / "k"), "--cache", str(cache), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        end = time.monotonic() + 60
        while len(_states(storage).get("COMPLETE", [])) < 1 and time.monotonic() < end \
                and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(0.3)  # into the next trial
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    proc.stderr.close()
    at_kill = _states(storage)
    done, running = len(at_kill.get("COMPLETE", [])), at_kill.get("RUNNING", [])
    assert done >= 1 and len(running) <= 1
    before = rows(tmp_path / "k")
    assert len(before) in (done - 1, done)  # trials.csv is rewritten after each trial
    assert main(["tune", *TINY, "--trials", str(done + 1), "--storage", str(storage), "--out",
                 str(tmp_path / "k"), "--cache", str(cache), "--json"]) == 0
    after = rows(tmp_path / "k")
    assert len(after) == done + 1
    assert [[r[k] for k in VALUES] for r in after[:len(before)]] == [[r[k] for k in VALUES] for r in before]
    summary = json.loads((tmp_path / "k" / "summary.json").read_text())
    assert summary["trials_complete"] == done + 1 and summary["trials_failed"] == len(running)
    if running:  # the trial the kill interrupted: failed, and its parameters ran again first
        again = [t for t in _states(storage)["COMPLETE"] if t.user_attrs.get("retry_of") is not None]
        assert [t.user_attrs["retry_of"] for t in again] == [running[0].number]
        # the parameters it had drawn when it was killed (all, or the first few of them: a kill
        # mid-way through its suggestions), the rest drawn by the retry
        assert running[0].params.items() <= again[0].params.items(), (running[0].params, again[0].params)


def test_trials_on_a_two_worker_cluster_give_the_local_values(local_two, cache, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, local = local_two
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", scheduler_port=free_port(),
                                  dashboard_address=None, worker_dashboard_address=None,
                                  silence_logs=50) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        assert tune(tmp_path, cache, 2, "--cluster", addr) == 0
        summary = json.loads((tmp_path / "s" / "summary.json").read_text())
        assert "2 workers" in summary["engine"]
    remote = rows(tmp_path / "s")
    skip = ("trial_s", "runs_s", "ms_per_frame")  # times, not values
    assert [{k: v for k, v in r.items() if k not in skip} for r in remote] == \
        [{k: v for k, v in r.items() if k not in skip} for r in local]


def _nothing_written(tmp: Path, *names: str) -> None:
    for n in names:
        assert not (tmp / n).exists(), n


def test_a_scene_that_does_not_exist_is_one_line_and_writes_nothing(tmp_path, capsys):
    rc = main(["tune", "--scene", "no-such-scene", "--trials", "1", "--storage",
               str(tmp_path / "x.journal"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "no such scene" in err and len(err.strip().splitlines()) == 1
    _nothing_written(tmp_path, "x.journal", "o")


def test_a_storage_that_cannot_be_written_is_one_line_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "plain").write_text("a file, not a folder\n")
    rc = main(["tune", *TINY, "--trials", "1", "--storage", str(tmp_path / "plain" / "x.journal"),
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "--storage" in err and "cannot write" in err
    assert len(err.strip().splitlines()) == 1
    _nothing_written(tmp_path, "o")
    (tmp_path / "dir.journal").mkdir()
    rc = main(["tune", *TINY, "--trials", "1", "--storage", str(tmp_path / "dir.journal"),
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "not a file" in err and len(err.strip().splitlines()) == 1
    _nothing_written(tmp_path, "o")


def test_a_cluster_that_does_not_answer_is_one_line_and_writes_nothing(tmp_path, capsys):
    pytest.importorskip("distributed")
    port = free_port()  # nothing listens there
    rc = main(["tune", *TINY, "--trials", "1", "--storage", str(tmp_path / "x.journal"), "--out",
               str(tmp_path / "o"), "--cluster", f"tcp://127.0.0.1:{port}",
               "--cluster-timeout", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--cluster" in err and "no Dask scheduler answered" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    _nothing_written(tmp_path, "x.journal", "o")


def test_the_docs_study_command_is_the_one_documented():
    """docs/tune.md names the command that made its figures; the study's summary says the same."""
    summary = json.loads((ROOT / "docs" / "tune" / "summary.json").read_text())
    assert summary["command"].startswith("amsipd tune ")
    assert summary["command"] in (ROOT / "docs" / "tune.md").read_text()
