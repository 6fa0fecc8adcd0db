"""The camera end to end (issue 10): the simulated camera on the hand, a video it recorded
played through the OpenCV camera, bad frames of every kind, and the daemon that sees its
workpiece and its path only through the camera, holding the map and slowing the arm to a stop
when frames go bad and resuming when they return."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from amsipd.core.world import load_world
from amsipd.offline.runlog import daemon_trace, path_distance_m
from amsipd.perception.calibration import Calibration
from amsipd.perception.extract import ExtractConfig, extract_surface
from amsipd.runtime.service import Service
from amsipd.runtime.exits import Exit
from amsipd.runtime.perception_stage import Perception
from amsipd.runtime.telemetry import NullTelemetry
from amsipd.schema.daemon import load_daemon_config
from drivers.opencv_camera import OpenCVCamera
from drivers.pa10_sim.sim_camera import SimCamera
from hal import DriverConfigError, DriverFault, Frame, ViewHint
from helpers import ROOT
from helpers.daemon import assert_stopped_in_one_cycle

CONFIG = ROOT / "config" / "planar4_camera.yaml"
CALIB = ROOT / "config" / "cameras" / "sim_camera.yaml"


@pytest.fixture(scope="module")
def camera_cfg():
    return load_daemon_config(CONFIG, [])


@pytest.fixture(scope="module")
def calib():
    return Calibration.load(CALIB)


def sim_camera(cfg, scene="paper-planar4", **extra):
    cam = SimCamera({**cfg.camera.config, "scene": scene, **extra})
    cam.start()
    return cam


def pose_at(x, y):
    pose = np.eye(3)
    pose[:2, 2] = (x, y)
    return pose


def boundary_distance(pts, poly):
    """Distance (m) of points (k, 2) to a polygon's boundary."""
    closed = np.vstack([poly, poly[:1]])
    return path_distance_m(closed, pts)


def test_the_simulated_camera_shows_the_true_surface_through_its_calibration(camera_cfg, calib, planar):
    """What `amsipd calibrate` found for the simulated camera, applied to its images along the
    path (noise, blur, uneven light), puts the surface where the scene file has it."""
    cam = sim_camera(camera_cfg)
    poly = planar.scene.polygon_m
    errs = []
    for t in (0.0, 12.0, 25.0, 38.0, 47.0):
        c = planar.scene.path.position(t + 7.0)
        f = cam.grab(ViewHint(pose_at(*c), t))
        assert f.image.shape == (480, 640) and f.image.dtype == np.uint8
        ex = extract_surface(f.image, calib, f.pose, ExtractConfig(uniform_level=130))
        assert ex.ok and ex.polylines_m
        errs.append(boundary_distance(np.vstack(ex.polylines_m), poly))
    errs = np.concatenate(errs)
    assert errs.mean() < 0.0005 and errs.max() < 0.0025  # 0.2 and 1 pixel (2.5 mm)


def test_the_obstacle_appears_at_its_time(camera_cfg, calib):
    cam = sim_camera(camera_cfg, scene="paper-planar4-obstacle")
    world = load_world("paper-planar4-obstacle")
    (poly, t0, _), = world.scene.obstacles
    centre = poly.mean(axis=0)
    for t, seen in ((t0 - 0.1, False), (t0 + 0.1, True)):
        f = cam.grab(ViewHint(pose_at(*centre), t))
        ex = extract_surface(f.image, calib, f.pose, ExtractConfig(uniform_level=130))
        around = [o for o in ex.outlines_m if cv2.pointPolygonTest(o.astype(np.float32), tuple(map(float, centre)), False) > 0]
        assert bool(around) == seen, t
        if seen:
            assert boundary_distance(around[0], poly).max() < 0.003


def test_a_bad_camera_config_names_the_key_and_the_allowed_values():
    with pytest.raises(DriverConfigError, match=r"view_w_m.*allowed"):
        SimCamera({"scene": "paper-planar4", "view_w_m": -1})
    with pytest.raises(DriverConfigError, match=r"unknown config key\(s\) zoom"):
        SimCamera({"scene": "paper-planar4", "zoom": 2})
    with pytest.raises(DriverConfigError, match=r"bad_frames.*allowed"):
        SimCamera({"scene": "paper-planar4", "bad_frames": [{"kind": "purple"}]})
    with pytest.raises(DriverConfigError, match=r"source.*allowed"):
        OpenCVCamera({"source": -3})


def _record(cam, path_obj, out: Path, n=12):
    """n frames of the simulated camera along the path into a video; returns the hints."""
    hints = [ViewHint(pose_at(*path_obj.position(2.0 * i + 7.0)), 2.0 * i) for i in range(n)]
    for fourcc in ("FFV1", "MJPG"):
        w = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*fourcc), 33.0, (640, 480), isColor=False)
        if w.isOpened():
            break
    assert w.isOpened(), "no video codec available to OpenCV"
    for h in hints:
        w.write(cam.grab(h).image)
    w.release()
    return hints, fourcc


def test_a_video_the_simulated_camera_recorded_plays_through_the_opencv_camera(tmp_path, camera_cfg, calib, planar):
    video = tmp_path / "sim.avi"
    hints, fourcc = _record(sim_camera(camera_cfg), planar.scene.path, video)
    cam = OpenCVCamera({"source": str(video)})
    cam.start()
    poly = planar.scene.polygon_m
    errs = []
    for h in hints:
        f = cam.grab(h)
        assert f is not None and f.image.shape[:2] == (480, 640)
        ex = extract_surface(f.image, calib, f.pose, ExtractConfig(uniform_level=130))
        assert ex.ok and ex.polylines_m, ex.message
        errs.append(boundary_distance(np.vstack(ex.polylines_m), poly))
    assert cam.grab(hints[0]) is None  # the file's end: no frame (the daemon holds, then stops)
    cam.stop()
    errs = np.concatenate(errs)
    limit = 0.0005 if fourcc == "FFV1" else 0.001  # lossless, or JPEG's losses
    assert errs.mean() < limit and errs.max() < 0.003
    looped = OpenCVCamera({"source": str(video), "loop": True})
    looped.start()
    assert all(looped.grab(None) is not None for _ in range(len(hints) + 3))
    looped.stop()


def test_a_truncated_or_missing_video_gives_a_clear_fault_or_no_frames(tmp_path, camera_cfg, planar):
    video = tmp_path / "sim.avi"
    hints, _ = _record(sim_camera(camera_cfg), planar.scene.path, video)
    data = video.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 3])
    cam = OpenCVCamera({"source": str(cut)})
    try:
        cam.start()
    except DriverFault as e:
        assert "cut.avi" in str(e)
    else:
        frames = [cam.grab(h) for h in hints]
        assert frames[-1] is None  # it ends early, without an exception
        cam.stop()
    with pytest.raises(DriverFault, match="nowhere.avi"):
        OpenCVCamera({"source": str(tmp_path / "nowhere.avi")}).start()


BAD = {
    "empty": (np.zeros((0, 0), np.uint8), "empty"),
    "black": (np.zeros((480, 640), np.uint8), "all_black"),
    "white": (np.full((480, 640), 255, np.uint8), "all_white"),
    "wrong_size": (np.full((240, 320), 128, np.uint8), "wrong_size"),
    "wrong_type": (np.full((480, 640), 0.5, np.float32), "wrong_type"),
    "no_image": (None, "no_frame"),  # e.g. a file that would not decode
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_perception_refuses_a_bad_frame_and_keeps_what_it_had(kind, camera_cfg, planar):
    per = Perception(planar.scene, camera_cfg.camera, CONFIG.parent)
    cam = sim_camera(camera_cfg)
    good = per.process(cam.grab(ViewHint(pose_at(*planar.scene.path.position(7.0)), 0.0)), 0.0)
    assert good.status == "ok" and good.path is not None
    t_good = per.good_t_s
    image, status = BAD[kind]
    res = per.process(Frame(t_s=1.0, seq=99, image=image, pose=pose_at(0.5, 1.4)), 0.01)
    assert res.status == status and res.message
    assert res.workpiece is good.workpiece and res.path is good.path and per.good_t_s == t_good
    assert per.process(None, 0.01).status == "no_frame"


class Recorder(NullTelemetry):
    """Keeps every status payload a subscriber would have seen."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.statuses = []

    def publish(self, topic, payload):
        super().publish(topic, payload)
        if topic == "status" and topic in self.last:
            self.statuses.append(self.last[topic])


# two kinds of bad frame and a camera that stops: the daemon's rule is one for every kind (a
# frame perception does not use); each kind's status is test_perception_refuses_a_bad_frame's
# (all five kinds here made a 22 s run)
WINDOWS = [("black", 3.0), ("wrong_type", 6.0)]
DROP_S = 9.0
STATUS = {"black": "all_black", "white": "all_white", "empty": "empty", "wrong_size": "wrong_size",
          "wrong_type": "wrong_type", "drop": "no_frame"}
FOR_S = 1.5
HOLD_S = 0.4
# supervisor bounds a loaded 2-core machine's stalls cannot trip: these tests are about the
# camera hold and the protective stop, not the supervisor (tests/daemon/test_faults.py has those)
PATIENT = ["supervisor.optimizer_s=2", "supervisor.camera_s=2", "supervisor.frames_s=2",
           "supervisor.control_s=2"]
THREAD = "loop.control_isolation=thread"  # these tests read the simulated driver in-process


@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process, patient supervisors; windows of 0.05-0.6 s
def test_the_daemon_holds_then_stops_the_arm_on_bad_frames_and_resumes(caplog):
    """The camera daemon on the paper's scene: bad frames of two kinds, and a camera that stops
    delivering, each for 1.5 s: a status line and telemetry that say which, the map held, the
    path clock slowed to a stop after camera.hold_s, the arm standing still, and the run going
    on when frames return; never a fault, S of the actual arm > 0 against the true polygon."""
    caplog.set_level(logging.INFO, "amsipd")
    bad = "[" + ", ".join(f"{{kind: {k}, from_s: {t}, for_s: {FOR_S}}}" for k, t in WINDOWS) + "]"
    sets = ["realtime.sched_fifo_priority=0", f"camera.hold_s={HOLD_S}", *PATIENT, THREAD,
            f"camera.config.bad_frames={bad}", f"camera.config.drop_after_s={DROP_S}", f"camera.config.drop_for_s={FOR_S}"]
    cfg = load_daemon_config(CONFIG, sets)
    rec = {}

    def telemetry(c, e):
        rec["t"] = Recorder(c, cfg.robot_id, e)
        return rec["t"]

    d = Service(cfg, CONFIG, sets, duration_s=DROP_S + 4.0, keep_records=True, telemetry_factory=telemetry,
                install_signals=False)
    assert d.run() == Exit.OK
    assert d.fault is None
    st = rec["t"].statuses
    seen = {s["camera"] for s in st}
    assert {STATUS[k] for k, _ in WINDOWS} | {STATUS["drop"]} <= seen, seen
    for kind in [k for k, _ in WINDOWS] + ["drop"]:
        mine = [s for s in st if s["camera"] == STATUS[kind]]
        assert any("no usable camera frame" in s["message"] for s in mine), kind
        assert min(s["path_rate"] for s in mine) < 0.02, kind  # the path clock stopped
    assert caplog.text.count("camera: no usable frame") == len(WINDOWS) + 1
    assert caplog.text.count("camera: frames again") == len(WINDOWS) + 1
    # the arm stood still at the end of each window, and moved again after it
    t0 = d.camera.t_start_s  # the windows count from the camera's first grab
    commands = [(t - t0, np.abs(qd).max()) for t, kind, qd in d.driver.commands if kind == "write"]
    for _, start in WINDOWS + [("drop", DROP_S)]:
        still = [v for t, v in commands if start + HOLD_S + 0.6 <= t <= start + FOR_S - 0.05]
        assert still and max(still) < 0.005, (start, max(still) if still else None)
        after = [v for t, v in commands if start + FOR_S + 0.8 <= t <= start + FOR_S + 1.3]
        assert after and max(after) > 0.01, start
    r = d.records.arrays()
    tr = daemon_trace(d.world, r["t"], r["q"], r["E"], r["U"], r["S"], r["S_ga"], r["q_target"])
    assert tr.S.min() > 0 and (tr.hand_clear_m >= 0).all() and (tr.body_clear_m >= 0).all()
    assert path_distance_m(d.world.scene.path.vertices_m, tr.x).max() < 0.003


@pytest.fixture
def positions(monkeypatch):
    """The simulated arm's (monotonic s, q rad) at every command it takes."""
    from drivers.pa10_sim import SimArm

    seen = []
    write = SimArm._write

    def spy(self, qdot):
        seen.append((self._clock(), self._q.copy()))
        write(self, qdot)

    monkeypatch.setattr(SimArm, "_write", spy)
    return seen


def _moved_rad(positions, until_s: float) -> float:
    """How far (rad, the largest joint) the simulated arm went from its first shape before the
    monotonic time ``until_s``: still means the hand held at its point (feedback and the servo
    model's lead only, a few mrad/s at most), no shape and no path motion."""
    qs = [q for t, q in positions if t < until_s]
    return float(np.max(np.abs(np.array(qs) - qs[0]))) if qs else 0.0


@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process, patient supervisors; the arm still until the first usable frame
@pytest.mark.parametrize("start", ["no frames", "1 x 1 frames"])
def test_the_arm_never_moves_before_the_first_usable_frame(caplog, start, positions):
    """No usable frame for the first 3 s (the camera delivers none, or frames of 1 x 1 px): the
    arm stands still, shape and path, until the first usable frame; then the run goes on and
    never enters the workpiece (issue 22, item 1: before, "never seen counts as free" let the
    optimizer re-shape the arm over an empty map until camera.hold_s ran out)."""
    caplog.set_level(logging.INFO, "amsipd")
    blind_s = 3.0  # from the camera's first grab
    sets = ["realtime.sched_fifo_priority=0", "telemetry.enabled=false", *PATIENT, THREAD,
            "camera.config.drop_after_s=0" if start == "no frames" else
            f"camera.config.bad_frames=[{{kind: tiny, from_s: 0, for_s: {blind_s}}}]"]
    if start == "no frames":
        sets.append(f"camera.config.drop_for_s={blind_s}")
    cfg = load_daemon_config(CONFIG, sets)
    d = Service(cfg, CONFIG, sets, duration_s=blind_s + 2.0, keep_records=True, install_signals=False)
    assert d.run() == Exit.OK and d.fault is None
    t_first = d.perception.first_usable_t_s
    assert t_first is not None and t_first - d.camera.t_start_s >= blind_s - 0.05
    before = [t for t, kind, _ in d.driver.commands if kind == "write" and t < t_first]
    assert len(before) > 100, len(before)  # the loops ran blind for a while
    assert _moved_rad(positions, t_first) < 2e-3  # and the arm stood still: no shape, no path motion
    assert "holding the arm still: waiting for the first usable camera frame" in caplog.text
    r = d.records.arrays()
    assert r["t"].max() > 0.05  # the path went on after the first usable frame
    tr = daemon_trace(d.world, r["t"], r["q"], r["E"], r["U"], r["S"], r["S_ga"], r["q_target"])
    assert tr.S.min() > 0 and (tr.body_clear_m >= 0).all() and (tr.hand_clear_m >= 0).all()


@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process, patient supervisors; the arm held still, the line
def test_an_arm_in_space_the_camera_never_saw_holds_still(caplog, positions):
    """Without the declared-free space of the shipped camera configuration, the lower links
    stand where the hand camera never looks: the arm holds still, shape and path, and says why
    (the docs say how a site declares space free)."""
    caplog.set_level(logging.INFO, "amsipd")
    sets = ["realtime.sched_fifo_priority=0", "telemetry.enabled=false", *PATIENT, THREAD,
            "camera.map.known_free_m=[]"]
    cfg = load_daemon_config(CONFIG, sets)
    d = Service(cfg, CONFIG, sets, duration_s=4.0, keep_records=True, install_signals=False)
    assert d.run() == Exit.OK and d.fault is None
    assert "holding the arm still: a point of the arm is in space the camera has not seen" in caplog.text
    assert d.perception.usable_frames > 50  # the camera worked all along
    assert _moved_rad(positions, np.inf) < 2e-3
    assert d.records.arrays()["t"].max() < 0.01  # the path clock never started


@pytest.mark.integration
def test_the_arm_in_collision_by_the_daemons_judgement_is_a_protective_stop(caplog):
    """The workpiece the daemon sees moves onto the arm (the scene camera's outline shifted
    0.6 m down: a workpiece that moved, a view out of step with the arm): S of the actual arm
    goes below 0, the arm is stopped at the next control cycle, and the daemon exits 9."""
    caplog.set_level(logging.INFO, "amsipd")
    config = ROOT / "config" / "planar4_sim.yaml"
    sets = ["realtime.sched_fifo_priority=0", "telemetry.enabled=false", *PATIENT, THREAD,
            "camera.config.shift_after_s=2.0", "camera.config.shift_m=[0.0, -0.6]"]
    cfg = load_daemon_config(config, sets)
    d = Service(cfg, config, sets, duration_s=10.0, install_signals=False)
    assert d.run() == Exit.PROTECTIVE_STOP
    assert "protective stop: the actual arm is in collision" in d.fault
    writes = [(t, np.abs(qd).max()) for t, kind, qd in d.driver.commands if kind in ("write", "stop")]
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, cfg.loop.control_rate_hz)
    stops = [t for t, kind, _ in d.driver.commands if kind == "stop" and t >= d.fault_t]
    assert all(v == 0.0 for t, v in writes if t > stops[0])  # nothing moved after the stop


def test_the_outline_camera_of_a_spatial_scene_keeps_the_scenes_boxes(pa10):
    """The scene camera gives a spatial scene's frames no outline: the boxes stay the workpiece
    and every frame counts as usable (before, such a frame was 'no_outline' and the daemon on
    config/pa10_sim.yaml slowed the arm to a stop after camera.hold_s)."""
    from drivers.pa10_sim import SceneCamera

    cfg = load_daemon_config(ROOT / "config" / "pa10_sim.yaml", [])
    per = Perception(pa10.scene, cfg.camera, ROOT / "config")
    cam = SceneCamera({"scene": "paper-pa10"})
    cam.start()
    before = per.good_t_s
    res = per.process(cam.grab(None), 0.0)
    assert res.status == "ok" and res.workpiece is pa10.scene.workpiece and per.good_t_s >= before


@pytest.mark.integration
@pytest.mark.untimed  # the GA in this process; no 'no usable frame' line
def test_the_daemon_on_the_spatial_scene_never_thinks_its_camera_is_gone(caplog):
    caplog.set_level(logging.INFO, "amsipd")
    config = ROOT / "config" / "pa10_sim.yaml"
    sets = ["optimizer.isolation=thread", "realtime.sched_fifo_priority=0", "camera.hold_s=0.3"]
    d = Service(load_daemon_config(config, sets), config, sets, duration_s=2.0,
                telemetry_factory=lambda c, e: NullTelemetry(), install_signals=False)
    assert d.run() == Exit.OK
    assert "no usable frame" not in caplog.text and d.frames.degraded is False


@pytest.mark.integration
@pytest.mark.untimed  # the GA in the daemon's process; the exit code, the line, the report's files
def test_a_stalled_camera_read_ends_in_exit_6_with_the_report_and_no_crash(tmp_path):
    """An opencv_camera video of 8000 x 6000 frames: each read() takes longer than
    supervisor.camera_s, the supervisor stops the arm and the daemon shuts down while the camera
    thread is still inside cap.read(). Exit 6 with the report written; before issue 22 (item 2)
    the stop released the capture under the read: a segfault, exit 139, no report."""
    import subprocess
    import socket
    import sys

    video = tmp_path / "big.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 33, (8000, 6000))
    img = np.full((6000, 8000, 3), 128, np.uint8)
    cv2.rectangle(img, (1000, 1000), (5000, 4000), (40, 40, 40), -1)
    for _ in range(4):
        w.write(img)
    w.release()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG), "--duration", "20",
           "--out", str(out), "--set", "camera.name=opencv_camera",
           "--set", f"camera.config={{source: {video}, loop: true}}",
           "--set", "supervisor.camera_s=0.1", "--set", "optimizer.isolation=thread",
           "--set", f"telemetry.listen=[tcp/127.0.0.1:{port}]"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == Exit.CAMERA, (r.returncode, r.stderr[-2000:])
    assert "camera failed: the camera's grab() has not returned" in r.stderr
    assert "Traceback" not in r.stderr
    assert (out / "summary.json").exists() and (out / "log.csv").exists()
