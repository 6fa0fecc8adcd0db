"""The camera checks: the subset of the arm checks that a camera's contract (``hal/camera.py``)
has: the order start -> grab -> stop, well-formed frames, an unknown config key.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from ..camera import Frame
from ..config import camera_driver
from ..faults import DriverConfigError, NotActiveError
from . import Failed

SOURCE = "conformance.yaml: camera.config"
NO_SUCH_KEY = "conformance_no_such_key"
GRABS = 20  # frames asked for by the frame check
FIRST_FRAME_S = 5.0  # the first frame may take this long (a renderer warming up)
STOP_S = 1.0  # stop() from another thread returns within this, even during a grab


class CameraRig(Protocol):
    """What a camera driver supplies so the suite runs it without a device: ``config`` a
    mapping that runs (a scene, a recorded video in the scratch directory); ``ignored`` the keys
    the daemon adds that the driver ignores (a camera's ``scene``)."""

    config: Mapping[str, Any]

    def close(self) -> None:
        """Remove what the rig made."""


def _open(cls, rig: CameraRig, **extra):
    return camera_driver(cls, {**rig.config, **extra}, source=SOURCE)


def _expect(kind, what: str, fn) -> BaseException:
    try:
        fn()
    except kind as e:
        return e
    except Exception as e:  # noqa: BLE001
        raise Failed(f"{what}: raised {type(e).__name__}: {e} (need {kind.__name__})") from e
    raise Failed(f"{what}: no {kind.__name__}")


def _frame_problem(f) -> str | None:
    if not isinstance(f, Frame):
        return f"a {type(f).__name__}, not a hal.Frame or None"
    if not math.isfinite(f.t_s):
        return f"t_s {f.t_s!r} is not finite"
    if f.image is None and f.outlines_m is None:
        return "neither an image nor outlines"
    if f.image is not None:
        im = f.image
        if not isinstance(im, np.ndarray) or im.dtype != np.uint8 or not (
                im.ndim == 2 or im.ndim == 3 and im.shape[2] == 3) or 0 in im.shape:
            return (f"image {getattr(im, 'dtype', type(im).__name__)} {getattr(im, 'shape', '')} "
                    "(need (H, W) or (H, W, 3) uint8)")
    for o in f.outlines_m or ():
        o = np.asarray(o)
        if o.ndim != 2 or o.shape[1] != 2 or not np.isfinite(o).all():
            return f"an outline of shape {o.shape} (need (k, 2) finite metres)"
    return None


def unknown_key(cls, rig: CameraRig) -> str:
    """An unknown key fails at construction, in one line naming the file and section, the key
    and the allowed keys."""
    e = _expect(DriverConfigError, f"construction with {NO_SUCH_KEY}: 1 in the config",
                lambda: _open(cls, rig, **{NO_SUCH_KEY: 1}))
    text = str(e)
    if "\n" in text or not text.startswith(f"{SOURCE}: ") or NO_SUCH_KEY not in text or \
            "(allowed:" not in text:
        raise Failed(f"the message {text!r} must be one line starting {SOURCE!r}, naming "
                     f"{NO_SUCH_KEY} and '(allowed: ...)'")
    return ""


def lifecycle(cls, rig: CameraRig) -> str:
    """grab() before start() and after stop() raises NotActiveError; start() and stop() twice
    are no-ops; the frames in between are well formed, their seq increasing, t_s not going back."""
    cam = _open(cls, rig)
    try:
        _expect(NotActiveError, "grab() before start()", lambda: cam.grab(None))
        cam.start()
        cam.start()
        frames, grabs, t_end = [], 0, time.monotonic() + FIRST_FRAME_S
        while grabs < GRABS or (not frames and time.monotonic() < t_end):
            grabs += 1
            f = cam.grab(None)
            if f is None:
                continue
            why = _frame_problem(f)
            if why is not None:
                raise Failed(f"grab() returned {why}")
            if frames and (f.seq <= frames[-1].seq or f.t_s < frames[-1].t_s):
                raise Failed(f"frame seq {f.seq} at t_s {f.t_s:.6f} after seq {frames[-1].seq} at "
                             f"{frames[-1].t_s:.6f} (need seq increasing, t_s not going back)")
            frames.append(f)
        if not frames:
            raise Failed(f"{grabs} grabs in {FIRST_FRAME_S:g} s gave no frame")
        cam.stop()
        cam.stop()
        _expect(NotActiveError, "grab() after stop()", lambda: cam.grab(None))
    finally:
        cam.stop()
    return f"{len(frames)} frames of {grabs} grabs"


def stop_during_grabs(cls, rig: CameraRig) -> str:
    """stop() from another thread while one thread grabs returns within STOP_S, and the grabbing
    thread's next grab() raises NotActiveError (the device released by the last of the two)."""
    cam = _open(cls, rig)
    cam.start()
    seen: list = []

    def grab():
        try:
            while True:
                cam.grab(None)
        except NotActiveError as e:
            seen.append(e)
        except Exception as e:  # noqa: BLE001 - reported below
            seen.append(e)
    t = threading.Thread(target=grab, daemon=True, name="conformance grab")
    t.start()
    time.sleep(0.1)
    t0 = time.monotonic()
    cam.stop()
    took = time.monotonic() - t0
    t.join(STOP_S + 1.0)
    if took > STOP_S:
        raise Failed(f"stop() during grabs took {took:.2f} s (need < {STOP_S:g} s: it never waits "
                     "for a grab)")
    if t.is_alive():
        raise Failed("after stop() the grabbing thread's grab() did not return")
    if not seen or not isinstance(seen[0], NotActiveError):
        raise Failed(f"after stop() the grabbing thread got {seen[0]!r} (need NotActiveError)")
    return ""


CHECKS = {f.__name__: f for f in (unknown_key, lifecycle, stop_during_grabs)}
