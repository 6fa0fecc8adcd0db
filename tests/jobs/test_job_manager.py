"""The jobs' lifecycle without a daemon: the JobManager with a stand-in control side that records
the path orders, fed samples as the control loop would give them; the approach and a cancel's
braked path; the path record with orientations."""

from __future__ import annotations

import json
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from amsipd.core.model import HandPath
from amsipd.core.world import load_world
from amsipd.preview.pipeline import start_configuration
from amsipd.runtime.codec import pack_path, path_dtype, unpack_path_order
from amsipd.runtime.control_loop import ArmSample
from amsipd.runtime.job_checks import approach_problems, check_job, job_world
from amsipd.runtime.job_paths import approach_path, brake_time, cut_path, straight
from amsipd.runtime.jobs import SETTLE_S, JobManager
from amsipd.schema.job import JobsConfig, parse_job

B = {"name": "B", "path": {"kind": "line", "start_m": [0.5, 1.2], "velocity_m_s": [0.075, 0.0],
                           "duration_s": 4.0}}
C = {"name": "C", "path": {"kind": "waypoints", "speed_m_s": 0.075, "waypoints": [
    {"position_m": [0.7, 1.0]}, {"position_m": [0.4, 1.0]}, {"position_m": [0.4, 1.3]}]}}


@pytest.fixture(scope="module")
def planar():
    w = load_world("paper-planar4")
    return w, start_configuration(w, 0)


class Control:
    """The control side as the JobManager sees it: path orders, each with its version."""

    def __init__(self, q):
        self.orders: list[tuple] = []
        self.sample = ArmSample(0.0, 0.0, q, np.zeros(4), np.zeros(4), True)

    def use_path(self, path, restart=False):
        self.orders.append((path, restart))
        return len(self.orders)


def _at(ctl: Control, t_s: float, rate: float = 1.0) -> ArmSample:
    """A sample following the newest order at path time ``t_s``."""
    s = ctl.sample
    ctl.sample = ArmSample(s.t_mono + 0.03, t_s, s.q, s.qdot, s.command, False, rate, 0.0,
                           float("nan"), len(ctl.orders))
    return ctl.sample


def _submit(jm: JobManager, doc) -> dict:
    got, done = {}, threading.Event()

    def reply(r):
        got.update(r)
        done.set()

    jm.submit(json.dumps(doc).encode() if isinstance(doc, dict) else doc, reply)
    assert done.wait(30), "no reply"
    return got


IDX = SimpleNamespace(S=1.5)


def _until(cond, timeout_s: float = 30.0) -> bool:
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        time.sleep(0.01)
    return bool(cond())


def test_a_job_approaches_tracks_and_ends_done_then_the_arm_idles(planar):
    world, q = planar
    ctl = Control(q)
    jm = JobManager(world, ctl, JobsConfig(), 0.2, lambda: world.scene.workpiece)
    jm.start(None)  # --idle
    assert ctl.orders == [(None, False)] and jm.topic()["state"] == "idle"
    r = _submit(jm, B)
    assert r == {"accepted": True, "id": "j0001", "errors": []}
    assert jm.status("j0001")["state"] == "queued"
    jm.frame(_at(ctl, 0.0), IDX)
    approach, restart = ctl.orders[-1]
    assert restart and jm.status("j0001")["state"] == "approaching"
    np.testing.assert_allclose(approach.position(0.0), [0.1, 1.4], atol=1e-9)  # the hand
    np.testing.assert_allclose(approach.position(approach.duration_s), [0.5, 1.2], atol=1e-12)
    assert approach.duration_s == pytest.approx(np.hypot(0.4, 0.2) / 0.05)
    jm.frame(_at(ctl, approach.duration_s), IDX)  # at the end, not settled: still approaching
    assert jm.status("j0001")["state"] == "approaching"
    jm.frame(_at(ctl, approach.duration_s + SETTLE_S), IDX)
    path, restart = ctl.orders[-1]
    assert restart and path.length_m == pytest.approx(0.3)
    st = jm.frame(_at(ctl, 2.0), IDX) or jm.status("j0001")
    assert st["state"] == "tracking" and st["progress_m"] == pytest.approx(0.15)
    assert st["time_left_s"] == pytest.approx(2.0) and st["queue_position"] == 0
    jm.frame(_at(ctl, 4.0 + SETTLE_S), IDX)
    st = jm.status("j0001")
    assert st["state"] == "done" and st["exit_code"] == 0 and st["progress_m"] == pytest.approx(0.3)
    assert ctl.orders[-1] == (None, False) and jm.topic()["id"] is None
    assert jm.totals()["done"] == 1
    jm.stop()


def test_cancel_brakes_along_the_path_and_the_queue_has_its_limit(planar):
    world, q = planar
    ctl = Control(q)
    jm = JobManager(world, ctl, JobsConfig(queue=1), 0.2, lambda: world.scene.workpiece)
    jm.start(None)
    assert _submit(jm, C)["id"] == "j0001"
    jm.frame(_at(ctl, 0.0), IDX)  # approaching
    assert _submit(jm, B)["accepted"]  # waits behind it: queue position 1
    full = _submit(jm, B)
    assert not full["accepted"] and full["id"] is None
    assert full["errors"] == ["job: <queue>: 1 jobs wait already (allowed: at most jobs.queue = "
                              "1 waiting behind the running one)"]
    assert jm.status("j0002")["queue_position"] == 1
    approach = ctl.orders[-1][0]
    jm.frame(_at(ctl, approach.duration_s + SETTLE_S), IDX)  # tracking C
    path = ctl.orders[-1][0]
    st = jm.cancel("j0001")
    assert st["cancel_requested"] and st["state"] == "tracking"
    n = len(ctl.orders)
    jm.frame(_at(ctl, 1.0), IDX)  # the cut: on from the clock's time, not restarted
    cut, restart = ctl.orders[-1]
    assert len(ctl.orders) == n + 1 and not restart
    stop_s = 0.075 ** 2 / (2 * 0.2) + 0.075 * 0.05
    assert cut.length_m == pytest.approx(0.075 + stop_s, abs=1e-5)
    np.testing.assert_allclose(cut.position(0.5), path.position(0.5))  # the same path up to it
    jm.frame(_at(ctl, cut.duration_s + SETTLE_S), IDX)
    st = jm.status("j0001")
    assert st["state"] == "cancelled" and st["exit_code"] is None and "braked" in st["reason"]
    assert st["progress_m"] == pytest.approx(cut.length_m, abs=1e-3)
    # B was checked from C's end; the stand-in arm never moved: its approach is checked again
    # from where the hand is, the arm idle meanwhile, and then it starts
    assert jm.status("j0002")["state"] == "queued" and ctl.orders[-1] == (None, False)
    assert _until(lambda: not jm.queue[0].rechecking)
    jm.frame(_at(ctl, 0.0), IDX)
    assert jm.status("j0002")["state"] == "approaching"
    assert jm.cancel("j9999") is None  # unknown: the wire's error reply
    assert jm.cancel("j0001")["state"] == "cancelled"  # an ended one stays as it was
    assert [s["id"] for s in jm.statuses()] == ["j0001", "j0002"]
    jm.stop()


def test_bad_jobs_are_refused_with_their_reason_and_nothing_ordered(planar):
    world, q = planar
    ctl = Control(q)
    jm = JobManager(world, ctl, JobsConfig(), 0.2, lambda: world.scene.workpiece)
    jm.start(None)
    through = {"name": "t", "path": {"kind": "line", "start_m": [0.5, 1.2],
                                     "velocity_m_s": [0.0, 0.1], "duration_s": 6.0}}
    far = {"name": "f", "path": {"kind": "line", "start_m": [3.5, 1.2],
                                 "velocity_m_s": [0.5, 0.0], "duration_s": 2.0}}
    spatial = {"name": "s", "path": {"kind": "line", "start_m": [0.5, 1.2, 0.0],
                                     "velocity_m_s": [0.1, 0.0, 0.0], "duration_s": 2.0}}
    for doc, words in ((through, "passes through the workpiece"), (far, "cannot reach"),
                       (spatial, "3D points for the 2D robot"), (b"{oops", "bad JSON")):
        r = _submit(jm, doc)
        assert not r["accepted"] and r["id"] is None and len(r["errors"]) == 1, r
        assert words in r["errors"][0] and r["errors"][0].startswith("job: "), r
    assert ctl.orders == [(None, False)] and jm.totals()["refused"] == 4
    jm.stop()


def test_approach_turns_the_tcp_by_slerp_and_a_cut_keeps_the_orientation():
    arm = SimpleNamespace(kind="dh", task_kind="pose", m=3)
    R0 = np.eye(3)
    R1 = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # 180 deg about x
    a = straight(arm, [0.5, 0.0, 0.5], R0, [0.5, 0.01, 0.5], R1, 0.05)
    assert a.duration_s == pytest.approx(np.pi * 0.1 / 0.05)  # the turn takes longer
    half = a.rotation(a.duration_s / 2)
    assert np.degrees(np.arccos((np.trace(half) - 1) / 2)) == pytest.approx(90.0)
    np.testing.assert_allclose(a.rotation(a.duration_s), R1, atol=1e-12)
    cut = cut_path(a, a.duration_s / 4)
    np.testing.assert_allclose(cut.rotation(cut.duration_s), a.rotation(a.duration_s / 4), atol=1e-9)
    np.testing.assert_allclose(cut.position(cut.duration_s), a.position(a.duration_s / 4), atol=1e-12)
    assert straight(arm, [0.5, 0, 0.5], R1, [0.5, 0.0001, 0.5], R1, 0.05) is None  # there already


def test_the_path_record_carries_times_orientations_and_how_to_follow():
    R = np.stack([np.eye(3), np.diag([1.0, -1.0, -1.0])])
    p = HandPath(np.array([[0.0, 0, 0], [0.1, 0, 0]]), np.array([0.0, 0.1]), 0.05, 2.0,
                 np.array([0.0, 2.0]), R, np.array([[np.pi, 0.0, 0.0]]), False)
    rec = np.zeros(1, path_dtype(3))
    pack_path(p, 7, rec, restart=True)
    o = unpack_path_order(rec[0])
    assert o.version == 7 and o.restart
    for t in (0.0, 0.7, 2.0):
        np.testing.assert_allclose(o.path.rotation(t), p.rotation(t))
        np.testing.assert_allclose(o.path.position(t), p.position(t))
    pack_path(None, 8, rec)
    o = unpack_path_order(rec[0])
    assert o.path is None and o.version == 8 and not o.restart


def test_brake_time_is_none_near_the_end(planar):
    world, _ = planar
    p = world.scene.path
    assert brake_time(p, p.duration_s - 0.05, 1.0, 0.2) is None
    assert brake_time(p, 5.0, 0.0, 0.2) == pytest.approx(5.0 + 1e-6 / p.speed_m_s)  # at rest
    assert approach_path(world.arm, start_configuration(world, 0), p, 0.05) is None


def test_a_job_brings_its_own_workpiece_checked_and_put_in_use_while_it_runs(planar):
    world, q = planar
    ctl = Control(q)
    used = []
    jm = JobManager(world, ctl, JobsConfig(), 0.2, lambda: world.scene.workpiece,
                    use_workpiece=used.append)
    jm.start(None)
    box = [[0.55, 1.15], [0.65, 1.15], [0.65, 1.25], [0.55, 1.25]]  # on B's line
    r = _submit(jm, {**B, "object": {"polygon_m": box}})
    assert not r["accepted"] and "passes through the workpiece" in r["errors"][0], r
    huge = [[-40.0, -40.0], [40.0, -40.0], [40.0, 40.0], [-40.0, 40.0]]
    r = _submit(jm, {**B, "object": {"polygon_m": huge}})
    assert not r["accepted"] and "cells" in r["errors"][0], r
    away = [[p[0] + 1.5, p[1] - 0.8] for p in box]
    assert _submit(jm, {**B, "object": {"polygon_m": away}})["accepted"]
    jm.frame(_at(ctl, 0.0), IDX)
    np.testing.assert_allclose(used[0].polygon_m, away)
    a = ctl.orders[-1][0]
    jm.frame(_at(ctl, a.duration_s + SETTLE_S), IDX)
    jm.frame(_at(ctl, 4.0 + SETTLE_S), IDX)
    assert jm.status("j0001")["state"] == "done" and used[-1] is None and len(used) == 2
    jm.stop()


def test_a_queued_job_whose_approach_from_where_the_hand_stopped_fails_its_check(planar):
    world, q = planar
    ctl = Control(q)
    jm = JobManager(world, ctl, JobsConfig(), 0.2, lambda: world.scene.workpiece)
    jm.start(None)
    assert _submit(jm, B)["accepted"]  # checked from the hand at (0.10, 1.40)
    ctl.sample = ArmSample(1.0, 0.0, np.array([np.pi / 2, 0.0, -np.pi / 2, 0.0]), np.zeros(4),
                           np.zeros(4), True, path_seq=1)  # the hand at (2, 2), in the object
    jm.frame(ctl.sample, IDX)
    assert _until(lambda: jm.status("j0001")["state"] == "failed")
    st = jm.status("j0001")
    assert st["exit_code"] == 2 and "where the hand stopped" in st["reason"], st
    assert "passes through the workpiece" in st["reason"] and ctl.orders == [(None, False)]
    jm.stop()


# a slot 10 cm wide and 1.1 m deep, open below, in a job's own object: a point in it is outside
# the object and within the arm's reach, but the hand link (1 m) reaching in puts link 3's end
# and the points next to it within the nearest band of the slot's bottom corners
SLOT = [[-0.6, 0.3], [0.45, 0.3], [0.45, 1.4], [0.55, 1.4], [0.55, 0.3], [1.6, 0.3], [1.6, 1.6],
        [-0.6, 1.6]]
IN_SLOT = {"name": "slot", "object": {"polygon_m": SLOT}, "path": {
    "kind": "line", "start_m": [0.5, 1.3], "velocity_m_s": [0.0, 0.025], "duration_s": 2.0}}
BELOW_SLOT = {**IN_SLOT, "path": {**IN_SLOT["path"], "start_m": [0.5, 0.1],
                                  "velocity_m_s": [0.05, 0.0]}}


def test_a_path_the_arm_reaches_only_with_its_body_in_the_bands_is_refused_and_nothing_moves(planar):
    """Every point of the path reachable and outside the object, but no shape with S > 0 there:
    refused by the path check with that reason, before any order."""
    world, q = planar
    ctl = Control(q)
    jm = JobManager(world, ctl, JobsConfig(), 0.2, lambda: world.scene.workpiece)
    jm.start(None)
    r = _submit(jm, IN_SLOT)
    assert not r["accepted"] and r["id"] is None and len(r["errors"]) == 1, r
    e = r["errors"][0]
    assert e.startswith("job: path: the path has no shape of the arm with S > 0 at "), e
    assert "the first at t = 0.00 s (0.500, 1.300) m" in e and "(allowed: a path the arm" in e, e
    assert ctl.orders == [(None, False)] and jm.totals()["refused"] == 1
    jm.stop()
    # with the same object, a line 20 cm below the slot's mouth is a job the arm can do (from a
    # hand beside it: the hand at (0.10, 1.40) is inside this object)
    job, errors = parse_job(json.dumps(BELOW_SLOT).encode())
    checked, errors = check_job(world, job, world.scene.workpiece,
                                (np.array([0.3, 0.1]), np.eye(3)), "the hand's position", 0.05)
    assert checked is not None and errors == [], errors


def test_an_approach_out_of_the_slot_is_refused_for_its_shapes(planar):
    """The hand where a job before ends, deep in the slot of the next job's own object: the
    approach from there runs outside the object, but no shape along its first part has S > 0."""
    world, _ = planar
    job, errors = parse_job(json.dumps(BELOW_SLOT).encode())
    assert job is not None, errors
    checked = job_world(world, job, world.scene.workpiece)
    start = (np.array([0.5, 1.3]), np.eye(3))
    out = approach_problems(checked.world, start, checked.path, 0.05, "the end of job j0001's path")
    assert len(out) == 1 and "has no shape of the arm with S > 0" in out[0], out
    assert "the approach from the end of job j0001's path (0.500, 1.300) m" in out[0], out
    assert "(allowed: an approach the arm can make clear of the object)" in out[0], out
    assert approach_problems(checked.world, (np.array([0.3, 0.1]), np.eye(3)), checked.path, 0.05,
                             "the hand's position") == []
