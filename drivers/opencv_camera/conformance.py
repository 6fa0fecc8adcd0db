"""The OpenCV camera's rig for the conformance suite (:mod:`hal.testing`): a short video it
writes itself into the suite's scratch directory (grey gradients, MJPG), played in a loop."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

FRAMES = 8
SIZE = (160, 120)  # px, width x height


class CameraRig:
    """:class:`hal.testing.camera.CameraRig` for :class:`~drivers.opencv_camera.OpenCVCamera`;
    the daemon's ``scene`` is given too, as the daemon gives it."""

    def __init__(self, work: Path):
        video = Path(work) / "conformance.avi"
        w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, SIZE, isColor=False)
        if not w.isOpened():
            raise RuntimeError("OpenCV has no MJPG writer here: the rig cannot make its video")
        ramp = np.tile(np.linspace(0, 255, SIZE[0], dtype=np.uint8), (SIZE[1], 1))
        for k in range(FRAMES):
            w.write(np.roll(ramp, 8 * k, axis=1))
        w.release()
        self.config = {"source": str(video), "loop": True, "scene": "paper-planar4"}

    def close(self) -> None:
        pass


def camera_rig(work) -> CameraRig:
    return CameraRig(work)
