"""The optimizer workers: a round trip through the child process (results, the workpiece
reaching it, live GA retuning), and a child that dies, hangs or fails to start reported in bounded
time, leaving nothing behind."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from amsipd.core.model import Workpiece
from amsipd.errors import OptimizerError
from amsipd.preview.pipeline import start_configuration
from amsipd.runtime.worker import ProcessWorker, ThreadWorker
from amsipd.schema.robot_scene import GAConfig

pytestmark = pytest.mark.integration  # every test here runs the optimizer process


@pytest.fixture
def proc_worker(planar):
    w = ProcessWorker("paper-planar4", None, planar.arm.n, planar.scene.workpiece, stall_s=0.3)
    w.start(threading.Event(), 120.0)
    try:
        yield w
    finally:
        w.stop(0.5)


def wait_result(w, after_seq=0, timeout_s=3.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        r = w.latest()
        if r is not None and r.seq > after_seq:
            return r
        time.sleep(0.005)
    raise AssertionError("no result in time")


def test_round_trip_through_the_child(planar, proc_worker):
    q = start_configuration(planar, 0)
    wp = planar.scene.workpiece
    proc_worker.request(0.5, q, wp)
    r = wait_result(proc_worker)
    assert r.t_path_s == 0.5 and r.q_target.shape == (4,) and np.isfinite(r.q_target).all()
    assert r.S > 0 and r.workpiece_version == wp.version and r.eval_time_s > 0
    assert proc_worker.health(time.monotonic()) is None
    # a new workpiece version reaches the child with the next request
    wp2 = Workpiece.of_polygon(wp.polygon_m + [0.0, 0.05], planar.scene.dh_m, len(planar.scene.v),
                               version=wp.version + 1)
    proc_worker.request(0.6, q, wp2)
    r2 = wait_result(proc_worker, r.seq)
    assert r2.workpiece_version == wp.version + 1 and r2.t_path_s == 0.6


def test_live_ga_retune_reaches_the_child(planar, proc_worker):
    q = start_configuration(planar, 0)
    seq = 0
    for k in range(5):
        proc_worker.request(0.1 * k, q, planar.scene.workpiece)
        r = wait_result(proc_worker, seq)
        seq = r.seq
    assert r.generation >= 5
    size = planar.config.scene.optimizer.population + 20  # another size than the scene's
    proc_worker.retune(GAConfig(population=size, random_immigrants=10))  # a new size restarts it
    proc_worker.request(1.0, q, planar.scene.workpiece)
    r2 = wait_result(proc_worker, r.seq)
    assert r2.generation < r.generation


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_a_child_that_dies_is_reported_at_once(planar, proc_worker):
    pid = proc_worker.proc.pid
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    while proc_worker.health(time.monotonic()) is None:
        assert time.monotonic() - t0 < 0.5, "death not seen within 0.5 s"
        time.sleep(0.005)
    assert "killed by SIGKILL" in proc_worker.health(time.monotonic())
    t1 = time.monotonic()
    proc_worker.stop(0.5)
    assert time.monotonic() - t1 < 0.2 and _gone(pid)


def test_a_child_that_hangs_is_reported_and_killed_in_bounded_time(planar, proc_worker):
    pid = proc_worker.proc.pid
    proc_worker.request(0.0, start_configuration(planar, 0), planar.scene.workpiece)
    os.kill(pid, signal.SIGSTOP)
    t0 = time.monotonic()
    while (why := proc_worker.health(time.monotonic())) is None:
        assert time.monotonic() - t0 < 0.3 + 0.2, "the stall not seen in time"
        time.sleep(0.005)
    assert "no life" in why and "limit 0.3 s" in why
    t1 = time.monotonic()
    proc_worker.stop(0.3)  # the lifeline closed; a stopped child cannot leave: SIGKILL
    assert time.monotonic() - t1 < 1.0 and _gone(pid)


@pytest.mark.alongside  # no loop: the child fails while it starts
def test_a_child_that_fails_to_start_raises_optimizer_error(planar):
    w = ProcessWorker("no-such-scene", None, planar.arm.n, planar.scene.workpiece)
    t0 = time.monotonic()
    with pytest.raises(OptimizerError, match="failed to start: SceneNotFoundError"):
        w.start(threading.Event(), 60.0)
    assert time.monotonic() - t0 < 30.0 and _gone(w.proc.pid)


@pytest.mark.alongside  # no loop: the start is interrupted before the child is ready
def test_a_stop_request_interrupts_the_start(planar):
    w = ProcessWorker("paper-planar4", None, planar.arm.n, planar.scene.workpiece)
    stop = threading.Event()
    stop.set()
    with pytest.raises(OptimizerError, match="interrupted"):
        w.start(stop, 60.0)
    assert _gone(w.proc.pid)


def test_the_thread_worker_reports_an_exception(planar, monkeypatch):
    w = ThreadWorker(planar, None, stall_s=0.5)
    w.start(threading.Event())
    try:
        monkeypatch.setattr(w.opt, "step", lambda *a: (_ for _ in ()).throw(RuntimeError("boom")))
        w.request(0.0, start_configuration(planar, 0), planar.scene.workpiece)
        t0 = time.monotonic()
        while w.health(time.monotonic()) is None:
            assert time.monotonic() - t0 < 0.5
            time.sleep(0.005)
        assert w.health(time.monotonic()) == "the optimizer raised RuntimeError: boom"
    finally:
        w.stop()


@pytest.mark.parametrize("slow_s, fault", [(0.5, False), (30.0, True)])
def test_a_slow_frame_is_not_a_fault_a_hung_optimizer_is(planar, monkeypatch, slow_s, fault):
    """Frames of 0.5 s (above supervisor.optimizer_s, 0.3 s): the child's heartbeat thread shows
    life and results keep coming: no fault (the control loop holds the shape meanwhile). A frame
    that never ends: no new result for the progress limit (2 s here) is one."""
    from amsipd.runtime.worker import INJECT_SLOW_ENV

    monkeypatch.setenv(INJECT_SLOW_ENV, str(slow_s))
    w = ProcessWorker("paper-planar4", None, planar.arm.n, planar.scene.workpiece, stall_s=0.3)
    w.start(threading.Event(), 60.0)
    try:
        q = start_configuration(planar, 0)
        t0 = time.monotonic()
        why = None
        while time.monotonic() - t0 < 3.0 and why is None:
            w.request(0.0, q, planar.scene.workpiece)
            w.latest()
            why = w.health(time.monotonic())
            time.sleep(0.03)
        if fault:
            assert why is not None and "has produced no result for" in why, why
            assert time.monotonic() - t0 < 2.0 + 0.3
        else:
            assert why is None, why
            assert w.latest() is not None and w.latest().seq >= 3  # results kept coming
    finally:
        w.stop(0.3)


@pytest.mark.alongside  # no process: the lines on a fake clock
def test_slow_frames_are_one_line_per_interval(caplog):
    """30 slow frames over 15 s: the first line at once, the next with the count and the longest
    10 s later (one line per frame buried the log of a 500 Hz run)."""
    from amsipd.runtime.worker import SlowFrames

    t = [0.0]
    slow = SlowFrames(clock=lambda: t[0])
    with caplog.at_level("WARNING", logger="amsipd.optimizer"):
        for i in range(30):
            t[0] = 0.5 * i
            slow.note(0.2 + 0.01 * (i == 7), 0.5 * i)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert lines[0].startswith("1 optimizer frame over 0.15 s")
    assert lines[1].startswith("20 optimizer frames") and "longest 0.210 s at path time 3.50 s" in lines[1]
