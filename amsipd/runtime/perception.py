"""The frame loop's perception stage: from a camera frame to the :class:`Workpiece` the optimizer
and the index use, with a version that increases whenever what was seen changes.

A frame that carries outlines (a stand-in camera that sees them directly) gives the workpiece
at once; a frame without any leaves the workpiece as it is (for a spatial scene, the boxes of
the scene file stay the prior knowledge).
"""

from __future__ import annotations

import numpy as np

from hal import Frame

from ..core.model import SceneModel, Workpiece


class Perception:
    """Keeps the newest workpiece (``workpiece``) and builds a new version from each frame that
    shows something different."""

    def __init__(self, scene: SceneModel):
        self.scene = scene
        self.workpiece: Workpiece = scene.workpiece
        self.frames = 0

    def update(self, frame: Frame | None) -> Workpiece:
        """The workpiece after ``frame`` (None: no new frame, nothing changes)."""
        if frame is None:
            return self.workpiece
        self.frames += 1
        if frame.outlines_m:
            outline = np.asarray(frame.outlines_m[0], float)
            if not np.array_equal(outline, self.workpiece.polygon_m):
                sc = self.scene
                self.workpiece = Workpiece.of_polygon(outline, sc.dh_m, len(sc.v),
                                                      sc.grid_h_m or 0.004,
                                                      self.workpiece.version + 1)
        return self.workpiece
