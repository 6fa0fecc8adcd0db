"""The frame loop: the master clock at the camera's video rate (33 Hz) on absolute deadlines.
Each frame: perception (grab a frame, update the workpiece) -> a request to the optimizer for one
GA generation at t* with that workpiece -> the index of the actual arm -> telemetry. It never
waits on the optimizer (a request is a write into a slot) and never on a subscriber (a put that
would block is dropped).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..core.index import evaluate
from ..core.model import ArmModel, SceneModel
from ..schema.daemon import DaemonConfig
from .camera import CameraThread
from .control_loop import ControlLoop
from .payloads import FrameView
from .realtime import sched_fifo, tight_timer_slack
from .telemetry import TelemetryStage
from .timing import CycleStats, Metronome
from .worker import OptimizerWorker

STAGES = ("perception", "optimizer_io", "telemetry")
log = logging.getLogger("amsipd")


@dataclass
class FrameRecords:
    """Per-frame records of a run (for ``amsipd run --out``): path time (s), the actual q (rad),
    its E, U, S, the imaginary arm's S, the q_d the actual arm is pulled towards (rad) and the
    GA's best at t* (rad)."""

    rows: list = field(default_factory=list)
    views: list = field(default_factory=list)  # (t_path, image, polylines_px) now and then
    maps: list = field(default_factory=list)  # (t_path, band grid, known, origin_m, cell_m) now and then
    every_s: float = 2.0  # how often a camera view and the map are kept (path time s)

    def add(self, t_path, q, idx, res, perceived=None, known=None) -> None:
        """One frame; ``perceived`` the newest perception result and ``known`` a callable giving
        the map's known cells, kept every ``every_s`` of path time for the report's figures."""
        nan = np.full(q.shape, np.nan)
        self.rows.append((t_path, q.copy(), float(idx.E), float(idx.U), float(idx.S),
                          float("nan") if res is None else res.S,
                          q.copy() if res is None else res.q_target.copy(),
                          nan if res is None or res.q_best is None else res.q_best.copy()))
        if perceived is not None and perceived.frame is not None and \
                perceived.frame.image is not None and \
                (not self.views or t_path - self.views[-1][0] >= self.every_s):
            self.views.append((t_path, perceived.frame.image, perceived.polylines_px))
            wp = perceived.workpiece
            self.maps.append((t_path, wp.grid.copy(), None if known is None else known(),
                              wp.grid_origin_m, wp.grid_h_m))

    def arrays(self) -> dict[str, np.ndarray]:
        cols = ("t", "q", "E", "U", "S", "S_ga", "q_target", "q_best")
        return {c: np.array([r[i] for r in self.rows]) for i, c in enumerate(cols)}


class FrameLoop:
    """The frame thread's body (:meth:`run`). ``cfg`` is read every frame, so a reload of its
    live fields (telemetry.every_n_frames) takes effect at the next frame. The camera's thread
    delivers perception results into ``camera.latest``; the telemetry stage publishes from its
    own thread."""

    def __init__(self, get_cfg: Callable[[], DaemonConfig], arm: ArmModel, scene: SceneModel,
                 camera: CameraThread, worker: OptimizerWorker, control: ControlLoop,
                 frame_stats: CycleStats, telemetry: TelemetryStage | None = None,
                 records: FrameRecords | None = None, fault: Callable[[], str | None] = lambda: None,
                 lifecycle: Callable[[], str] = lambda: "?", targets: Callable | None = None,
                 viewing=None):
        self.get_cfg, self.arm, self.scene = get_cfg, arm, scene
        self.camera, self.worker, self.control = camera, worker, control
        self.frame_stats = frame_stats
        self.stage_stats = {k: CycleStats(8192) for k in STAGES}
        self.telemetry, self.records = telemetry, records
        self.viewing = viewing  # a ViewingStage (Foxglove, MCAP, ROS 2) or None
        self.fault, self.lifecycle, self.targets = fault, lifecycle, targets
        self.heartbeat_s = time.monotonic()
        self.started = False  # health() judges only a running part
        self.error: str | None = None
        self.workpiece = camera.perception.workpiece
        self.path_version = 0
        self.degraded = False  # perception has no usable frame for camera.hold_s

    def run(self, stop: threading.Event) -> None:
        self.heartbeat_s = time.monotonic()
        self.started = True
        cfg = self.get_cfg()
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
        to the control loop; without a usable frame for camera.hold_s the arm slows to a stop
        (the path clock's cap), and it resumes when frames return."""
        res = self.camera.latest
        if res is not None:
            if res.workpiece.version != self.workpiece.version:
                self.workpiece = res.workpiece
                self.control.controller.use_workpiece(res.workpiece)
            if res.path is not None and res.path_version != self.path_version:
                first = self.path_version == 0
                self.path_version = res.path_version
                self.control.use_path(res.path)
                if first and not self.degraded:
                    self.control.clock.cap = 1.0  # the camera's first path: the hand may go
        p = self.camera.perception
        hold_s = self.get_cfg().camera.hold_s
        degraded = time.monotonic() - p.good_t_s > hold_s
        if degraded != self.degraded:
            self.degraded = degraded
            self.control.hold_shape = degraded
            self.control.clock.cap = 0.0 if degraded else 1.0
            if degraded:
                log.warning("camera: no usable frame for %.1f s (%s: %s): the map is held and the "
                            "arm slows to a stop", hold_s, p.status, p.message)
            else:
                log.info("camera: frames again (%s): the arm resumes", p.status)

    def step(self, k: int) -> None:
        s = self.control.sample
        if s is None:
            return
        clock = time.perf_counter
        t0 = clock()
        self._perceive()
        t1 = clock()
        targets = None if self.targets is None else self.targets(s.t_path, self.control.path)
        self.worker.request(s.t_path, s.q, self.workpiece, targets)
        res = self.worker.last
        idx = evaluate(self.arm, self.control.controller.scene, s.q)
        t2 = clock()
        cfg = self.get_cfg()
        publish = self.telemetry is not None and k % cfg.telemetry.every_n_frames == 0
        viewing = self.viewing is not None and not self.viewing.paused
        if publish or viewing:
            ctl = self.control.controller.cfg
            view = FrameView(s, res, idx, self.lifecycle(), self.fault(),
                             {"kp_per_s": ctl.kp_per_s, "kv_per_s": ctl.kv_per_s},
                             self.workpiece.version, self.camera.perception.status,
                             self.degraded, self.camera.perception.message,
                             self.camera.latest, self.workpiece, self.control.path,
                             self.path_version)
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
