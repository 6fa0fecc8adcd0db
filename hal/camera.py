"""The camera contract: the :class:`Frame` snapshot and the abstract :class:`CameraDriver`
(start, grab, stop), whose base class checks the state once.

A frame is what a camera delivers: pixels, or, for a stand-in that "sees" outlines directly, the
outlines themselves in work-plane metres. Turning either into the workpiece the optimizer uses is
the daemon's perception stage, not the driver's.
"""

from __future__ import annotations

import abc
import threading
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .faults import DriverConfigError, DriverFault, NotActiveError


@dataclass(frozen=True)
class Frame:
    """One grabbed frame.

    ``t_s`` monotonic clock time of the exposure (s); ``seq`` the driver's frame counter
    (increasing; a gap is a dropped frame); ``image`` the pixels (H, W) or (H, W, 3) uint8, None
    where the driver has none; ``outlines_m`` closed outlines of what was seen, each (k, 2) in
    work-plane metres, for a driver that sees outlines directly (None for a real camera, whose
    image the perception stage reads); ``pose`` the camera pose the frame was taken from, a 3 x 3
    homogeneous transform of the work plane (None where unknown).
    """

    t_s: float
    seq: int
    image: np.ndarray | None = None
    outlines_m: tuple[np.ndarray, ...] | None = None
    pose: np.ndarray | None = None


@dataclass(frozen=True)
class ViewHint:
    """Where the daemon expects a hand-mounted camera to be at the next frame: ``pose`` the 3 x 3
    homogeneous transform from the camera plane to the work plane, ``t_path_s`` the path time
    (s). A simulated camera renders its view from it (and times its scene's events by it); a
    real camera ignores it."""

    pose: np.ndarray
    t_path_s: float = 0.0


class CameraDriver(abc.ABC):
    """Base of every camera driver.

    Parameters: ``config`` one mapping of driver options, kept read-only as ``self.config``;
    ``name`` the device name used in every message (default the class name).
    Threads: start() and stop() hold one lock; grab() is for one grabbing thread and does not
    hold it during the hook (see grab()). The device is released (``_release``) by whichever
    side comes last: stop() when no grab is under way, else the grabbing thread as its grab
    returns. A device is never freed under a read in flight (OpenCV's ``VideoCapture.release``
    during a ``read`` in another thread is a segmentation fault).
    """

    def __init__(self, config: Mapping[str, Any], name: str | None = None):
        self.name = name or type(self).__name__
        if not isinstance(config, Mapping):
            raise DriverConfigError(self.name, f"config is a {type(config).__name__} (allowed: a mapping)")
        self.config = types.MappingProxyType(dict(config))
        self._started = False
        self._grabbing = False  # a grab() hook is under way (in the grabbing thread)
        self._released = True  # nothing to release before start()
        self._lock = threading.RLock()

    @property
    def started(self) -> bool:
        """Whether start() has run and stop() has not."""
        return self._started

    def start(self) -> None:
        """Start streaming (``_start``); a no-op when started. Raises: the hook's DriverFault."""
        with self._lock:
            if not self._started:
                self._guarded("start", self._start)
                self._started = True
                self._released = False

    def grab(self, hint: ViewHint | None = None) -> Frame | None:
        """The next frame (``_grab``), or None when the camera has none to give now (a dropped
        frame, the end of a recording); a driver may block until its next frame, but should not
        for longer than a few frame periods. One thread grabs; the lock is not held during the
        hook, so stop() from another thread never waits for a grab that hangs (``_stop`` may
        make a blocked ``_grab`` return where the device allows it). A grab that returns after
        stop() releases the device (``_release``) before it returns.

        Raises: NotActiveError before start() or after stop(); the hook's DriverFault.
        """
        with self._lock:
            if not self._started:
                raise NotActiveError(self.name, "grab() before start()", "call start() first")
            self._grabbing = True
        try:
            return self._guarded("grab", lambda: self._grab(hint))
        finally:
            with self._lock:
                self._grabbing = False
                if not self._started:  # stopped while this grab was under way: ours to free
                    self._release_once()

    def stop(self) -> None:
        """Stop streaming (``_stop``), and release the device (``_release``) unless a grab is
        under way in another thread, which then releases it when it returns; a no-op when not
        started. Never waits for a grab. Raises: the hooks' DriverFault."""
        with self._lock:
            if self._started:
                self._started = False
                try:
                    self._guarded("stop", self._stop)
                finally:
                    if not self._grabbing:
                        self._release_once()

    @property
    def grabbing(self) -> bool:
        """Whether a grab() is under way (after stop(): the device is not released yet)."""
        return self._grabbing

    def _release_once(self) -> None:
        if not self._released:
            self._released = True
            self._guarded("release", self._release)

    def _start(self) -> None:
        """Hook: open the device and start streaming."""

    @abc.abstractmethod
    def _grab(self, hint: ViewHint | None) -> Frame | None:
        """Hook: the next frame, or None for none now (``hint``: see :class:`ViewHint`)."""

    def _stop(self) -> None:
        """Hook: stop streaming; may run while ``_grab`` is under way in another thread, so it
        must not free what a grab uses (that is ``_release``'s)."""

    def _release(self) -> None:
        """Hook: release the device; never while a ``_grab`` is under way (the base class
        calls it from the last of stop() and a grab in flight)."""

    def _guarded(self, verb: str, hook: Callable[[], Any]) -> Any:
        try:
            return hook()
        except DriverFault:
            raise
        except Exception as e:
            raise DriverFault(self.name, f"{verb}() failed: {type(e).__name__}: {e}") from e
