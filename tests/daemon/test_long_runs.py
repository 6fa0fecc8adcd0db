"""A service runs for days, so nothing of the daemon's grows with the run's
length: the simulated arm's record of commands is a fixed ring, the frame records keep a bounded
decimated copy (rows, camera views, maps) and stream every row to ``DIR/log.csv`` as the run
goes, from a thread of their own that never holds up the frame loop; the viewer process keeps a
bounded timing record. (The 30-minute measurement is ``bench/bench_memory.py``.)
"""

from __future__ import annotations

import csv
import json
import pickle
import threading
import time
import tracemalloc
from types import SimpleNamespace

import numpy as np
import pytest

from amsipd.cli import main
from helpers import ROOT
from helpers.clock import FakeClock

pytestmark = pytest.mark.integration  # long runs: the daemon, and memory over 100,000 frames

CONFIG = ROOT / "config" / "planar4_sim.yaml"


def grown_bytes(fn) -> int:
    """What ``fn()`` left allocated (tracemalloc), in bytes."""
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        fn()
        return tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()


# --------------------------------------------------------------------------- the simulated arm
@pytest.mark.alongside  # no daemon: the driver's ring on a fake clock, memory by tracemalloc
def test_the_simulated_arm_keeps_a_fixed_ring_of_commands(planar):
    """Six times its capacity in commands after the first fill leave nothing allocated; the
    ring still holds the newest ones in order, each with its time, kind and a copy. The ring is
    the driver's own class at a capacity of 4,096 (a write costs the simulated arm ~0.2 ms:
    120,000 commands through the shipped 32,768 took 25 s for the same claim); the shipped one
    keeps at least 10,000."""
    from drivers.pa10_sim import SimArm
    from drivers.pa10_sim.arm import COMMANDS_KEPT, CommandRecord

    assert COMMANDS_KEPT >= 10_000 and len(SimArm(planar.arm, {}).commands.t_s) == COMMANDS_KEPT
    capacity = 4096
    clock = FakeClock()
    d = SimArm(planar.arm, {}, clock=clock)
    d.commands = CommandRecord(planar.arm.n, capacity)
    d.configure()
    d.activate()
    qdot = np.zeros(4)

    def write(count):
        for _ in range(count):
            clock.step(0.01)
            qdot[0] = clock.t * 1e-6
            d.write(qdot)

    write(capacity + 1000)
    grown = grown_bytes(lambda: write(6 * capacity))
    assert grown < 100_000, f"{grown / 1e6:.1f} MB more after {6 * capacity} commands"
    d.stop()
    cmds = list(d.commands)
    assert len(cmds) == len(d.commands) == capacity
    assert cmds[-1][1] == "stop" and all(c[1] == "write" for c in cmds[:-1])
    times = np.array([c[0] for c in cmds])
    assert np.all(np.diff(times) >= 0) and times[-1] == clock.t
    np.testing.assert_allclose([c[2][0] for c in cmds[-5:-1]], times[-5:-1] * 1e-6)
    assert cmds[-2][2] is not qdot  # a copy, not the caller's buffer


# --------------------------------------------------------------------------- frame records
def fake_frame(k: int, t: float, image: bool = True):
    q = np.array([1.0, -2.0, 1.0, 2.5]) + 1e-4 * k
    idx = SimpleNamespace(E=1.0 + k, U=0.0, S=1.0 + k)
    res = SimpleNamespace(S=2.0, q_target=q + 0.01, q_best=q + 0.02)
    wp = SimpleNamespace(grid=np.zeros((40, 40), np.int8), grid_origin_m=(0.0, 0.0), grid_h_m=0.01)
    frame = SimpleNamespace(image=np.zeros((48, 64), np.uint8) if image else None)
    perceived = SimpleNamespace(frame=frame, polylines_px=[], workpiece=wp)
    return t, q, idx, res, perceived


@pytest.mark.alongside  # no daemon: the frame records fed 100,000 frames, memory by tracemalloc
def test_frame_records_stay_bounded_over_a_long_run():
    """100,000 frames (50 minutes at 33 Hz) with a camera view: the rows, views and maps kept
    in memory stop growing, and what is kept still spans the whole run."""
    from amsipd.runtime.frame_loop import FrameRecords

    rec = FrameRecords()

    def add(k0, k1):
        for k in range(k0, k1):
            t, q, idx, res, p = fake_frame(k, k / 33.0)
            rec.add(t, q, idx, res, p, lambda: np.ones((40, 40), bool))

    add(0, 10_000)
    grown = grown_bytes(lambda: add(10_000, 100_000))
    assert grown < 1_000_000, f"{grown / 1e6:.1f} MB more after 90,000 frames"
    a = rec.arrays()
    assert len(a["t"]) <= 20_000 and a["t"][0] == 0.0 and a["t"][-1] > 0.99 * 99_999 / 33
    assert np.all(np.diff(a["t"]) > 0)
    assert a["q"].shape == (len(a["t"]), 4) and np.isfinite(a["q_best"]).all()
    assert 6 <= len(rec.views) <= 32 and len(rec.maps) == len(rec.views)
    assert rec.views[0][0] == 0.0 and rec.views[-1][0] > 0.9 * 99_999 / 33


class StuckSink:
    """A report sink whose batches wait until the test lets them go (a disk that hangs)."""

    def __init__(self):
        self.release = threading.Event()
        self.rows = 0
        self.closed = False
        self.caller = threading.current_thread()  # the test's: the frame loop's stand-in

    def add(self, rows):
        assert threading.current_thread() is not self.caller, "the frame loop called the sink"
        self.release.wait(30.0)
        self.rows += len(rows)

    def close(self):
        self.closed = True


@pytest.mark.alongside  # no daemon: the records' queue and a stuck sink
def test_a_stuck_sink_never_holds_up_the_frame_loop():
    """The frame loop's add() is a queue append even while the sink hangs: 3,000 frames go in
    with the sink stuck in its first batch; rows that find the queue full are dropped and
    counted, never waited for; the rest reach the sink once it is let go."""
    from amsipd.runtime.records import FrameRecords

    sink = StuckSink()
    rec = FrameRecords(sink, pending_max=500, write_every_s=0.01)
    for k in range(3000):
        t, q, idx, res, p = fake_frame(k, k / 33.0, image=False)
        rec.add(t, q, idx, res, p)
    assert sink.rows == 0 and not sink.release.is_set()  # all 3,000 in while the sink hung
    sink.release.set()
    rec.close()
    assert sink.closed and rec.error is None
    assert sink.rows + rec.dropped == 3000 and rec.dropped > 0
    assert sink.rows <= 2 * 500  # the batch it hung in and the queue, no more


@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process; the files' contents, frames counted with a 8 % margin
def test_run_out_streams_log_csv_while_the_run_goes(tmp_path):
    """``amsipd run --out DIR``: DIR/log.csv grows during the run (not written at the end from
    rows kept in memory); at the end it has every frame, the same columns as before, and
    summary.json agrees with the rows read back from it."""
    from amsipd.core.world import load_world
    from amsipd.offline.runlog import Trace, path_distance_m, summarize

    out = tmp_path / "run"
    result = {}
    argv = ["run", "--config", str(CONFIG), "--duration", "6", "--out", str(out),
            "--set", "telemetry.enabled=false", "--set", "optimizer.isolation=thread",
            "--set", "realtime.sched_fifo_priority=0", "--set", "loop.control_isolation=thread",
            # and a shared machine's stalls are not this test's:
            "--set", "supervisor.optimizer_s=2.0", "--set", "supervisor.camera_s=2.0"]
    t = threading.Thread(target=lambda: result.setdefault("code", main(argv)), daemon=True)
    t.start()
    seen = 0
    while t.is_alive():
        log = out / "log.csv"
        if log.is_file() and "code" not in result and not (out / "summary.json").exists():
            seen = max(seen, len(log.read_text().splitlines()) - 1)
        time.sleep(0.2)
    t.join()
    assert result["code"] == 0
    assert seen >= 33, f"log.csv had {seen} rows while the daemon ran"
    with open(out / "log.csv") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array([[float(c) if c else np.nan for c in r] for r in rows[1:]])
    assert header[:5] == ["t", "q1", "q2", "q3", "q4"] and header[-8:-4] == ["qd1", "qd2", "qd3", "qd4"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(body) >= 5.5 * 33
    world = load_world("paper-planar4")
    col = {h: body[:, i] for i, h in enumerate(header)}
    q = body[:, 1:5]
    x, xd = np.stack([col["x"], col["y"]], 1), np.stack([col["xd"], col["yd"]], 1)
    nan = np.full(len(body), np.nan)
    from amsipd.offline.truth import true_index

    truth = true_index(world, col["t"], q)
    np.testing.assert_allclose(col["S"], truth.S, rtol=1e-12)
    tr = Trace(col["t"], q, x, xd, col["E"], col["U"], col["S"], col["S_ga"], nan, q,
               truth.body_clear_m, truth.hand_clear_m, nan, nan)
    expect = summarize(tr, 0, float(col["t"][-1]))
    across = path_distance_m(world.scene.path.vertices_m, x)
    expect["path_error_max_m"] = float(across.max())
    expect["path_error_rms_m"] = float(np.sqrt(np.mean(across ** 2)))
    for k, v in expect.items():
        if k == "wall_time_s":  # log.csv's t has 6 decimals
            assert summary[k] == pytest.approx(v, abs=1e-6)
        elif isinstance(v, float):
            assert summary[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
        else:
            assert summary[k] == v, k


# --------------------------------------------------------------------------- the viewer process
@pytest.mark.alongside  # no daemon: the viewer process fed 300 frames, nothing timed
def test_the_viewer_keeps_a_bounded_timing_record(tmp_path, monkeypatch):
    pytest.importorskip("foxglove", reason="foxglove-sdk (extra viz) not installed")
    from amsipd.viz import viewer_process
    from helpers.viewer import frame_message, stop_viewer, viewer

    monkeypatch.setattr(viewer_process, "TIMES_KEPT", 50, raising=False)
    parent, child, t = viewer(tmp_path)
    for k in range(300):
        parent.send(frame_message(k))
    stats = stop_viewer(parent, child, t)[-1]
    assert stats[2]["frames"] == 300
    assert all(len(v) <= 50 for v in stats[1].values()), {k: len(v) for k, v in stats[1].items()}
    assert len(stats[1]["arrays"]) == 50
    pickle.dumps(stats)  # plain lists, as before
