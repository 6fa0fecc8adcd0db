"""A simulated camera on the hand: grey images of the scene's workpiece and obstacles seen from
where the daemon says the camera is (the frame's :class:`hal.ViewHint`), through a pinhole
model, with noise, blur, uneven light, a slight perspective, dropped and bad frames on request.

What it renders comes from the scene file (the workpiece polygon and its timed obstacles), never
from the perception code's results; it uses amsipd's renderer and camera model only to draw.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from amsipd.core.world import load_world
from amsipd.errors import ConfigError
from amsipd.perception.render import RenderOptions, pinhole_calibration, render_view
from hal import CameraDriver, DriverConfigError, Frame, ViewHint, check_keys

log = logging.getLogger("amsipd.drivers.pa10_sim")

BAD_KINDS = ("black", "white", "empty", "tiny", "wrong_size", "wrong_type", "noise")
ALLOWED = {
    "scene": "a scene name or path (e.g. paper-planar4); the daemon gives its own",
    "view_w_m": "a number > 0 (m): the width of the work plane the image spans; default 1.6",
    "image_size": "[width, height] px, each 16..4096; default [640, 480]",
    "height_m": "a number > 0 (m): the camera's distance to the plane; default 1.0",
    "tilt_deg": "[about x, about y] deg, each -30..30: a slight perspective; default [0, 0]",
    "distortion": "[k1, k2, p1, p2] or [k1, k2, p1, p2, k3], or null; default null",
    "noise_sigma": "a number >= 0 (grey levels); default 0",
    "blur_sigma_px": "a number >= 0 (px); default 0",
    "light_gradient": "a number 0..1: the light's gain changes by this across the image; default 0",
    "vignette": "a number 0..1; default 0",
    "seed": "an integer >= 0; default 0",
    "object_level": "a grey level 0..255 of the objects; default 60",
    "background": "a grey level 0..255 of free space; default 200",
    "drop_fraction": "a number 0..1: frames dropped at random; default 0",
    "bad_frames": f"a list of {{kind: {' | '.join(BAD_KINDS)}, from_s: s after the first grab, for_s: s}}",
    "stall_after_s": "a number >= 0 (s) after the first grab, or null: grab() then blocks until stop()",
    "drop_after_s": "a number >= 0 (s) after the first grab, or null: no frame then for drop_for_s",
    "drop_for_s": "a number > 0 (s); default 1e9 (for good)",
}


class SimCamera(CameraDriver):
    """``grab(hint)`` renders the view from ``hint.pose`` at path time ``hint.t_path_s`` (the
    obstacles there then); without a hint, from the last pose given (the identity at first).
    ``calibration`` is the exact camera model (what ``amsipd calibrate`` should find).

    Parameters: ``config`` (keys in :data:`ALLOWED`), ``name``, ``clock``.
    Raises: DriverConfigError naming the key and the allowed values.
    """

    conformance = "drivers.pa10_sim.conformance:camera_rig"  # its rig for hal.testing

    def __init__(self, config: Mapping[str, Any], name: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(config, name)
        check_keys(self.name, self.config, ALLOWED)
        scene = self.config.get("scene")
        if not isinstance(scene, str):
            raise self._bad("scene", scene)
        try:
            self.scene = load_world(scene).scene
        except ConfigError as e:
            raise DriverConfigError(self.name, f"scene: {e}", "give a scene name or path") from e
        if self.scene.grid_h_m <= 0:
            raise DriverConfigError(self.name, f"scene {scene}: the simulated camera needs a planar "
                                    "scene (a polygon workpiece)")
        size = self._pair("image_size", [640, 480], 16, 4096, int)
        tilt = self._pair("tilt_deg", [0.0, 0.0], -30, 30, float)
        dist = self.config.get("distortion")
        if dist is not None and (not isinstance(dist, (list, tuple)) or len(dist) not in (4, 5)
                                 or not all(_finite(v) for v in dist)):
            raise self._bad("distortion", dist)
        try:
            self.calibration = pinhole_calibration(self._num("view_w_m", 1.6, gt=0), tuple(size),
                                                   tuple(tilt), self._num("height_m", 1.0, gt=0),
                                                   dist)
        except ConfigError as e:
            raise DriverConfigError(self.name, f"optics: {e}") from e
        self.options = RenderOptions(
            background=self._num("background", 200.0, ge=0, le=255),
            object_level=self._num("object_level", 60.0, ge=0, le=255),
            noise_sigma=self._num("noise_sigma", 0.0, ge=0), blur_sigma_px=self._num("blur_sigma_px", 0.0, ge=0),
            light_gradient=self._num("light_gradient", 0.0, ge=0, le=1),
            vignette=self._num("vignette", 0.0, ge=0, le=1), seed=None)
        self._seed = int(self._num("seed", 0, ge=0))
        self.drop_fraction = self._num("drop_fraction", 0.0, ge=0, le=1)
        self.bad_frames = self._bad_frames(self.config.get("bad_frames", []))
        self.stall_after_s = self._num("stall_after_s", None, ge=0)
        self.drop_after_s = self._num("drop_after_s", None, ge=0)
        self.drop_for_s = self._num("drop_for_s", 1e9, gt=0)
        self._rng = np.random.default_rng(self._seed)
        self._clock = clock
        self._seq = 0
        self._pose = np.eye(3)
        # monotonic s of the first grab() after start(): fault injections count from it (not from
        # start(), which comes before the daemon's start-up, whose length varies)
        self.t_start_s: float | None = None
        self._stopped = False
        self._told: set[str] = set()

    # ------------------------------------------------------------------ hooks

    def _start(self) -> None:
        self.t_start_s = None
        self._stopped = False

    def _stop(self) -> None:
        self._stopped = True

    def _grab(self, hint: ViewHint | None) -> Frame | None:
        now = float(self._clock())
        if self.t_start_s is None:
            self.t_start_s = now
        if self._injected("hangs in grab()", self.stall_after_s, now):
            while not self._stopped:
                time.sleep(0.05)
            return None
        if self._injected("stops delivering", self.drop_after_s, now) and \
                now < self.t_start_s + self.drop_after_s + self.drop_for_s:
            return None
        if self.drop_fraction and self._rng.random() < self.drop_fraction:
            return None
        if hint is not None:
            self._pose = np.asarray(hint.pose, float)
        t_path = 0.0 if hint is None else float(hint.t_path_s)
        image = self._bad_image(now - self.t_start_s)
        if image is None:
            polygons = [self.scene.polygon_m, *self.scene.obstacles_at(t_path)]
            opts = dataclasses.replace(self.options, seed=self._seed + self._seq)
            image = render_view(self.calibration, self._pose, polygons, options=opts)
        frame = Frame(t_s=now, seq=self._seq, image=image, pose=self._pose.copy())
        self._seq += 1
        return frame

    # ------------------------------------------------------------------ faults on request

    def _injected(self, what: str, after_s: float | None, now: float) -> bool:
        if after_s is None or now < self.t_start_s + after_s:
            return False
        if what not in self._told:
            self._told.add(what)
            log.info("fault injection: %s %s at monotonic %.6f s", self.name, what, now)
        return True

    def _bad_image(self, since_start_s: float):
        """The bad frame asked for this long after the first grab (s; wall time, not path time: the path
        clock waits while the frames are bad), or None for a good one."""
        for kind, t0, dt in self.bad_frames:
            if t0 <= since_start_s < t0 + dt:
                w, h = self.calibration.image_size
                return {"black": lambda: np.zeros((h, w), np.uint8),
                        "white": lambda: np.full((h, w), 255, np.uint8),
                        "empty": lambda: np.zeros((0, 0), np.uint8),
                        "tiny": lambda: np.full((1, 1), 128, np.uint8),
                        "wrong_size": lambda: np.full((h // 2, w // 2), 128, np.uint8),
                        "wrong_type": lambda: np.full((h, w), 0.5, np.float32),
                        "noise": lambda: self._rng.integers(0, 256, (h, w), dtype=np.uint8)}[kind]()
        return None

    # ------------------------------------------------------------------ config

    def _bad(self, key: str, value) -> DriverConfigError:
        return DriverConfigError(self.name, f"{key}: {value!r} is not valid (allowed: {ALLOWED[key]})")

    def _num(self, key: str, default, gt=None, ge=None, le=None):
        v = self.config.get(key, default)
        if v is None and default is None:
            return None
        if not _finite(v) or (gt is not None and not v > gt) or (ge is not None and not v >= ge) \
                or (le is not None and not v <= le):
            raise self._bad(key, v)
        return float(v)

    def _pair(self, key: str, default, lo, hi, kind):
        v = self.config.get(key, default)
        if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(_finite(x) for x in v) \
                or not all(lo <= x <= hi for x in v) or (kind is int and not all(float(x).is_integer() for x in v)):
            raise self._bad(key, v)
        return [kind(x) for x in v]

    def _bad_frames(self, value) -> list[tuple[str, float, float]]:
        if not isinstance(value, (list, tuple)):
            raise self._bad("bad_frames", value)
        out = []
        for item in value:
            ok = (isinstance(item, Mapping) and set(item) <= {"kind", "from_s", "for_s"}
                  and item.get("kind") in BAD_KINDS and _finite(item.get("from_s", 0.0))
                  and _finite(item.get("for_s", 1.0)) and item.get("for_s", 1.0) > 0)
            if not ok:
                raise self._bad("bad_frames", item)
            out.append((item["kind"], float(item.get("from_s", 0.0)), float(item.get("for_s", 1.0))))
        return out


def _finite(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
