"""Camera calibration: image pixels -> camera-plane metres, and back.

A :class:`Calibration` holds a homography from image pixels (u, v, 1) (u the column, v the row,
pixel centres at integers, OpenCV's convention) to camera-plane metres (x, y, 1). The camera
moves with the hand, so the camera plane is the work plane seen from the camera's own pose; a
frame's pose, a 3 x 3 homogeneous transform of the work plane, takes camera-plane metres to
work-plane metres: ``work = pose @ homography @ (u, v, 1)``.

Optional ``intrinsics`` (3 x 3) and ``distortion`` (k1 k2 p1 p2 [k3], OpenCV's model) describe
the lens: the homography then applies to undistorted pixels (``cv2.undistortPoints`` with
``P = intrinsics``); images are undistorted for display with ``cv2.undistort``.

Files are YAML::

    homography: [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]
    image_size: [640, 480]          # width, height (px)
    intrinsics: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # optional
    distortion: [k1, k2, p1, p2, k3]                     # optional, needs intrinsics

:func:`calibrate_chessboard` computes one from a picture of a chessboard lying on the work plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from ..errors import ConfigError
from ..schema.loading import read_yaml

FIELDS = {
    "homography": "a 3 x 3 list of finite numbers, invertible",
    "image_size": "[width, height], two integers >= 8 (px)",
    "intrinsics": "a 3 x 3 list [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0",
    "distortion": "4 or 5 finite numbers k1 k2 p1 p2 [k3], with intrinsics",
}


def apply_homography(H: np.ndarray, pts) -> np.ndarray:
    """Points (..., 2) through the 3 x 3 homography H: (..., 2) (the same units H maps to)."""
    p = np.asarray(pts, float)
    w = p[..., 0:1] * H[2, 0] + p[..., 1:2] * H[2, 1] + H[2, 2]
    x = p[..., 0:1] * H[0, 0] + p[..., 1:2] * H[0, 1] + H[0, 2]
    y = p[..., 0:1] * H[1, 0] + p[..., 1:2] * H[1, 1] + H[1, 2]
    return np.concatenate([x / w, y / w], axis=-1)


def pose_matrix(x_m: float, y_m: float, theta_rad: float = 0.0) -> np.ndarray:
    """The 3 x 3 homogeneous transform of the work plane of a camera at (x, y) m turned by
    theta rad: camera-plane metres -> work-plane metres."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s, x_m], [s, c, y_m], [0.0, 0.0, 1.0]])


def _normalised(H: np.ndarray) -> np.ndarray:
    H = np.array(H, float)
    return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H


@dataclass(frozen=True, eq=False)
class Calibration:
    """One camera's calibration (module docstring for the conventions).

    ``homography`` (3, 3) undistorted pixel -> camera-plane metres; ``image_size`` (width,
    height) px of the images it applies to; ``intrinsics`` (3, 3) or None; ``distortion`` (4,)
    or (5,) or None (needs intrinsics).
    Raises: ConfigError (source ``<calibration>``) for values a file could not hold either.
    """

    homography: np.ndarray
    image_size: tuple[int, int] = (640, 480)
    intrinsics: np.ndarray | None = None
    distortion: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "homography", _normalised(self.homography))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        for name in ("intrinsics", "distortion"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, np.array(v, float))
        problems = _check(self.to_dict())
        if problems:
            raise ConfigError([f"<calibration>: {p}" for p in problems])
        for name in ("homography", "intrinsics", "distortion"):
            v = getattr(self, name)
            if v is not None:
                v.setflags(write=False)

    # ---------------------------------------------------------------- geometry

    @property
    def has_lens(self) -> bool:
        """Whether pixels are undistorted before the homography (intrinsics and a non-zero
        distortion)."""
        return self.intrinsics is not None and self.distortion is not None and bool(np.any(self.distortion))

    @property
    def inverse(self) -> np.ndarray:
        """(3, 3) camera-plane metres -> undistorted pixels."""
        return _normalised(np.linalg.inv(self.homography))

    def undistort_pixels(self, uv) -> np.ndarray:
        """Image pixels (..., 2) -> undistorted pixels (..., 2) (identity without a lens model)."""
        p = np.asarray(uv, float)
        if not self.has_lens or p.size == 0:
            return p
        flat = np.ascontiguousarray(p.reshape(-1, 1, 2))
        out = cv2.undistortPoints(flat, self.intrinsics, self.distortion, P=self.intrinsics)
        return out.reshape(p.shape).astype(float)

    def distort_pixels(self, uv) -> np.ndarray:
        """Undistorted pixels (..., 2) -> image pixels (..., 2): OpenCV's forward lens model
        (radial k1 k2 k3, tangential p1 p2)."""
        p = np.asarray(uv, float)
        if not self.has_lens:
            return p
        K = self.intrinsics
        k = np.zeros(5)
        k[: self.distortion.shape[0]] = self.distortion
        k1, k2, p1, p2, k3 = k
        x = (p[..., 0] - K[0, 2]) / K[0, 0]
        y = (p[..., 1] - K[1, 2]) / K[1, 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd * K[0, 0] + K[0, 2], yd * K[1, 1] + K[1, 2]], axis=-1)

    def pixels_to_plane(self, uv) -> np.ndarray:
        """Image pixels (..., 2) -> camera-plane metres (..., 2)."""
        return apply_homography(self.homography, self.undistort_pixels(uv))

    def plane_to_pixels(self, xy_m) -> np.ndarray:
        """Camera-plane metres (..., 2) -> image pixels (..., 2)."""
        return self.distort_pixels(apply_homography(self.inverse, xy_m))

    def pixels_to_work(self, uv, pose=None) -> np.ndarray:
        """Image pixels (..., 2) -> work-plane metres (..., 2) through ``pose`` (3, 3), the
        camera's pose (None: the identity, camera plane = work plane)."""
        H = self.homography if pose is None else np.asarray(pose, float) @ self.homography
        return apply_homography(H, self.undistort_pixels(uv))

    def work_to_pixels(self, xy_m, pose=None) -> np.ndarray:
        """Work-plane metres (..., 2) -> image pixels (..., 2) (pose as :meth:`pixels_to_work`)."""
        H = self.homography if pose is None else np.asarray(pose, float) @ self.homography
        return self.distort_pixels(apply_homography(np.linalg.inv(H), xy_m))

    def border_px(self, per_side: int = 1) -> np.ndarray:
        """The image's outer edge (the pixels' outer sides, -0.5 .. size - 0.5) as a closed
        polygon of 4 * per_side points (px), clockwise on the screen from the top-left corner."""
        w, h = self.image_size
        t = np.arange(per_side) / per_side
        x0, y0, x1, y1 = -0.5, -0.5, w - 0.5, h - 0.5
        sides = [
            np.stack([x0 + t * (x1 - x0), np.full_like(t, y0)], 1),
            np.stack([np.full_like(t, x1), y0 + t * (y1 - y0)], 1),
            np.stack([x1 - t * (x1 - x0), np.full_like(t, y1)], 1),
            np.stack([np.full_like(t, x0), y1 - t * (y1 - y0)], 1),
        ]
        return np.concatenate(sides)

    def footprint_m(self, pose=None, per_side: int | None = None) -> np.ndarray:
        """The work-plane polygon (k, 2) m the image covers, seen from ``pose``. Its sides are
        straight without a lens model (4 corners); with one they are sampled (per_side points,
        default 8)."""
        n = per_side or (8 if self.has_lens else 1)
        return self.pixels_to_work(self.border_px(n), pose)

    def metres_per_pixel(self) -> float:
        """The scale (m/px) at the image centre: sqrt |det| of the homography's Jacobian there."""
        w, h = self.image_size
        c = np.array([(w - 1) / 2, (h - 1) / 2])
        e = 0.5
        p = self.pixels_to_plane(np.array([c, c + [e, 0], c + [0, e]]))
        J = np.stack([p[1] - p[0], p[2] - p[0]], axis=1) / e
        return float(math.sqrt(abs(np.linalg.det(J))))

    def undistort_image(self, image: np.ndarray) -> np.ndarray:
        """The image with the lens distortion removed (``cv2.undistort``; a copy without a lens
        model), for display: extraction undistorts its points instead."""
        if not self.has_lens:
            return image.copy()
        return cv2.undistort(image, self.intrinsics, self.distortion)

    # ---------------------------------------------------------------- files

    def to_dict(self) -> dict:
        """The YAML mapping (plain lists and ints)."""
        d = {"homography": np.asarray(self.homography).tolist(), "image_size": list(self.image_size)}
        if self.intrinsics is not None:
            d["intrinsics"] = np.asarray(self.intrinsics).tolist()
        if self.distortion is not None:
            d["distortion"] = np.asarray(self.distortion).tolist()
        return d

    def save(self, path) -> Path:
        """Write the YAML file (parent folders created). Returns the path.
        Raises: ConfigError when the file cannot be written."""
        p = Path(path)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False), encoding="utf-8")
        except OSError as e:
            raise ConfigError([f"{p}: <file>: cannot write: {e.strerror} (allowed: a writable path)"])
        return p

    @classmethod
    def from_dict(cls, data, source: str = "<calibration>") -> "Calibration":
        """Validate a mapping as read from YAML.
        Raises: ConfigError, one line per problem ``SOURCE: field: what is wrong (allowed: ...)``."""
        if not isinstance(data, dict):
            raise ConfigError([f"{source}: <document>: top level is {type(data).__name__} "
                               "(allowed: a mapping of fields)"])
        problems = _check(data)
        if problems:
            raise ConfigError([f"{source}: {p}" for p in problems])
        return cls(np.array(data["homography"], float), tuple(data.get("image_size", (640, 480))),
                   None if data.get("intrinsics") is None else np.array(data["intrinsics"], float),
                   None if data.get("distortion") is None else np.array(data["distortion"], float))

    @classmethod
    def load(cls, path) -> "Calibration":
        """Read and validate a calibration YAML file.
        Raises: ConfigError naming the file, the field and the allowed values."""
        return cls.from_dict(read_yaml(Path(path)), str(path))


def _matrix(v, rows: int, cols: int):
    """v as a finite float array (rows, cols), or a string saying what is wrong."""
    if not isinstance(v, (list, tuple, np.ndarray)):
        return f"is a {type(v).__name__}"
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        return "has entries that are not numbers"
    if a.shape != ((rows, cols) if cols else (rows,)):
        return f"has shape {' x '.join(map(str, a.shape)) or 'scalar'}"
    if not np.all(np.isfinite(a)):
        return "has entries that are not finite"
    return a


def _check(data: dict) -> list[str]:
    """Problems of a calibration mapping, ``field: what is wrong (allowed: ...)``."""
    out = [f"{k}: unknown field (allowed: {', '.join(FIELDS)})" for k in data if k not in FIELDS]
    if "homography" not in data:
        out.append(f"homography: missing (allowed: {FIELDS['homography']})")
    else:
        H = _matrix(data["homography"], 3, 3)
        if isinstance(H, str):
            out.append(f"homography: {H} (allowed: {FIELDS['homography']})")
        elif abs(np.linalg.det(H)) < 1e-15 * max(1.0, float(np.abs(H).max()) ** 3):
            out.append(f"homography: is singular (allowed: {FIELDS['homography']})")
    size = data.get("image_size", (640, 480))
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 8 for s in size)):
        out.append(f"image_size: {size!r} (allowed: {FIELDS['image_size']})")
    K = data.get("intrinsics")
    if K is not None:
        Km = _matrix(K, 3, 3)
        if isinstance(Km, str):
            out.append(f"intrinsics: {Km} (allowed: {FIELDS['intrinsics']})")
        elif not (Km[0, 0] > 0 and Km[1, 1] > 0 and np.allclose(Km[2], [0, 0, 1])):
            out.append(f"intrinsics: fx, fy must be > 0 and the last row 0 0 1 (allowed: {FIELDS['intrinsics']})")
    dist = data.get("distortion")
    if dist is not None:
        D = (_matrix(dist, len(dist), 0) if isinstance(dist, (list, tuple, np.ndarray)) and np.ndim(dist) == 1
             else f"is a {type(dist).__name__}" if not isinstance(dist, (list, tuple, np.ndarray))
             else "is not a flat list")
        if isinstance(D, str):
            out.append(f"distortion: {D} (allowed: {FIELDS['distortion']})")
        elif D.shape[0] not in (4, 5):
            out.append(f"distortion: has {D.shape[0]} numbers (allowed: {FIELDS['distortion']})")
        elif K is None:
            out.append(f"distortion: given without intrinsics (allowed: {FIELDS['distortion']})")
    return out


# --------------------------------------------------------------------------- chessboard


def _grey(image) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size == 0:
        raise ConfigError(["<image>: pixels: not a non-empty uint8 image (allowed: (H, W) grey or "
                           "(H, W, 3) BGR uint8)"])
    if image.ndim == 3:
        if image.shape[2] == 1:
            return image[:, :, 0]
        if image.shape[2] != 3:
            raise ConfigError([f"<image>: pixels: {image.shape[2]} channels (allowed: 1 or 3)"])
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def _axes_to_image(H: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The signed permutation D (2, 2) of the board's axes that turns them nearest to the
    image's (x along +u, y along -v, "up" on the screen) at the image centre."""
    e = 1.0
    p = apply_homography(H, np.array([centre, centre + [e, 0], centre + [0, e]]))
    J = np.stack([p[1] - p[0], p[2] - p[0]], axis=1)  # columns d(xy)/du, d(xy)/dv
    best, best_score = None, -np.inf
    for perm in ((0, 1), (1, 0)):
        for sx in (1.0, -1.0):
            for sy in (1.0, -1.0):
                D = np.zeros((2, 2))
                D[0, perm[0]], D[1, perm[1]] = sx, sy
                DJ = D @ J
                score = DJ[0, 0] - DJ[1, 1]
                if score > best_score:
                    best, best_score = D, score
    return best


def calibrate_chessboard(image, cols: int, rows: int, square_m: float, *, origin: str = "image_centre",
                         intrinsics=None, distortion=None, source: str = "<image>") -> Calibration:
    """A calibration from a picture of a chessboard lying on the work plane.

    Parameters: ``image`` (H, W) grey or (H, W, 3) BGR uint8; ``cols`` x ``rows`` the board's
    inner corners (e.g. 9 x 6 for a board of 10 x 7 squares); ``square_m`` the side of a square
    (m); ``origin`` "image_centre" (the camera-plane origin is the point under the image centre)
    or "board" (the board's inner corner at the lowest x and y); ``intrinsics``/``distortion``
    an optional lens model (the corners are undistorted first, and the model is kept);
    ``source`` the name used in messages.
    The camera-plane axes are the board's, turned by a multiple of 90 deg (and mirrored if need
    be) so that x points right and y up on the screen, as nearly as the board allows.

    Corners: ``cv2.findChessboardCorners``, refined with ``cv2.cornerSubPix``; the homography
    from all of them by least squares (``cv2.findHomography``).
    Returns: a :class:`Calibration` for images of this size.
    Raises: ConfigError when the image is not an image, the pattern is invalid or no board of
    that size is found.
    """
    grey = _grey(image)
    if not (isinstance(cols, int) and isinstance(rows, int) and cols >= 2 and rows >= 2 and cols != rows):
        raise ConfigError([f"{source}: pattern: {cols} x {rows} inner corners (allowed: two different "
                           "integers >= 2, so that the board's orientation is known)"])
    if not (square_m > 0 and math.isfinite(square_m)):
        raise ConfigError([f"{source}: pattern: square {square_m} m (allowed: a side > 0 in metres)"])
    if origin not in ("image_centre", "board"):
        raise ConfigError([f"{source}: origin: {origin!r} (allowed: image_centre, board)"])
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, (cols, rows), flags=flags)
    if not found:
        raise ConfigError([f"{source}: pattern: no chessboard of {cols} x {rows} inner corners found "
                           f"(allowed: a picture showing the whole board with a white margin; check "
                           f"COLSxROWS counts inner corners)"])
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria).reshape(-1, 2).astype(float)
    lens = Calibration(np.eye(3), (grey.shape[1], grey.shape[0]), intrinsics, distortion)
    corners = lens.undistort_pixels(corners)
    j, i = np.divmod(np.arange(cols * rows), cols)
    board = np.stack([i * square_m, j * square_m], axis=1).astype(float)
    H, _ = cv2.findHomography(corners, board, 0)
    if H is None:
        raise ConfigError([f"{source}: pattern: the corners give no homography (allowed: a board "
                           "seen flat enough, not edge-on)"])
    w, h = grey.shape[1], grey.shape[0]
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    D = _axes_to_image(H, centre)
    if origin == "image_centre":
        shift = -D @ apply_homography(H, centre)
    else:
        shift = -(board @ D.T).min(axis=0)
    A = np.eye(3)
    A[:2, :2], A[:2, 2] = D, shift
    return Calibration(A @ H, (w, h), intrinsics, distortion)
