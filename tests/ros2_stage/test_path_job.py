"""A nav_msgs/msg/Path as a job, without a daemon: the poses' stamps give the times, the
orientations go where the task takes them (position: none; axis: the pose's z axis; pose: the
quaternion; planar: the angle about z), every problem one line naming the pose's field; the
job parses with the daemon's own job schema; the intake answers refusals and hands a good
job to the submission, its reply published as JSON."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest

import ros2_zenoh as R
from amsipd.ros2.path_job import REFUSAL_LOGS, PathIntake, path_job
from amsipd.schema.job import parse_job

TOPIC = "/amsip/r/path"
S = 1_000_000_000


def _poses(points, quats=None, stamps=None):
    k = len(points)
    pos = np.zeros((k, 3))
    pos[:, :len(points[0])] = points
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (k, 1)) if quats is None else np.asarray(quats, float)
    stamps = np.arange(k, dtype=np.int64) * S + 7 * S if stamps is None else np.asarray(stamps)
    return stamps, pos, quat


def _job(points, quats=None, stamps=None, *, task="position", m=2, frame="world", frames=None):
    stamps, pos, quat = _poses(points, quats, stamps)
    return path_job(stamps, pos, quat, frame, frames or ("",) * len(points), task=task, m=m,
                    topic=TOPIC)


def _parsed(job):
    parsed, errors = parse_job(json.dumps(job).encode())
    assert parsed is not None, errors
    return parsed.path.waypoints


def test_stamps_give_the_times_from_the_first_pose():
    job, problems = _job([[0.3, 0.8], [0.45, 0.8], [0.6, 0.8]], stamps=[5 * S, 5 * S + S // 2, 8 * S])
    assert problems == []
    wps = _parsed(job)
    assert [w.t_s for w in wps] == [0.0, 0.5, 3.0]
    assert [w.position_m for w in wps] == [[0.3, 0.8], [0.45, 0.8], [0.6, 0.8]]
    assert all(w.orientation_key is None for w in wps)  # position: orientations ignored


def test_planar_pose_takes_the_angle_about_z():
    angles = [0.3, -2.0]
    quats = [R.planar_orientation(a) for a in angles]
    wps = _parsed(_job([[0.3, 0.8], [0.6, 0.8]], quats, task="pose")[0])
    assert [w.angle_deg for w in wps] == pytest.approx(np.degrees(angles), abs=1e-9)


def test_spatial_axis_and_pose():
    # a half turn about x: the tool's z axis points down; a quarter turn about z: z stays up
    down = [1.0, 0.0, 0.0, 0.0]
    s = math.sqrt(0.5)
    up = [0.0, 0.0, s, s]
    pts = [[0.5, 0.0, 0.4], [0.5, 0.1, 0.4]]
    wps = _parsed(_job(pts, [down, up], task="axis", m=3)[0])
    assert wps[0].axis == pytest.approx((0.0, 0.0, -1.0)) and wps[1].axis == pytest.approx((0, 0, 1))
    tilted = [0.0, math.sin(0.2), 0.0, math.cos(0.2)]  # 0.4 rad about y
    wps = _parsed(_job(pts, [tilted, tilted], task="axis", m=3)[0])
    assert wps[0].axis == pytest.approx((math.sin(0.4), 0.0, math.cos(0.4)))
    wps = _parsed(_job(pts, [down, [0.0, 0.0, 0.0, 1.0001]], task="pose", m=3)[0])
    assert wps[0].quat_xyzw == pytest.approx((1, 0, 0, 0))
    assert wps[1].quat_xyzw == pytest.approx((0, 0, 0, 1))  # normalised: within the tolerance


@pytest.mark.parametrize("case, words", [
    ({"points": [[0.3, float("nan")], [0.6, 0.8]]}, "poses.0.pose.position: [0.3, nan, 0.0]"),
    ({"points": [[0.3, 0.8], [0.6, 0.8]], "stamps": [S, S]}, "poses.1.header.stamp"),
    ({"points": [[0.3, 0.8], [0.6, 0.8]], "stamps": [0, 0]}, "increasing stamps"),
    ({"points": [[0.3, 0.8]]}, "poses: 1 poses (allowed: 2 to"),
    ({"points": [[0.3, 0.8], [0.6, 0.8]], "frame": "base_link"}, "header.frame_id: 'base_link'"),
    ({"points": [[0.3, 0.8], [0.6, 0.8]], "frames": ("", "map")}, "poses.1.header.frame_id"),
    ({"points": [[0.3, 0.8, 0.2], [0.6, 0.8, 0.2]]}, "poses.0.pose.position.z: 0.2"),
    ({"points": [[0.3, 0.8], [0.6, 0.8]], "quats": [[0, 0, 0, 0], [0, 0, 0, 1]], "task": "pose"},
     "poses.0.pose.orientation: [0.0, 0.0, 0.0, 0.0] has norm 0"),
    ({"points": [[0.3, 0.8, 0.1], [0.6, 0.8, 0.1]], "quats": [[0, 0, 0, 1], [0, 0, 0, 2]],
      "task": "axis", "m": 3}, "poses.1.pose.orientation"),
])
def test_bad_paths_are_refused_naming_the_pose(case, words):
    job, problems = _job(case["points"], case.get("quats"), case.get("stamps"),
                         task=case.get("task", "position"), m=case.get("m", 2),
                         frame=case.get("frame", "world"), frames=case.get("frames"))
    assert job is None
    assert any(words in p for p in problems), problems
    assert all(p.startswith(f"{TOPIC}: ") and "(allowed: " in p for p in problems), problems


def test_a_nan_orientation_is_ignored_by_the_position_task_only():
    quats = [[float("nan"), 0, 0, 1], [0, 0, 0, 1]]
    assert _job([[0.3, 0.8], [0.6, 0.8]], quats)[1] == []
    assert "poses.0.pose.orientation" in _job([[0.3, 0.8], [0.6, 0.8]], quats, task="pose")[1][0]


class Recorder:
    def __init__(self, reply=None):
        self.answers, self.submitted, self.reply = [], [], reply

    def answer(self, text):
        self.answers.append(json.loads(text))

    def submit(self, payload, reply):
        self.submitted.append(json.loads(payload))
        reply(self.reply or {"accepted": True, "id": "j0001", "errors": []})


def test_intake_hands_good_paths_to_the_submission_and_answers(caplog):
    rec = Recorder()
    intake = PathIntake(TOPIC, "position", 2, rec.answer)
    stamps, pos, quat = _poses([[0.3, 0.8], [0.6, 0.8]])
    intake.take(stamps, pos, quat, "world", ("", ""))  # no jobs yet: refused
    assert rec.answers[-1]["accepted"] is False and "do not run yet" in rec.answers[-1]["errors"][0]
    intake.submit = rec.submit
    payload = R.cdr_path(0, "world", [(int(t), "", p, q) for t, p, q in zip(stamps, pos, quat)])
    intake.take_cdr(payload)
    assert rec.submitted[-1]["path"]["waypoints"][1] == {"position_m": [0.6, 0.8], "t_s": 1.0}
    assert rec.answers[-1] == {"accepted": True, "id": "j0001", "errors": []}
    intake.take_cdr(b"\x00\x01\x00\x00\x01")  # malformed
    assert rec.answers[-1]["accepted"] is False and "not a nav_msgs/msg/Path" in \
        rec.answers[-1]["errors"][0]
    # the daemon's own refusal (reach, say) is published as it came, and logged
    rec.reply = {"accepted": False, "id": None, "errors": ["job: path: cannot reach it"]}
    caplog.set_level("WARNING", logger="amsipd.ros2")
    intake.take_cdr(payload)
    assert rec.answers[-1] == rec.reply
    assert "refused: job: path: cannot reach it" in caplog.text
    assert (intake.taken, intake.accepted, intake.refused) == (4, 1, 3)


def test_refusal_lines_are_bounded(caplog):
    t = [0.0]
    rec = Recorder()
    intake = PathIntake(TOPIC, "position", 2, rec.answer, submit=rec.submit, clock=lambda: t[0])
    caplog.set_level("WARNING", logger="amsipd.ros2")
    stamps, pos, quat = _poses([[0.3, 0.8], [0.6, 0.8]], stamps=[0, 0])
    for _ in range(50):
        intake.take(stamps, pos, quat, "world", ("", ""))
    assert len(rec.answers) == 50  # every one answered on job_state
    assert caplog.text.count("refused:") == REFUSAL_LOGS
    t[0] = 11.0
    intake.take(stamps, pos, quat, "world", ("", ""))
    assert f"{50 - REFUSAL_LOGS} more Paths on {TOPIC} refused" in caplog.text


def test_job_state_feed_says_an_ended_jobs_final_status_once():
    from amsipd.ros2.path_job import JobStateFeed
    from amsipd.schema.job import idle_status

    feed = JobStateFeed()
    running = {**idle_status(), "id": "j0001", "name": "ros2 path", "state": "tracking"}
    ended = {**running, "state": "done", "exit_code": 0, "reason": "the path's end reached"}
    assert [json.loads(t)["state"] for t in feed.frame(None)] == ["idle"]
    assert [json.loads(t)["state"] for t in feed.frame(running)] == ["tracking"]
    assert [json.loads(t)["state"] for t in feed.frame(None)] == ["idle"]  # no status yet
    feed.status = {"j0001": ended}.get
    feed.frame(running)
    assert [json.loads(t)["state"] for t in feed.frame(None)] == ["done", "idle"]
    assert [json.loads(t)["state"] for t in feed.frame(None)] == ["idle"]


def test_too_many_poses_are_refused_with_their_count():
    from amsipd.schema.job import MAX_WAYPOINTS

    rec = Recorder()
    intake = PathIntake(TOPIC, "position", 2, rec.answer, submit=rec.submit)
    intake.too_many(MAX_WAYPOINTS + 5)
    k = MAX_WAYPOINTS + 1
    stamps, pos, quat = _poses(np.c_[np.linspace(0.3, 0.6, k), np.full(k, 0.8)].tolist())
    intake.take(stamps, pos, quat, "world", ("",) * k)
    assert [a["errors"] for a in rec.answers] == [
        [f"{TOPIC}: poses: {MAX_WAYPOINTS + 5} poses (allowed: 2 to {MAX_WAYPOINTS})"],
        [f"{TOPIC}: poses: {k} poses (allowed: 2 to {MAX_WAYPOINTS})"]]
    assert not rec.submitted


def test_path_and_string_cdr_decode_with_rosbags_and_rclpy():
    """Our CDR of nav_msgs/Path and std_msgs/String read by decoders that are not ours (rosbags;
    rclpy's own serialization where the wheels are installed), and theirs read by ours."""
    ts = pytest.importorskip("rosbags.typesys", reason="rosbags (extra viz) not installed")
    store = ts.get_typestore(ts.Stores.ROS2_JAZZY)
    poses = [(5 * S + 1, "world", (0.3, 0.8, 0.0), (0.0, 0.0, 0.6, 0.8)),
             (6 * S + 2, "", (0.6, 0.8, 0.1), (1.0, 0.0, 0.0, 0.0))]
    data = R.cdr_path(4 * S, "world", poses)
    msg = store.deserialize_cdr(data, R.PATH)
    assert msg.header.frame_id == "world" and len(msg.poses) == 2
    p = msg.poses[1]
    assert (p.header.stamp.sec, p.header.stamp.nanosec) == (6, 2)
    assert (p.pose.position.z, p.pose.orientation.x) == (0.1, 1.0)
    assert store.deserialize_cdr(R.cdr_string('{"a": "é"}'), R.STRING).data == '{"a": "é"}'
    assert R.rihs01(R.PATH) == store.hash_rihs01(R.PATH)
    if importlib.util.find_spec("rclpy") is None:
        return
    from amsipd.ros2.rclpy_env import import_rclpy

    import_rclpy()
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message, serialize_message

    theirs = deserialize_message(data, Path)
    assert theirs.poses[0].pose.orientation.w == 0.8 and theirs.poses[1].header.frame_id == ""
    stamp, frame, stamps, pos, quat, frames = R.read_path(serialize_message(theirs))
    assert (stamp, frame, frames) == (4 * S, "world", ("world", ""))
    assert stamps.tolist() == [5 * S + 1, 6 * S + 2]
    np.testing.assert_array_equal(pos, [p[2] for p in poses])
    np.testing.assert_array_equal(quat, [p[3] for p in poses])
