"""The camera's own thread: grab() at the video rate and keep the newest frame in a latest-value
slot. The frame loop never waits on a camera: a grab that does not return stalls only this
thread, and the supervisor sees that from the heartbeat (:meth:`CameraThread.health`)."""

from __future__ import annotations

import threading
import time

from hal import CameraDriver, Frame

from .timing import CycleStats, Metronome


class CameraThread:
    """``latest`` is the newest frame (None before the first); ``grabs`` counts the grab() calls
    that returned, ``empty`` those that returned no frame."""

    def __init__(self, camera: CameraDriver, rate_hz: float, stall_s: float):
        self.camera, self.rate_hz, self.stall_s = camera, rate_hz, stall_s
        self.latest: Frame | None = None
        self.grabs = 0
        self.empty = 0
        self.heartbeat_s = time.monotonic()
        self.started = False  # health() judges only a running part
        self.error: str | None = None
        self.stats = CycleStats(4096)

    def run(self, stop: threading.Event) -> None:
        self.heartbeat_s = time.monotonic()
        self.started = True
        metro = Metronome(self.rate_hz, self.stats)
        try:
            while not stop.is_set():
                metro.wait(stop)
                if stop.is_set():
                    break
                frame = self.camera.grab()
                self.grabs += 1
                if frame is None:
                    self.empty += 1
                else:
                    self.latest = frame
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
