"""The camera's own thread: at the video rate, tell the camera where it is (the hand, looking
``camera.lookahead_s`` ahead along the path), grab a frame, run the perception stage on it, and
keep the newest :class:`PerceptionResult` in a latest-value slot. The frame loop never waits on a
camera: a grab that does not return stalls only this thread, and the supervisor sees it from the
heartbeat (:meth:`CameraThread.health`)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from hal import CameraDriver, ViewHint

from ..core.kinematics import hand
from ..core.model import ArmModel, HandPath
from .perception_stage import Perception, PerceptionResult
from .timing import CycleStats, Metronome

log = logging.getLogger("amsipd")


def camera_pose(hand_m: np.ndarray, path: HandPath, t_path_s: float, lookahead_s: float) -> np.ndarray:
    """The camera's pose (3 x 3, camera plane -> work plane): its view centred on the hand moved
    by the path's advance over the next ``lookahead_s`` seconds, axes as the work plane's."""
    ahead = path.position(t_path_s + lookahead_s) - path.position(t_path_s)
    pose = np.eye(3)
    pose[:2, 2] = np.asarray(hand_m, float)[:2] + ahead[:2]
    return pose


class CameraThread:
    """``latest`` is the newest perception result (None before the first frame); ``grabs``
    counts the grab() calls that returned, ``empty`` those that returned no frame."""

    def __init__(self, camera: CameraDriver, perception: Perception, arm: ArmModel,
                 scene_path: HandPath, rate_hz: float, stall_s: float, lookahead_s: float,
                 sample: Callable = lambda: None):
        self.camera, self.perception, self.arm = camera, perception, arm
        self.scene_path, self.rate_hz, self.stall_s = scene_path, rate_hz, stall_s
        self.lookahead_s, self.sample = lookahead_s, sample
        self.latest: PerceptionResult | None = None
        self.grabs = 0
        self.empty = 0
        self.heartbeat_s = time.monotonic()
        self.started = False  # health() judges only a running part
        self.error: str | None = None
        self.stats = CycleStats(4096)

    def path(self) -> HandPath:
        """The hand path in use: the camera's once it has one, the scene's before."""
        return self.perception.path or self.scene_path

    def hint(self) -> ViewHint | None:
        s = self.sample()
        if s is None:
            return None
        path = self.path()
        return ViewHint(camera_pose(hand(self.arm, s.q), path, s.t_path, self.lookahead_s), s.t_path)

    def run(self, stop: threading.Event) -> None:
        self.heartbeat_s = self.perception.good_t_s = time.monotonic()
        self.started = True
        metro = Metronome(self.rate_hz, self.stats)
        try:
            while not stop.is_set():
                metro.wait(stop)
                if stop.is_set():
                    break
                hint = self.hint()
                frame = self.camera.grab(hint)
                self.grabs += 1
                self.empty += frame is None
                s_now = 0.0 if hint is None else hint.t_path_s * self.scene_path.speed_m_s
                self.latest = self.perception.process(frame, s_now)
                self.heartbeat_s = time.monotonic()
        except Exception as e:  # reported by health(); the supervisor stops the arm
            self.error = f"{type(e).__name__}: {e}"

    def health(self, now_s: float) -> str | None:
        if self.error is not None:
            return f"the camera failed: {self.error}"
        age = now_s - self.heartbeat_s
        if self.started and age > self.stall_s:
            return (f"the camera's grab() has not returned for {age:.2f} s (limit "
                    f"supervisor.camera_s = {self.stall_s:g} s)")
        return None
