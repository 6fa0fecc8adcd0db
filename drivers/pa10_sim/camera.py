"""A stand-in camera that "sees" the configured scene: the perception stand-in until the camera
pipeline exists."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from amsipd.errors import ConfigError
from amsipd.model import SceneModel, load_world
from hal.arm import DriverConfigError
from hal.camera import CameraDriver, Frame

ALLOWED = {"scene": "a SceneModel or a scene name or path (e.g. paper-planar4)"}


class SceneCamera(CameraDriver):
    """Perception stand-in: every grab() returns ``Frame(t_s=clock(), seq, image=None,
    scene=<the configured SceneModel>)``, seq counting 0, 1, 2, ... from the first grab.

    It exists until the camera pipeline does: the workpiece is taken as known and static.
    Parameters: ``config`` ``{"scene": SceneModel | name}``, ``name``, ``clock`` (default
    ``time.monotonic``).
    Raises: DriverConfigError for an unknown key, a missing scene or one that does not load.
    """

    def __init__(self, config: Mapping[str, Any], name: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(config, name)
        unknown = sorted(set(self.config) - set(ALLOWED))
        if unknown or "scene" not in self.config:
            what = f"unknown config key(s) {', '.join(unknown)}" if unknown else "scene is missing"
            raise DriverConfigError(self.name, f"{what} (allowed: scene: {ALLOWED['scene']})")
        scene = self.config["scene"]
        if isinstance(scene, str):
            try:
                scene = load_world(scene).scene
            except ConfigError as e:
                raise DriverConfigError(self.name, f"scene: {e}", "give a scene name from config/scenes "
                                        "or a path") from e
        if not isinstance(scene, SceneModel):
            raise DriverConfigError(self.name, f"scene: a {type(scene).__name__} (allowed: "
                                    f"{ALLOWED['scene']})")
        self.scene = scene
        self._clock = clock
        self._seq = 0

    def _grab(self) -> Frame:
        frame = Frame(t_s=float(self._clock()), seq=self._seq, image=None, scene=self.scene)
        self._seq += 1
        return frame
