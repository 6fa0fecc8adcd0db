"""The daemon's start-up: its parts built and started in order, then the loops, then one call of
every compiled kernel the loops use (:func:`warm_up`), all before READY.

The control side and the optimizer load their kernels side by side (each a second or two of
imports and numba's cache in its own process): spawned first, waited for after the camera
started. The control side arms the driver before the optimizer is waited for. Each step that
fails says so in one line and gives the exit code (:class:`Exit`); nothing moves before READY.
"""

from __future__ import annotations

import logging

import numpy as np

import hal
from hal import HalError

from ..core.index import clearance, evaluate
from ..core.kinematics import hand
from ..errors import AmsipError, ConfigError
from .camera_thread import CameraThread
from .codec import map_cells, workpiece_capacity
from .control_worker import make_control
from .exits import Exit
from .frame_loop import FrameLoop
from .job_wire import JobWire
from .jobs import JobManager
from .payloads import pose_state
from .perception_stage import Perception
from .results import ResultBoard
from .telemetry import TelemetryStage
from .viewing import ViewerChild, ViewingStage
from .worker import make_worker

log = logging.getLogger("amsipd")


def start_parts(svc) -> int | None:
    """Viewer process, control side, camera, optimizer, telemetry, viewing, in that order, into
    the attributes of ``svc`` (the service); an exit code if one failed (the shutdown then ends
    what did start)."""
    cfg = svc.cfg
    t = cfg.telemetry
    viewed = t.foxglove.enabled or svc.mcap_path or t.mcap.path
    if viewed:
        try:  # its imports beside the control and optimizer processes' (ViewingStage below)
            svc.viewer_child = ViewerChild()
        except OSError as e:
            log.error("viewing did not start: the viewer process: %s", e)
            return Exit.CONFIG
    world = svc.world
    capacity = workpiece_capacity(world.scene.workpiece, map_cells=map_cells(cfg.camera))
    svc.results = ResultBoard(world.arm.n)
    svc.control = make_control(cfg, world, svc.controller(), svc.q_start,
                               svc.control_stats.late.shape[0], svc.config_file, svc.results,
                               capacity)
    svc.control_stats = svc.control.stats
    code = _control_step(svc.control.spawn)
    if code is not None:
        return code
    try:
        cam = cfg.camera
        svc.perception = Perception(world.scene, cam, svc.config_file.parent)
        svc.camera = hal.camera_driver(cam.name, {"scene": cfg.scene, **cam.config})
        svc.camera.start()
    except (HalError, AmsipError) as e:
        log.error("camera %s did not start: %s", cfg.camera.name, e)
        return Exit.CAMERA
    try:
        svc.worker = make_worker(cfg.optimizer.isolation, world, cfg.scene, cfg.optimizer.ga,
                                 svc.perception.workpiece, stall_s=cfg.supervisor.optimizer_s,
                                 capacity=capacity, results=svc.results)
        svc.worker.spawn()
    except AmsipError as e:
        log.error("%s", e)
        return Exit.OPTIMIZER
    code = _control_step(lambda: svc.control.wait_armed(svc.stop_event, cfg.supervisor.start_timeout_s))
    if code is not None:
        return code
    try:
        svc.worker.wait_ready(svc.stop_event, cfg.supervisor.start_timeout_s)
    except AmsipError as e:
        if svc.stop_event.is_set():
            return Exit.OK  # a stop came during the start-up
        log.error("%s", e)
        return Exit.OPTIMIZER
    if cfg.telemetry.enabled and svc.telemetry_factory is not None:
        try:
            svc.telemetry = svc.telemetry_factory(cfg, svc.effective_config())
        except AmsipError as e:
            log.error("telemetry did not start: %s", e)
            return Exit.CONFIG
    if viewed or t.ros2.enabled:
        return _start_viewing(svc)
    return None


def _control_step(step) -> int | None:
    """Run a start-up step of the control side; its exit code (and line) if it failed."""
    try:
        step()
    except AmsipError as e:
        code = getattr(e, "code", Exit.LOOP)
        if code != Exit.OK:
            log.error("%s", e)
        return code
    return None


def _start_viewing(svc) -> int | None:
    cfg, t = svc.cfg, svc.cfg.telemetry
    try:  # the child is the stage's once it is built (until then the service's to end)
        svc.viewing = ViewingStage(cfg, svc.arm, svc.world.scene, svc.payloads,
                                   session=getattr(svc.telemetry, "session", None),
                                   zid=getattr(svc.telemetry, "zid", "0"),
                                   mcap_path=svc.mcap_path, child=svc.viewer_child)
        svc.viewer_child = None
    except ConfigError as e:
        for line in e.problems:
            log.error("viewing did not start: %s", line)
        return Exit.CONFIG
    except Exception as e:  # AmsipError, or the SDK's own: the arm has not moved yet
        log.error("viewing did not start: %s", e)
        return Exit.CONFIG
    port = svc.viewing.port
    mcap = svc.mcap_path or t.mcap.path
    parts = [f"Foxglove on ws://{t.foxglove.listen.rsplit(':', 1)[0]}:{port}" if port else "",
             f"MCAP to {mcap}" if mcap else "",
             f"ROS 2 ({t.ros2.backend})" if t.ros2.enabled else ""]
    log.info("viewing: %s", ", ".join(p for p in parts if p))
    return None


def build_loops(svc) -> None:
    """The camera thread, the telemetry stage and the frame loop, around the started parts; the
    control side gets the camera's first workpiece."""
    cfg = svc.cfg
    svc.control.use_workpiece(svc.perception.workpiece)
    svc.cam_thread = CameraThread(svc.camera, svc.perception, svc.arm, svc.world.scene.path,
                                  cfg.loop.frame_rate_hz, cfg.supervisor.camera_s,
                                  cfg.camera.lookahead_s, lambda: svc.control.sample)
    if svc.telemetry is not None:
        svc.stage = TelemetryStage(svc.payloads, [svc.telemetry], cfg.supervisor.telemetry_s)
    svc.jobs = _jobs(svc)
    svc.frames = FrameLoop(svc.live, svc.world, svc.cam_thread, svc.worker, svc.control,
                           svc.supervisor, svc.frame_stats, telemetry=svc.stage,
                           viewing=svc.viewing, records=svc.records, jobs=svc.jobs)
    ros2 = getattr(svc.viewing, "ros2", None)
    if ros2 is not None:  # Paths on ROS 2 submitted as jobs (amsipd.ros2.path_job)
        ros2.use_jobs(svc.jobs.submit, svc.jobs.status)
    session = getattr(svc.telemetry, "session", None)
    if session is not None:  # the jobs' queryables on the telemetry's loopback session
        svc.job_wire = JobWire(session, cfg.robot_id, svc.jobs)


def _jobs(svc) -> JobManager:
    """The service's jobs: the workpiece in use is the frame loop's; with --exit-after-job the
    first job's end stops the service (its exit code: 0 done or cancelled, the fault's when
    failed)."""
    def ended(e):
        if svc.exit_after_job and not svc.stop_event.is_set():
            svc.request_stop(f"job {e.id} {e.state} (--exit-after-job)")

    return JobManager(svc.world, svc.control, svc.cfg.jobs, svc.cfg.tracking.corner_accel_m_s2,
                      lambda: svc.frames.base_workpiece, recorder=svc.job_recorder, on_end=ended,
                      use_workpiece=lambda wp: svc.frames.use_job_workpiece(wp))


def warm_up(svc) -> None:
    """Call every compiled kernel the loops use once before they start: the first call of a
    kernel with an array type loads it from numba's cache (or compiles it, holding the GIL for a
    second or more on a cold cache), which must not land in a timed cycle. The control law, the
    path, the index, the telemetry's hand and the result board's read; the optimizer and the
    control process warm up their own before they report ready.
    tests/daemon/test_daemon.py checks that no kernel signature is first compiled later."""
    arm = svc.arm
    q = svc.control.armed_q()
    path = svc.world.scene.path
    ctl = svc.control.controller  # around the perception's first workpiece (an object map)
    ctl.command(q, *ctl.desired(path, np.zeros(2), 0.01), q, 0.01)
    path.position(np.zeros(2))
    evaluate(arm, svc.world.scene, q)
    evaluate(arm, ctl.scene, q)
    clearance(arm, ctl.scene, q)  # the frame loop's never-seen check
    hand(arm, q)
    pose_state(arm, path, q, 0.0)  # the telemetry's TCP orientation and its error
    if svc.viewing is not None:
        svc.viewing.warm(q)
    svc.worker.latest()  # the result board's seqlock read kernel
    svc.control.sample  # the arm slot's read  # noqa: B018
