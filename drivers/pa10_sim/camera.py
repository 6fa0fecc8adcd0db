"""A stand-in camera that "sees" the scene file's workpiece outline directly: the perception
stand-in for runs without images."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from amsipd.core.world import load_world
from amsipd.errors import ConfigError
from hal import CameraDriver, DriverConfigError, Frame, check_keys

ALLOWED = {
    "scene": "a scene name or path (e.g. paper-planar4)",
    "stall_after_s": "a number >= 0 (s) after the first grab, or null: grab() then blocks until stop() "
                     "(a camera that hangs); default null",
    "drop_after_s": "a number >= 0 (s) after the first grab, or null: grab() then returns no frame for "
                    "drop_for_s (a camera that stops delivering); default null",
    "drop_for_s": "a number > 0 (s); default 1e9 (for good)",
    "shift_after_s": "a number >= 0 (s) after the first grab, or null: the outline then moves by shift_m "
                     "(a workpiece that moved, or a view out of step with the arm); default null",
    "shift_m": "[dx, dy] m, finite; default [0, 0]",
}
log = logging.getLogger("amsipd.drivers.pa10_sim")


class SceneCamera(CameraDriver):
    """Every grab() returns ``Frame(t_s=clock(), seq, outlines_m=(the scene's polygon,))``, seq
    counting 0, 1, 2, ... from the first grab; a spatial scene (boxes) gives no outline, so the
    workpiece stays the scene file's.

    Parameters: ``config`` ``{"scene": name or path}``, ``name``, ``clock`` (default
    ``time.monotonic``).
    Raises: DriverConfigError for an unknown key, a missing scene or one that does not load.
    """

    conformance = "drivers.pa10_sim.conformance:camera_rig"  # its rig for hal.testing

    def __init__(self, config: Mapping[str, Any], name: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(config, name)
        check_keys(self.name, self.config, ALLOWED)
        scene = self.config.get("scene")
        if not isinstance(scene, str):
            what = "scene is missing" if scene is None else f"scene is a {type(scene).__name__}"
            raise DriverConfigError(self.name, f"{what} (allowed: scene: {ALLOWED['scene']})")
        try:
            sc = load_world(scene).scene
        except ConfigError as e:
            raise DriverConfigError(self.name, f"scene: {e}", "give a scene name from config/scenes "
                                    "or a path") from e
        poly = sc.polygon_m if sc.grid_h_m > 0 else None
        self.outlines = None if poly is None else (np.array(poly, float),)
        if self.outlines is not None:
            self.outlines[0].setflags(write=False)
        self._clock = clock
        self._seq = 0
        self.stall_after_s = self._seconds("stall_after_s")
        self.drop_after_s = self._seconds("drop_after_s")
        self.drop_for_s = self._seconds("drop_for_s", 1e9)
        self.shift_after_s = self._seconds("shift_after_s")
        shift = self.config.get("shift_m", [0.0, 0.0])
        if not (isinstance(shift, (list, tuple)) and len(shift) == 2 and all(
                not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in shift)):
            raise DriverConfigError(self.name, f"shift_m: {shift!r} is not valid (allowed: {ALLOWED['shift_m']})")
        self.shifted = None if self.outlines is None else (self.outlines[0] + np.asarray(shift, float),)
        self._t_start: float | None = None
        self._stopped = threading.Event()
        self._told = set()

    def _seconds(self, key: str, default: float | None = None) -> float | None:
        v = self.config.get(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise DriverConfigError(self.name, f"{key}: {v!r} is not valid (allowed: {ALLOWED[key]})")
        return float(v)

    def _start(self) -> None:
        self._t_start = None  # the first grab(): fault injections count from it
        self._stopped.clear()

    def _stop(self) -> None:
        self._stopped.set()

    def _injected(self, what: str, after_s: float | None, now: float) -> bool:
        if after_s is None or now < self._t_start + after_s:
            return False
        if what not in self._told:
            self._told.add(what)
            log.info("fault injection: %s %s at monotonic %.6f s", self.name, what, now)
        return True

    def _grab(self, hint=None) -> Frame | None:
        now = float(self._clock())
        if self._t_start is None:
            self._t_start = now
        if self._injected("hangs in grab()", self.stall_after_s, now):
            while not self._stopped.wait(0.05):
                pass
            return None
        if self._injected("stops delivering", self.drop_after_s, now) and \
                now < self._t_start + self.drop_after_s + self.drop_for_s:
            return None
        outlines = self.shifted if self._injected("moves its outline", self.shift_after_s, now) \
            else self.outlines
        frame = Frame(t_s=now, seq=self._seq, outlines_m=outlines)
        self._seq += 1
        return frame
