"""The pieces both child processes share: the record codec (a dataclass to a shared-memory record
and back), the one workpiece packing (with and without the safety layer's field) and its one
capacity, the optimizer's result board as the control loop reads it, and the child-process
helper (the lifeline, the stop of a child that does not leave, the exit text)."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from amsipd.core.model import HandPath, Workpiece
from amsipd.errors import AmsipError
from amsipd.runtime.child import Child, argv, exit_text, is_stopped, parse_args
from amsipd.runtime.codec import (CELLS_CAPACITY, RecordCodec, WorkpieceCapacity, get_text,
                                  pack_path, pack_workpiece, put_text, unpack_path,
                                  unpack_workpiece, workpiece_capacity, workpiece_dtype)
from amsipd.runtime.control_loop import ArmSample
from amsipd.runtime.control_shm import arm_codec
from amsipd.runtime.results import OptimizerResult, ResultBoard


def result(seq: int, n: int = 4, q_best=None) -> OptimizerResult:
    return OptimizerResult(seq, 100.0 + seq, 0.5 * seq, np.arange(n) * 0.1 + seq, 1.5, 1.25,
                           0.5, 0.25, 7 + seq, 1.0, 0.003, 2, 3, q_best)


def test_a_dataclass_goes_through_its_record_and_back():
    codec = RecordCodec(OptimizerResult, {"q_target": (4,), "q_best": (4,)})
    rec = codec.record()
    r = result(3, q_best=np.array([0.1, -0.2, 0.3, -0.4]))
    codec.pack(r, rec)
    back = codec.unpack(rec[0])
    assert back.seq == 3 and back.generation == 10 and back.source == 2
    assert isinstance(back.seq, int) and isinstance(back.S, float)
    np.testing.assert_array_equal(back.q_target, r.q_target)
    np.testing.assert_array_equal(back.q_best, r.q_best)
    codec.pack(result(4), rec)  # no GA best yet: NaN in the record
    assert np.isnan(codec.unpack(rec[0]).q_best).all()


def test_the_arm_sample_record_carries_its_extra_fields():
    codec = arm_codec(3)
    rec = codec.record()
    s = ArmSample(12.5, 3.25, np.array([0.1, 0.2, 0.3]), np.zeros(3), np.array([1.0, -1.0, 0.5]),
                  True, 0.75, 1e-4)
    codec.pack(s, rec)
    rec[0]["cycles"] = 9
    back = codec.unpack(rec[0])
    assert back.held is True and back.rate == 0.75 and back.t_path == 3.25
    np.testing.assert_array_equal(back.command, s.command)
    assert int(rec[0]["cycles"]) == 9 and "lifecycle" in rec.dtype.names


def test_a_field_without_a_record_type_is_refused():
    with pytest.raises(TypeError, match="q_target"):
        RecordCodec(OptimizerResult, {"q_best": (4,)})


def test_text_is_cut_to_its_field():
    from amsipd.runtime import shm

    rec = np.zeros(1, shm.record_dtype(("length", "i8"), ("message", "u1", (8,))))
    put_text(rec[0], "a line longer than eight bytes")
    assert get_text(rec[0]) == "a line l"


def planar_workpiece(version: int = 5) -> Workpiece:
    grid = (np.arange(12, dtype=np.int8) % 3).reshape(3, 4)
    sdf = np.linspace(-0.1, 0.2, 12, dtype=np.float32).reshape(3, 4)
    return Workpiece(np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]]), np.zeros((1, 2, 3)), grid,
                     (0.25, -0.5), 0.01, version, sdf, 0.3)


def test_one_workpiece_packing_with_and_without_the_field():
    wp = planar_workpiece()
    cap = WorkpieceCapacity(8, 2, 64)
    for field in (True, False):
        rec = np.zeros(1, workpiece_dtype(cap, field=field))
        pack_workpiece(wp, rec, "the test")
        for copy in (True, False):
            back = unpack_workpiece(rec[0], copy=copy)
            assert back.version == 5 and back.grid_origin_m == (0.25, -0.5) and back.grid_h_m == 0.01
            np.testing.assert_array_equal(back.polygon_m, wp.polygon_m)
            np.testing.assert_array_equal(back.grid, wp.grid)
            if field:
                np.testing.assert_array_equal(back.sdf_m, wp.sdf_m)
                assert back.sdf_far_m == pytest.approx(0.3)
            else:  # the optimizer's record: the Workpiece's default field (none)
                assert back.sdf_m.shape == (1, 1) and back.sdf_far_m == 0.0
    views = unpack_workpiece(rec[0], copy=False)
    assert np.shares_memory(views.grid, rec)  # the control process's: views, no copy
    assert not np.shares_memory(unpack_workpiece(rec[0], copy=True).grid, rec)


def test_a_workpiece_over_the_capacity_is_refused_naming_it():
    rec = np.zeros(1, workpiece_dtype(WorkpieceCapacity(8, 2, 10)))
    with pytest.raises(AmsipError, match=r"exceeds the control process's shared memory \(8, 2, 10"):
        pack_workpiece(planar_workpiece(), rec, "the control process")


def test_one_capacity_fits_every_workpiece_and_the_map():
    wp = planar_workpiece()
    big = Workpiece(np.zeros((5000, 2)), np.zeros((70, 2, 3)), np.zeros((1, 1), np.int8))
    cap = workpiece_capacity(wp, big, map_cells=CELLS_CAPACITY + 7)
    assert cap == WorkpieceCapacity(5000, 70, CELLS_CAPACITY + 7)
    assert workpiece_capacity(wp).cells == CELLS_CAPACITY


def test_the_path_goes_through_its_record():
    from amsipd.runtime.codec import path_dtype

    path = HandPath(np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.2]]), np.array([0.0, 0.1, 0.3]), 0.02, 15.0)
    rec = np.zeros(1, path_dtype(2))
    pack_path(path, 4, rec)
    back = unpack_path(rec[0])
    assert int(rec[0]["version"]) == 4 and back.duration_s == 15.0 and back.speed_m_s == 0.02
    np.testing.assert_array_equal(back.vertices_m, path.vertices_m)


def test_the_result_board_is_read_by_each_reader_itself():
    board = ResultBoard(4)
    try:
        other = ResultBoard.attach(4, board.fd, board.size)  # as a child maps it
        targets, whole = other.targets(), board.reader()
        assert targets() is None and whole() is None  # nothing published yet
        board.publish(result(1))
        t = targets()
        assert t.seq == 1 and t.t_done_s == 101.0
        np.testing.assert_array_equal(t.q_target, result(1).q_target)
        q_target = t.q_target
        board.publish(result(2))
        assert targets() is t and t.seq == 2 and t.q_target is q_target  # in place, no allocation
        assert whole().seq == 2 and whole().generation == 9
    finally:
        board.close()


def test_child_arguments_keep_values_that_start_with_a_dash():
    a = parse_args("p", argv(q_start="-0.5,1", fd=3), ("--q-start",), ("--fd",))
    assert a.q_start == "-0.5,1" and a.fd == 3


def test_exit_text():
    assert exit_text(3) == "exit code 3"
    assert exit_text(-signal.SIGKILL) == "killed by SIGKILL"
    assert exit_text(-200) == "killed by signal 200"


CHILD = """
import os, sys, time
fd = int(sys.argv[1])
if sys.argv[2] == "sleep":
    time.sleep(60)
first, second = os.read(fd, 1), os.read(fd, 1)  # a wake-up byte, then the end of file
sys.exit(0 if first == b"\\0" and second == b"" else 5)
"""


@pytest.fixture
def child_module(tmp_path, monkeypatch):
    """A module the child helper starts with ``python -m``: it sleeps, or reads its lifeline."""
    (tmp_path / "amsipd_test_child.py").write_text(CHILD)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    c = Child("the test child", "amsipd_test_child")
    yield c
    if c.running():
        c.proc.kill()
        c.proc.wait()


def test_a_child_leaves_at_the_end_of_its_lifeline(child_module):
    c = child_module
    c.start([str(c.lifeline_fd()), "read"])
    c.wake()  # one byte: the child reads it, then waits for the next
    c.close_lifeline()  # end of file: it leaves
    c.stop(timeout_s=10.0)
    assert c.ended() == "exit code 0"


def test_a_stopped_child_is_killed_at_once(child_module):
    """A child that cannot leave (SIGSTOPped) is killed without waiting out the bound."""
    c = child_module
    c.start([str(c.lifeline_fd()), "sleep"])
    c.proc.send_signal(signal.SIGSTOP)
    t_end = time.monotonic() + 5
    while not is_stopped(c.proc.pid) and time.monotonic() < t_end:
        time.sleep(0.01)
    assert c.stopped()
    t0 = time.monotonic()
    c.stop(timeout_s=30.0, kill_wait_s=5.0)
    assert time.monotonic() - t0 < 10.0
    assert c.ended() == "killed by SIGKILL"
