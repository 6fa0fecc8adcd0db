"""``opencv_camera``: frames from ``cv2.VideoCapture`` (a device index such as 0, a video file,
or a stream URL). The camera's calibration is the daemon's (``camera.calibration``): this driver
only delivers images, stamped with the monotonic time of the read and the pose the daemon gave
(a camera on the hand knows no pose of its own)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Any

import cv2

from hal import CameraDriver, DriverConfigError, DriverFault, Frame, ViewHint, check_keys
from hal.image_size import MAX_PIXELS, ImageRefused, check_image_file, is_image
from hal.text import foreign

ALLOWED = {
    "source": "a device index (an integer >= 0), a video file path or a stream URL",
    "size": f"[width, height] px to ask the device for (at most {MAX_PIXELS / 1e6:g} megapixels), "
            "or null (its own); default null",
    "fps": "frames per second to ask the device for (a number > 0), or null; default null",
    "loop": "true | false: a video file starts again at its end; default false",
}


class OpenCVCamera(CameraDriver):
    """``grab()`` returns the next frame, or None at the end of a file or when the device gives
    none (the daemon then holds its map and slows the arm to a stop).

    Parameters: ``config`` (keys in :data:`ALLOWED`; the daemon adds ``scene``, which is not
    used here), ``name``, ``clock``.
    Raises: DriverConfigError for a bad key or value; DriverFault at start when the source does
    not open.
    """

    conformance = "drivers.opencv_camera.conformance:camera_rig"  # its rig for hal.testing

    def __init__(self, config: Mapping[str, Any], name: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(config, name)
        check_keys(self.name, self.config, ALLOWED, ignored=("scene",))
        src = self.config.get("source")
        if isinstance(src, bool) or not (isinstance(src, str) and src or isinstance(src, int) and src >= 0):
            raise self._bad("source", src)
        self.source = src
        size = self.config.get("size")
        if size is not None and not (isinstance(size, (list, tuple)) and len(size) == 2 and
                                     all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
                                     and size[0] * size[1] <= MAX_PIXELS):
            raise self._bad("size", size)
        fps = self.config.get("fps")
        if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float))
                                or not math.isfinite(fps) or fps <= 0):
            raise self._bad("fps", fps)
        loop = self.config.get("loop", False)
        if not isinstance(loop, bool):
            raise self._bad("loop", loop)
        self.size, self.fps, self.loop = size, fps, loop
        self._clock = clock
        self._cap = None
        self._seq = 0
        self.reads_failed = 0

    def _bad(self, key: str, value) -> DriverConfigError:
        return DriverConfigError(self.name, f"{key}: {foreign(repr(value), 120)} is not valid "
                                 f"(allowed: {ALLOWED[key]})")

    def _check_still_image(self) -> None:
        """A source that is an image file (OpenCV opens one as a one-frame sequence, decoding
        it at once) is sized from its header first: over the limits, the driver does not start."""
        if not (isinstance(self.source, str) and os.path.isfile(self.source)):
            return
        try:
            with open(self.source, "rb") as f:
                head = f.read(64)
            if is_image(head):
                check_image_file(self.source)
        except ImageRefused as e:
            raise DriverFault(self.name, f"source {foreign(self.source)}: {e}",
                              "give a smaller image, a video file or a device") from None
        except OSError:
            pass  # VideoCapture says it did not open

    def _start(self) -> None:
        self._check_still_image()
        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            raise DriverFault(self.name, f"cv2.VideoCapture({foreign(repr(self.source))}) did not open",
                              "check the device index, the file path or the URL")
        w, h = cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)
        if w * h > MAX_PIXELS:  # a video whose frames each exceed the limit
            cap.release()
            raise DriverFault(self.name, f"source {foreign(self.source)}: frames of {w:.0f} x {h:.0f} px "
                              f"are above the limit of {MAX_PIXELS / 1e6:g} megapixels",
                              "give a smaller video or ask the device for a smaller size")
        if self.size is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        if self.fps is not None:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        self._cap = cap

    def _release(self) -> None:
        # the base class calls this from the thread that read last (never under a read in
        # flight: VideoCapture.release during read() in another thread is a segfault)
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def _grab(self, hint: ViewHint | None) -> Frame | None:
        cap = self._cap
        if cap is None:
            return None
        ok, image = cap.read()
        if not ok and self.loop and isinstance(self.source, str):
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, image = cap.read()
        if not ok or image is None:
            self.reads_failed += 1
            return None
        frame = Frame(t_s=float(self._clock()), seq=self._seq, image=image,
                      pose=None if hint is None else hint.pose)
        self._seq += 1
        return frame
