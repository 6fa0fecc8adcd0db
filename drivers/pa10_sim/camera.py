"""A stand-in camera that "sees" the scene file's workpiece outline directly: the perception
stand-in for runs without images."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from amsipd.core.world import load_world
from amsipd.errors import ConfigError
from hal import CameraDriver, DriverConfigError, Frame

ALLOWED = {"scene": "a scene name or path (e.g. paper-planar4)"}


class SceneCamera(CameraDriver):
    """Every grab() returns ``Frame(t_s=clock(), seq, outlines_m=(the scene's polygon,))``, seq
    counting 0, 1, 2, ... from the first grab; a spatial scene (boxes) gives no outline, so the
    workpiece stays the scene file's.

    Parameters: ``config`` ``{"scene": name or path}``, ``name``, ``clock`` (default
    ``time.monotonic``).
    Raises: DriverConfigError for an unknown key, a missing scene or one that does not load.
    """

    def __init__(self, config: Mapping[str, Any], name: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(config, name)
        unknown = sorted(set(self.config) - set(ALLOWED))
        scene = self.config.get("scene")
        if unknown or not isinstance(scene, str):
            what = (f"unknown config key(s) {', '.join(unknown)}" if unknown else
                    "scene is missing" if scene is None else f"scene is a {type(scene).__name__}")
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

    def _grab(self) -> Frame:
        frame = Frame(t_s=float(self._clock()), seq=self._seq, outlines_m=self.outlines)
        self._seq += 1
        return frame
