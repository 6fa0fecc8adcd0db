"""The perception stage: from camera frames to what the optimizer, the safety layer and the path
clock use, each a new version when what was seen changes.

- A frame with an image (a camera with ``camera.calibration``): the surface is extracted to
  sub-pixel accuracy (:func:`amsipd.perception.extract.extract_surface`), the object map takes
  the frame's outlines and view footprint, and the map's band codes and distance field become
  the workpiece; the hand path r_d(t) follows the extracted surface
  (:class:`amsipd.perception.surface_path.SurfacePath`).
- Without a calibration (the scene camera, a stand-in): a frame's outline is the workpiece; a
  spatial scene's frames carry none and its boxes stay the workpiece.
- No frame, or a bad one: nothing changes; :attr:`good_t_s` tells the caller how old the last
  usable frame is (it holds the map, then slows the arm to a stop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hal import Frame

from ..core.model import HandPath, SceneModel, Workpiece
from ..schema.daemon import CameraSection


@dataclass(frozen=True)
class PerceptionResult:
    """One frame's perception: ``workpiece`` and ``path`` are the newest (each with its version;
    ``path`` None: the scene's path); ``status`` "ok" or why the frame could not be used;
    ``extract_ms``/``map_ms`` the stages' times; ``frame`` and the extracted surface
    (``polylines_m`` work-plane m, ``polylines_px`` image pixels) for the record."""

    seq: int
    t_s: float
    workpiece: Workpiece
    path: HandPath | None
    path_version: int
    status: str
    message: str
    extract_ms: float = 0.0
    map_ms: float = 0.0
    frame: Frame | None = None
    polylines_m: tuple = ()
    polylines_px: tuple = ()


class Perception:
    """Frames to workpieces and paths. ``calibration_dir`` resolves a relative calibration path
    (the daemon configuration's directory)."""

    def __init__(self, scene: SceneModel, cfg: CameraSection, calibration_dir: Path = Path(".")):
        self.scene, self.cfg = scene, cfg
        self.workpiece: Workpiece = scene.workpiece
        self.images = cfg.calibration is not None
        self.calib = self.map = self.surface = None
        self.path: HandPath | None = None
        self.path_version = 0
        self.good_t_s = time.monotonic()  # the last usable frame (monotonic s)
        self.usable_frames = 0  # usable frames so far (0: the arm has not been let go yet)
        self.first_usable_t_s: float | None = None  # monotonic s of the first usable frame
        self.status, self.message = "waiting", "no frame yet"
        if self.images:
            self._set_up_images(calibration_dir)

    def _set_up_images(self, calibration_dir: Path) -> None:
        from ..perception import extract
        from ..perception.calibration import Calibration
        from ..perception.objectmap import MapConfig, ObjectMap
        from ..perception.surface_path import SurfacePath, SurfacePathConfig

        path = Path(self.cfg.calibration)
        self.calib = Calibration.load(path if path.is_absolute() else calibration_dir / path)
        sc, m = self.scene, self.cfg.map
        self.map = ObjectMap(MapConfig(tuple(m.origin_m), tuple(m.size_m), m.cell_m, sc.dh_m,
                                       len(sc.v), m.margin_m,
                                       tuple(tuple(map(tuple, poly)) for poly in m.known_free_m)))
        self.extract_cfg = extract.ExtractConfig(uniform_level=self.cfg.uniform_level)
        self.workpiece = self.map.snapshot().workpiece(np.zeros((1, 2)), version=self.workpiece.version + 1)
        if self.cfg.path_from_camera:
            p = sc.path  # its start, first direction, length and speed; not its interior points
            v = p.vertices_m
            self.surface = SurfacePath(SurfacePathConfig(tuple(v[0]), tuple(v[1] - v[0]),
                                                         p.speed_m_s, p.duration_s * p.speed_m_s))
        extract.warm_up()

    def process(self, frame: Frame | None, s_now_m: float) -> PerceptionResult:
        """One frame (None: none came) with the hand at path arclength ``s_now_m`` (m)."""
        if frame is None:
            return self._result(None, "no_frame", "the camera delivered no frame")
        if not self.images:  # the outline camera: its outline is the workpiece; a spatial
            if frame.outlines_m:  # scene's frames carry none, and the scene's boxes stay
                self._take_outline(np.asarray(frame.outlines_m[0], float))
            self._usable()
            return self._result(frame, "ok", "")
        return self._take_image(frame, s_now_m)

    def _take_outline(self, outline: np.ndarray) -> None:
        if not np.array_equal(outline, self.workpiece.polygon_m):
            sc = self.scene
            self.workpiece = Workpiece.of_polygon(outline, sc.dh_m, len(sc.v), sc.grid_h_m or 0.004,
                                                  self.workpiece.version + 1)

    def _take_image(self, frame: Frame, s_now_m: float) -> PerceptionResult:
        from ..perception.extract import extract_surface

        pose = frame.pose
        ex = extract_surface(frame.image, self.calib, pose, self.extract_cfg)
        if not ex.ok or pose is None:
            why = ex.message if not ex.ok else "the frame has no pose"
            return self._result(frame, ex.status.value if not ex.ok else "no_pose", why, ex.time_ms)
        t0 = time.perf_counter()
        if self.map.update(ex.outlines_m, self.calib.footprint_m(pose)):
            self.workpiece = self.map.snapshot().workpiece(np.zeros((1, 2)), self.workpiece.version + 1)
        map_ms = 1e3 * (time.perf_counter() - t0)
        if self.surface is not None and self.surface.update(ex.polylines_m, ex.closed, s_now_m):
            self.path, self.path_version = self.surface.path, self.surface.version
        self._usable()
        return self._result(frame, "ok", "", ex.time_ms, map_ms, ex.polylines_m, ex.polylines_px)

    def _usable(self) -> None:
        self.good_t_s = time.monotonic()
        if self.usable_frames == 0:
            self.first_usable_t_s = self.good_t_s
        self.usable_frames += 1

    def _result(self, frame, status: str, message: str, extract_ms: float = 0.0,
                map_ms: float = 0.0, polylines=(), polylines_px=()) -> PerceptionResult:
        self.status, self.message = status, message
        return PerceptionResult(-1 if frame is None else frame.seq,
                                time.monotonic() if frame is None else frame.t_s, self.workpiece,
                                self.path, self.path_version, status, message, extract_ms, map_ms,
                                frame, tuple(polylines), tuple(polylines_px))
