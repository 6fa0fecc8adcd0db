"""The frame loop: the master clock at the camera's video rate (33 Hz) on absolute deadlines.
Each frame: perception (grab a frame, update the workpiece) -> a request to the optimizer for one
GA generation at t* with that workpiece -> the index of the actual arm -> telemetry. It never
waits on the optimizer (a request is a write into a slot) and never on a subscriber (a put that
would block is dropped).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time

from ..core.index import clearance, evaluate
from ..core.world import World
from ..preview.pipeline import frame_targets
from .camera_thread import CameraThread
from .control_worker import ControlWorker
from .exits import Exit
from .payloads import FrameView, Hold
from .realtime import sched_fifo, tight_timer_slack
from .records import FrameRecords
from .telemetry import TelemetryStage
from .timing import CycleStats, Metronome
from .worker import OptimizerWorker

STAGES = ("perception", "optimizer_io", "telemetry")
log = logging.getLogger("amsipd")


class FrameLoop:
    """The frame thread's body (:meth:`run`). ``cfg`` is read every frame, so a reload of its
    live fields (telemetry.every_n_frames) takes effect at the next frame. The camera's thread
    delivers perception results into ``camera.latest``; the telemetry stage publishes from its
    own thread.

    The arm never moves blind: the frame loop holds the shape and the path clock (the arm stands
    still, tracking its hand) until the camera has delivered a usable frame, while it has none
    for ``camera.hold_s``, and while any point of the arm is in space the object map has never
    seen (the safety layer's field, :class:`amsipd.perception.objectmap.ObjectMap`). And it
    makes the protective stop: the moment the daemon's own judgement of the actual arm says it is
    in collision (S < 0 by eq. 19: a body point inside the object or deep in its bands), it
    calls ``fail(Exit.PROTECTIVE_STOP, ...)``, whatever the cause.
    """

    def __init__(self, live, world: World, camera: CameraThread, worker: OptimizerWorker,
                 control: ControlWorker, supervisor, frame_stats: CycleStats, *,
                 telemetry: TelemetryStage | None = None, viewing=None,
                 records: FrameRecords | None = None, jobs=None):
        self.live = live  # .cfg: the daemon's configuration (a reload replaces it)
        self.arm, self.scene = world.arm, world.scene
        self.camera, self.worker, self.control = camera, worker, control
        self.supervisor = supervisor  # .fault (the first fault's line) and .fail(code, message)
        self.frame_stats = frame_stats
        self.stage_stats = {k: CycleStats(8192) for k in STAGES}
        self.telemetry, self.records = telemetry, records
        self.viewing = viewing  # a ViewingStage (Foxglove, MCAP, ROS 2) or None
        self.jobs = jobs  # the JobManager (amsipd.runtime.jobs): advanced every frame
        self.heartbeat_s = time.monotonic()
        self.started = False  # health() judges only a running part
        self.error: str | None = None
        self.workpiece = camera.perception.workpiece  # in use (a job's own, or the camera's)
        self.base_workpiece = self.workpiece  # the camera's (or the scene's) newest
        self._camera_version = self.workpiece.version
        self._job_workpiece = None  # a running job's own workpiece (None: the camera's)
        self.path_version = 0
        self.degraded = False  # perception has no usable frame for camera.hold_s
        # why the arm is held still, and the line's text (None: it may move); held from before
        # the control loop's first cycle until the first frame has judged it
        self.hold: tuple[Hold, str] | None = (Hold.STARTING, "starting")
        control.hold(True)
        self.blind = False  # a point of the arm is in never-seen space
        self.protective_stop: str | None = None

    @property
    def hold_reason(self) -> str | None:
        """The text of why the arm is held still (telemetry's), None while it may move."""
        return None if self.hold is None else self.hold[1]

    def run(self, stop: threading.Event) -> None:
        self.heartbeat_s = time.monotonic()
        self.started = True
        cfg = self.live.cfg
        sched_fifo(cfg.realtime, "frame", below=1)
        tight_timer_slack()
        metro = Metronome(cfg.loop.frame_rate_hz, self.frame_stats)
        k = 0
        try:
            while not stop.is_set():
                metro.wait(stop)
                if stop.is_set():
                    break
                self.heartbeat_s = time.monotonic()
                self.step(k)
                k += 1
        except Exception as e:  # reported to the supervisor, which stops the arm
            self.error = f"{type(e).__name__}: {e}"

    def health(self, now_s: float, stall_s: float) -> str | None:
        if self.error is not None:
            return f"the frame loop raised {self.error}"
        age = now_s - self.heartbeat_s
        if self.started and age > stall_s:
            return f"the frame loop has not run for {age:.2f} s (limit supervisor.frames_s = {stall_s:g} s)"
        return None

    def _perceive(self) -> None:
        """Take the newest perception result: a new workpiece to the safety layer, a new path
        to the control loop; then hold the arm still (:meth:`_hold`) before the first usable
        frame, without one for camera.hold_s, or while the arm is in never-seen space, and let
        it go when none of those holds."""
        res = self.camera.latest
        if res is not None:
            if res.workpiece.version != self._camera_version:
                self._camera_version = res.workpiece.version
                self.base_workpiece = res.workpiece
                if self._job_workpiece is None:
                    self._use(res.workpiece)
            if res.path is not None and res.path_version != self.path_version:
                self.path_version = res.path_version
                if self.jobs is not None:  # followed while the scene's own job runs
                    self.jobs.camera_path(res.path)
                else:
                    self.control.use_path(res.path)
        p = self.camera.perception
        hold_s = self.live.cfg.camera.hold_s
        degraded = p.usable_frames > 0 and time.monotonic() - p.good_t_s > hold_s
        if degraded != self.degraded:
            self.degraded = degraded
            if degraded:
                log.warning("camera: no usable frame for %.1f s (%s: %s): the map is held and the "
                            "arm slows to a stop", hold_s, p.status, p.message)
            else:
                log.info("camera: frames again (%s): the arm resumes", p.status)
        if p.usable_frames == 0:
            hold = (Hold.FIRST_FRAME, f"waiting for the first usable camera frame ({p.status}: {p.message})")
        elif degraded:
            hold = (Hold.NO_FRAME, f"no usable camera frame ({p.status})")
        elif self.blind:
            hold = (Hold.BLIND, "a point of the arm is in space the camera has not seen")
        elif p.surface is not None and self.path_version == 0:
            hold = (Hold.FIRST_PATH, "waiting for the camera's first path")
        else:
            hold = None
        self._hold(hold)

    def _use(self, wp) -> None:
        """``wp`` as the workpiece from this frame on: the safety layer's, the optimizer's and
        the index's; its version above the one in use (a consumer takes a new version only)."""
        if wp.version <= self.workpiece.version:
            wp = dataclasses.replace(wp, version=self.workpiece.version + 1)
        self.workpiece = wp
        self.control.use_workpiece(wp)

    def use_job_workpiece(self, wp) -> None:
        """A job's own workpiece while it runs (None: the camera's again); the frame loop's
        thread (the jobs call it from :meth:`step`)."""
        self._job_workpiece = wp
        self._use(self.base_workpiece if wp is None else wp)

    def _hold(self, hold: tuple[Hold, str] | None) -> None:
        """Hold the arm still (the shape held, the path clock capped at 0) for ``hold`` (why,
        and the line's text), or let it go (None); a line at each change where the kind of hold
        says so."""
        if hold == self.hold:
            return
        was, self.hold = self.hold, hold
        self.control.hold(hold is not None)
        if hold is not None and hold[0].level is not None:
            log.log(hold[0].level, "holding the arm still: %s (at monotonic %.6f s)", hold[1],
                    time.monotonic())
        elif hold is None and was is not None and was[0].says_release:
            log.info("the arm may move (at monotonic %.6f s): %s no longer holds", time.monotonic(),
                     was[1])

    def _judge(self, s, idx) -> None:
        """The protective stop (S of the actual arm < 0: in collision by the daemon's own
        geometry), and whether the arm is in never-seen space (the safety layer's field)."""
        if float(idx.S) < 0.0 and self.protective_stop is None:
            self.protective_stop = (
                f"protective stop: the actual arm is in collision by the daemon's own judgement "
                f"(S = {float(idx.S):.4g}, E = {float(idx.E):.4g}, U = {float(idx.U):.4g} at path "
                f"time {s.t_path:.2f} s, workpiece version {self.workpiece.version}); the arm is "
                "stopped")
            self.supervisor.fail(Exit.PROTECTIVE_STOP, self.protective_stop)
        if self.camera.perception.map is not None:
            body, hand_link = clearance(self.arm, self.control.controller.scene, s.q)
            self.blind = bool(float(body) < 0.0 or float(hand_link) < 0.0)

    def step(self, k: int) -> None:
        s = self.control.sample
        if s is None:
            return
        clock = time.perf_counter
        t0 = clock()
        self._perceive()
        t1 = clock()
        # a path just ordered from its start is at path time 0 until the samples follow it
        t_path = s.t_path if self.jobs is None else self.jobs.path_time(s)
        targets = frame_targets(self.control.path, t_path, self.scene.preview_s, self.arm)
        epoch = 0 if self.jobs is None else self.jobs.epoch
        self.worker.request(t_path, s.q, self.workpiece, targets, epoch)
        res = self.worker.latest()  # for telemetry and records: the control loop reads its own
        idx = evaluate(self.arm, self.control.controller.scene, s.q)
        self._judge(s, idx)
        if self.jobs is not None:
            self.jobs.frame(s, idx, res)
        t2 = clock()
        cfg = self.live.cfg
        publish = self.telemetry is not None and k % cfg.telemetry.every_n_frames == 0
        viewing = self.viewing is not None and not self.viewing.paused
        if publish or viewing:
            ctl = self.control.controller.cfg
            view = FrameView(s, res, idx, self.control.lifecycle, self.supervisor.fault,
                             {"kp_per_s": ctl.kp_per_s, "kv_per_s": ctl.kv_per_s},
                             self.workpiece.version, self.camera.perception.status,
                             self.degraded, self.camera.perception.message,
                             self.camera.latest, self.workpiece, self.control.path,
                             self.path_version,
                             hold=None if self.hold is None else self.hold[0],
                             hold_reason=self.hold_reason,
                             job=None if self.jobs is None else self.jobs.topic())
            if publish:
                self.telemetry.offer(view)
            if viewing:  # its own thread and slot: never waited for
                self.viewing.offer(view)
        t3 = clock()
        st = self.stage_stats
        st["perception"].add(t1 - t0, 0.0)
        st["optimizer_io"].add(t2 - t1, 0.0)
        st["telemetry"].add(t3 - t2, 0.0)
        if self.records is not None:
            p = self.camera.perception
            # the map's known cells for the report's figure: copied while the camera's thread may
            # be writing them (a figure may show a frame's update half done; nothing else reads it)
            known = None if p.map is None else (lambda: p.map.known.copy())
            self.records.add(s.t_path, s.q, idx, res, self.camera.latest, known)
