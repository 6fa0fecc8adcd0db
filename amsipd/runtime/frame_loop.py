"""The frame loop: the master clock at the camera's video rate (33 Hz) on absolute deadlines.
Each frame: perception (grab a frame, update the workpiece) -> a request to the optimizer for one
GA generation at t* with that workpiece -> the index of the actual arm -> telemetry. It never
waits on the optimizer (a request is a write into a slot) and never on a subscriber (a put that
would block is dropped).
"""

from __future__ import annotations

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
from .perception import Perception
from .realtime import sched_fifo, tight_timer_slack
from .telemetry import TelemetryStage
from .timing import CycleStats, Metronome
from .worker import OptimizerWorker

STAGES = ("perception", "optimizer_io", "telemetry")


@dataclass
class FrameRecords:
    """Per-frame records of a run (for ``amsipd run --out``): path time (s), the actual q (rad),
    its E, U, S, and the imaginary arm's S and q_d (rad)."""

    rows: list = field(default_factory=list)

    def add(self, t_path, q, idx, res) -> None:
        self.rows.append((t_path, q.copy(), float(idx.E), float(idx.U), float(idx.S),
                          float("nan") if res is None else res.S,
                          q.copy() if res is None else res.q_target.copy()))

    def arrays(self) -> dict[str, np.ndarray]:
        cols = ("t", "q", "E", "U", "S", "S_ga", "q_target")
        return {c: np.array([r[i] for r in self.rows]) for i, c in enumerate(cols)}


class FrameLoop:
    """The frame thread's body (:meth:`run`). ``cfg`` is read every frame, so a reload of its
    live fields (telemetry.every_n_frames) takes effect at the next frame. The camera delivers
    into ``camera.latest`` from its own thread; the telemetry stage publishes from its own."""

    def __init__(self, get_cfg: Callable[[], DaemonConfig], arm: ArmModel, scene: SceneModel,
                 camera: CameraThread, worker: OptimizerWorker, control: ControlLoop,
                 frame_stats: CycleStats, telemetry: TelemetryStage | None = None,
                 records: FrameRecords | None = None, fault: Callable[[], str | None] = lambda: None,
                 lifecycle: Callable[[], str] = lambda: "?"):
        self.get_cfg, self.arm, self.scene = get_cfg, arm, scene
        self.camera, self.worker, self.control = camera, worker, control
        self.perception = Perception(scene)
        self.frame_stats = frame_stats
        self.stage_stats = {k: CycleStats(8192) for k in STAGES}
        self.telemetry, self.records = telemetry, records
        self.fault, self.lifecycle = fault, lifecycle
        self.heartbeat_s = time.monotonic()
        self.started = False  # health() judges only a running part
        self.error: str | None = None
        self._seen_seq = -1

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

    def _new_frame(self):
        frame = self.camera.latest
        if frame is None or frame.seq == self._seen_seq:
            return None
        self._seen_seq = frame.seq
        return frame

    def step(self, k: int) -> None:
        s = self.control.sample
        if s is None:
            return
        clock = time.perf_counter
        t0 = clock()
        workpiece = self.perception.update(self._new_frame())
        t1 = clock()
        self.worker.request(s.t_path, s.q, workpiece)
        res = self.worker.last
        idx = evaluate(self.arm, self.scene, s.q)
        t2 = clock()
        cfg = self.get_cfg()
        if self.telemetry is not None and k % cfg.telemetry.every_n_frames == 0:
            ctl = self.control.controller.cfg
            self.telemetry.offer(FrameView(s, res, idx, self.lifecycle(), self.fault(),
                                           {"kp_per_s": ctl.kp_per_s, "kv_per_s": ctl.kv_per_s},
                                           workpiece.version))
        t3 = clock()
        st = self.stage_stats
        st["perception"].add(t1 - t0, 0.0)
        st["optimizer_io"].add(t2 - t1, 0.0)
        st["telemetry"].add(t3 - t2, 0.0)
        if self.records is not None:
            self.records.add(s.t_path, s.q, idx, res)
