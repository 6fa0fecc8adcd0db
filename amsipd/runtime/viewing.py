"""The viewing stage: the live Foxglove view, the daemon's MCAP file and the ROS 2 topics, in a
thread of their own, fed by the frame loop through a latest-value slot (:meth:`offer`, the same
rule as :class:`amsipd.runtime.telemetry.TelemetryStage`).

- Never the control thread, never the frame loop's time: the frame loop only drops the frame's
  view into the slot; a view that comes before the previous one was taken replaces it
  (``dropped`` counts them). The Foxglove server queues per viewer and drops the oldest message
  for a slow one: a slow viewer loses messages, never frames.
- Never raising into the daemon: every sink counts its errors and logs at most one line per
  10 s; an exception in this thread ends the stage with an error line, and the arm goes on (the
  viewing is not a safety function, so the supervisor does not stop the arm for it: README).
- Timing: ``stats[stage]`` per call: ``payloads`` (the JSON payloads, stamped as the Zenoh
  telemetry stamps them), ``arrays`` (both arms, the points and their bands), ``build`` (the
  Foxglove messages), ``live`` and ``mcap`` (logging to each), ``image`` (JPEG and annotations),
  ``ros2`` (CDR, attachment, put).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable

import numpy as np

from ..core.kinematics import hand
from ..core.model import ArmModel, SceneModel
from ..errors import AmsipError
from ..schema.daemon import DaemonConfig
from .foxglove_view import FoxgloveView, viz_frame, viz_scene
from .payloads import FrameView
from .telemetry import Stamper
from .timing import CycleStats

log = logging.getLogger("amsipd.viewing")

STAGES = ("payloads", "arrays", "build", "live", "mcap", "image", "ros2")
SCENE_REFRESH_S = 1.0  # a changed workpiece or path is redrawn at most this often


class ViewingStage:
    """The viewing sinks of one daemon. ``build_payloads(view) -> {topic: payload}`` makes the
    JSON payloads (unstamped); ``session`` is the daemon's Zenoh session for ROS 2 (None: no
    ROS 2). Opening raises ConfigError/AmsipError, naming the part that failed."""

    def __init__(self, cfg: DaemonConfig, arm: ArmModel, scene: SceneModel,
                 build_payloads: Callable[[FrameView], dict], *, session: Any = None,
                 zid: str = "0", mcap_path: str | None = None):
        t = cfg.telemetry
        self.arm, self.scene, self.build_payloads = arm, scene, build_payloads
        self.image_every = t.foxglove.image_every_n_frames
        self.image_width = t.foxglove.image_width_px
        self.joint_names = [f"joint_{k + 1}" for k in range(arm.n)]
        self.stamper = Stamper(cfg.robot_id, zid=zid)
        self.stats = {k: CycleStats(8192) for k in STAGES}
        self.view: FoxgloveView | None = None
        self.ros2 = None
        self._view = None
        self._wake = threading.Event()
        self.taken = self.dropped = 0
        self.error: str | None = None
        self._viz = viz_scene(scene)
        self._scene_key = (scene.workpiece.version, 0)
        self._scene_t = -float("inf")
        self._image_seq = -1
        self._handler_on = False
        mcap_path = mcap_path if mcap_path is not None else t.mcap.path
        try:
            if t.foxglove.enabled or mcap_path is not None:
                self.view = FoxgloveView(self.joint_names, self._viz,
                                         listen=t.foxglove.listen if t.foxglove.enabled else None,
                                         mcap_path=mcap_path, mcap_compression=t.mcap.compression,
                                         name=f"amsipd {cfg.robot_id}", backlog=t.foxglove.backlog,
                                         allow_overwrite=True)
                logging.getLogger("amsipd").addHandler(self.view.log_queue)
                self._handler_on = True
            if t.ros2.enabled:
                if session is None:
                    raise AmsipError("telemetry.ros2 needs the daemon's Zenoh session "
                                     "(telemetry.enabled: true)")
                from .ros2 import Ros2Publisher

                self.ros2 = Ros2Publisher(session, cfg.robot_id, self.joint_names,
                                          domain_id=t.ros2.domain_id, node_name=t.ros2.node_name)
        except Exception:
            self.close()
            raise

    @property
    def enabled(self) -> bool:
        return self.view is not None or self.ros2 is not None

    def warm(self, q: np.ndarray) -> None:
        """Call the kinematics kernels this stage uses once (before the loops run); never
        raises (a failure is logged, and the stage's own thread meets it again)."""
        try:
            viz_frame(self.arm, self.scene, q, q, q, 0.0, q_target=q, viz=self._viz)
            hand(self.arm, q)
        except Exception as e:
            log.warning("viewing: warm-up failed: %s: %s", type(e).__name__, e)

    # -- the frame loop's side ---------------------------------------------------------------
    def offer(self, view: FrameView) -> None:
        """The frame's view into the slot (a dict store and an Event.set: never blocks)."""
        if self._view is not None:
            self.dropped += 1
        self._view = view
        self._wake.set()

    def wake(self) -> None:
        self._wake.set()

    # -- the stage's thread -------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        try:
            while not stop.is_set():
                self._wake.wait(0.1)
                self._wake.clear()
                view, self._view = self._view, None
                if view is not None:
                    self.taken += 1
                    self.step(view)
        except Exception as e:  # the viewing ends; the arm goes on
            self.error = f"{type(e).__name__}: {e}"
            log.error("viewing stopped: %s (the arm goes on; Foxglove, MCAP and ROS 2 are "
                      "off until a restart)", self.error)

    def step(self, v: FrameView) -> None:
        clock = time.perf_counter
        s, res = v.sample, v.result
        now_ns = time.time_ns()
        if self.view is not None:
            t0 = clock()
            self._refresh_scene(v)
            if self.view.wants_frame():
                payloads = {k: self.stamper.stamp(k, p) for k, p in self.build_payloads(v).items()}
                t1 = clock()
                frame = viz_frame(self.arm, self.scene, s.q, s.qdot, s.command, s.t_path,
                                  None if res is None else res.q_target, viz=self._viz,
                                  path=v.path)
                t2 = clock()
                self.view.log_frame(frame, payloads, log_time_ns=now_ns)
                st = self.view.counters.stage_s
                self.stats["payloads"].add(t1 - t0, 0.0)
                self.stats["arrays"].add(t2 - t1, 0.0)
                for k in ("build", "live", "mcap"):
                    if k in st:
                        self.stats[k].add(st[k], 0.0)
            p = v.perception
            if p is not None and p.frame is not None and p.frame.image is not None and \
                    p.seq != self._image_seq and self.taken % self.image_every == 0 and \
                    self.view.wants_image():
                self._image_seq = p.seq
                t3 = clock()
                self.view.log_image(p.frame.image, p.polylines_px, self.image_width, now_ns)
                self.stats["image"].add(clock() - t3, 0.0)
        if self.ros2 is not None:
            t4 = clock()
            self.ros2.publish(s.q, s.qdot, hand(self.arm, s.q), stamp_ns=now_ns)
            self.stats["ros2"].add(clock() - t4, 0.0)

    def _refresh_scene(self, v: FrameView) -> None:
        """A new workpiece or path is redrawn, at most every SCENE_REFRESH_S (an object map
        changes with every frame; drawing its bands takes milliseconds)."""
        wp = v.workpiece
        key = (wp.version if wp is not None else self._scene_key[0], v.path_version)
        if key == self._scene_key:
            return
        now = time.monotonic()
        if now - self._scene_t < SCENE_REFRESH_S:
            return
        self._scene_key, self._scene_t = key, now
        self._viz = viz_scene(self.scene, wp, v.path)
        self.view.set_scene(self._viz)

    def summary(self) -> dict:
        return {k: st.summary() for k, st in self.stats.items() if st.n}

    def close(self) -> None:
        """ROS 2 undeclared (the session stays open), the server stopped, the file finished."""
        if self._handler_on and self.view is not None:
            logging.getLogger("amsipd").removeHandler(self.view.log_queue)
            self._handler_on = False
        for part in (self.ros2, self.view):
            if part is not None:
                try:
                    part.close()
                except Exception as e:
                    log.warning("viewing: closing %s: %s", type(part).__name__, e)
