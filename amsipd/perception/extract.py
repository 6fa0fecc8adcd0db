"""Surface extraction: the object's outline in one camera image, to sub-pixel accuracy, as
polylines in image pixels and in metres.

:func:`extract_surface` is the one entry point (the daemon's perception stage and
``amsipd surface`` call it). Steps:

1. Check the frame: None, empty, wrong type or size, all black or all white give a status,
   never an exception.
2. Coarse segmentation robust to uneven light: on the image averaged over 8 x 8 cells, a cell
   whose window of 5 x 5 cells holds an edge (a grey range and a ratio large enough) is
   thresholded at its local mid-level (Bernsen's method); a region without edges takes the
   class its edge cells give it (:func:`_threshold_surface`). Then a 3 x 3 opening and closing
   and ``cv2.findContours``. This finds the object to within about a pixel.
3. Sub-pixel refinement: along the normal of the coarse contour at each of its pixels, the grey
   profile is sampled every 0.5 px over +-4.5 px (``cv2.remap``, bilinear). The edge is where the
   profile crosses the mid-level of object and background, nearest to the gradient's maximum
   (linear interpolation between samples); the two levels are read on the profile 3 px either
   side of the edge's last estimate (three passes, the first with the profile's ends), so they
   are symmetric about the edge. The level is measured per point, so uneven light does not
   shift the edge; for a straight edge under any symmetric blur the crossing is the edge itself.
4. Pixels on the image border are not surface: they close the outlines along the image's edge
   (for the object map) and split the surface into open polylines.

Conventions: pixel centres at integer (u, v), u the column; the image's outer edge at -0.5 and
size - 0.5.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit

from ..core import jit  # noqa: F401  (numba's cache keyed by all the kernel sources: before any @njit)

from .calibration import Calibration


class Status(str, enum.Enum):
    """What became of a frame: ``ok`` (the result holds what was seen, possibly nothing), or why
    nothing could be read from it."""

    OK = "ok"
    NO_FRAME = "no_frame"  # None
    EMPTY = "empty"  # no pixels
    WRONG_TYPE = "wrong_type"  # not a uint8 (H, W) / (H, W, 1) / (H, W, 3) array
    WRONG_SIZE = "wrong_size"  # not the calibration's image size
    ALL_BLACK = "all_black"
    ALL_WHITE = "all_white"
    UNIFORM = "uniform"  # no edge in view and nothing to tell object from free space
    UNDECODABLE = "undecodable"  # an image file that is truncated or not an image


@dataclass(frozen=True)
class ExtractConfig:
    """Extraction parameters.

    ``object_dark`` the object is darker than free space (False: brighter); ``min_contrast``
    the smallest grey step that counts as an edge (grey levels) and ``min_ratio`` the smallest
    ratio of the brighter side to the darker (a slope of light is not an edge); ``min_area_px`` regions and
    holes smaller than this (px^2) are dropped; ``cell_px`` and ``window_cells`` the threshold
    surface's cell (px) and the window of its local range (cells); ``uniform_level`` the grey
    level that tells object from free space in a frame with no edge in view (None: such a
    frame is ``uniform``, not classified); ``black_level``/``white_level`` a frame whose 8 x 8
    cell means all lie at or below / at or above this is all black / all white;
    ``profile_half_px``/``profile_step_px`` the normal profile's half length and step (px);
    ``level_offset_px`` where the grey levels of the two sides are read, either side of the
    edge (px);
    ``simplify_px`` Douglas-Peucker tolerance of the output polylines (px; 0: every point).
    """

    object_dark: bool = True
    min_contrast: float = 20.0
    min_ratio: float = 1.25
    min_area_px: float = 25.0
    cell_px: int = 8
    window_cells: int = 5
    uniform_level: float | None = None
    black_level: float = 8.0
    white_level: float = 247.0
    profile_half_px: float = 4.5
    level_offset_px: float = 3.0
    profile_step_px: float = 0.5
    simplify_px: float = 0.0


DEFAULT = ExtractConfig()


@dataclass(frozen=True, eq=False)
class Extraction:
    """What one frame shows.

    ``status``/``message`` (:class:`Status`; the message says what was wrong); ``polylines_px``
    the object's surface, one (k, 2) array of pixels per piece, ``closed`` telling which close
    on themselves (an outline wholly in view) and which end at the image border;
    ``outlines_px`` the regions' closed outlines (object outlines and holes), the image border
    included where the region is cut by it: what the object map fills; ``polylines_m`` and
    ``outlines_m`` the same in work-plane metres (camera-plane metres without a pose);
    ``time_ms`` the extraction's wall time; ``regions`` outlines kept, ``points`` surface points.
    """

    status: Status
    message: str = ""
    polylines_px: tuple[np.ndarray, ...] = ()
    closed: tuple[bool, ...] = ()
    outlines_px: tuple[np.ndarray, ...] = ()
    polylines_m: tuple[np.ndarray, ...] = ()
    outlines_m: tuple[np.ndarray, ...] = ()
    time_ms: float = 0.0
    regions: int = 0
    points: int = 0
    pose: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """Whether the frame was read (its outlines may be used, even when there are none)."""
        return self.status is Status.OK


def check_frame(image, calib: Calibration | None):
    """(grey (H, W) uint8, Status.OK, "") for a usable frame (BGR and BGRA converted), or
    (None, status, message) for a bad one; ``calib`` None skips the size check."""
    if image is None:
        return None, Status.NO_FRAME, "no image in the frame"
    if not isinstance(image, np.ndarray):
        return None, Status.WRONG_TYPE, f"the image is a {type(image).__name__} (allowed: a numpy uint8 array)"
    if image.size == 0:
        return None, Status.EMPTY, f"the image has no pixels (shape {image.shape})"
    if image.dtype != np.uint8:
        return None, Status.WRONG_TYPE, f"the image is {image.dtype} (allowed: uint8)"
    if image.ndim == 3 and image.shape[2] in (1, 3, 4):
        code = {1: None, 3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}[image.shape[2]]
        grey = image[:, :, 0] if code is None else cv2.cvtColor(image, code)
    elif image.ndim == 2:
        grey = image
    else:
        return None, Status.WRONG_TYPE, (f"the image has shape {image.shape} (allowed: (H, W) grey, "
                                         "(H, W, 3) BGR or (H, W, 4) BGRA)")
    h, w = grey.shape
    if calib is not None and (w, h) != tuple(calib.image_size):
        cw, ch = calib.image_size
        return None, Status.WRONG_SIZE, f"the image is {w} x {h} px (allowed: {cw} x {ch}, the calibration's)"
    if h < 8 or w < 8:
        return None, Status.WRONG_SIZE, f"the image is {w} x {h} px (allowed: at least 8 x 8)"
    return np.ascontiguousarray(grey), Status.OK, ""


def _threshold_surface(grey: np.ndarray, small: np.ndarray, mx: np.ndarray, mn: np.ndarray,
                       decided: np.ndarray, object_dark: bool) -> np.ndarray:
    """The full-size uint8 threshold (module docstring, step 2).

    Where a cell sees an edge (``decided``), the local mid-level between the window's maximum
    and minimum. Elsewhere a region without edges takes the class of the edge cells around it,
    not a threshold carried over from them: each connected region of undecided cells is object
    or free by the vote of its nearest decided cells (each of those classed by its own mean
    against its mid-level), and its threshold is set so that every pixel gets that class. A
    slope of light across the image therefore cannot flip a region far from an edge.
    """
    mid = ((mx.astype(np.uint16) + mn) // 2).astype(np.uint8)
    obj_cell = (small < mid) if object_dark else (small > mid)
    undecided = (~decided).astype(np.uint8)
    _, labels = cv2.distanceTransformWithLabels(undecided, cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
    # the class of each decided cell, by its label (labels number the zero pixels in scan order)
    cls_of_label = np.zeros(int(labels.max()) + 1, np.float32)
    cls_of_label[labels[decided]] = obj_cell[decided]
    nearest_obj = cls_of_label[labels]
    n, comp = cv2.connectedComponents(undecided, connectivity=4)
    votes = np.bincount(comp.ravel(), weights=nearest_obj.ravel(), minlength=n)
    sizes = np.bincount(comp.ravel(), minlength=n)
    region_obj = votes > 0.5 * sizes
    forced_obj = region_obj[comp]
    inside, outside = (255, 0) if object_dark else (0, 255)
    surf = np.where(decided, mid, np.where(forced_obj, inside, outside)).astype(np.uint8)
    return cv2.resize(surf, (grey.shape[1], grey.shape[0]), interpolation=cv2.INTER_LINEAR)


def _contours(mask: np.ndarray, min_area: float):
    """Outlines (outer and holes) of the object mask larger than min_area, with holes of a
    dropped region dropped too: list of (L, 2) int arrays."""
    cs, hier = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return []
    hier = hier[0]
    keep = np.array([len(c) >= 4 and abs(cv2.contourArea(c)) >= min_area for c in cs])
    parent = hier[:, 3]
    keep &= np.where(parent >= 0, keep[np.maximum(parent, 0)], True)
    return [c.reshape(-1, 2) for c, k in zip(cs, keep) if k]


@njit(cache=True, nogil=True, error_model="numpy")
def edge_offsets(grey, px, py, nx, ny, K, step, min_contrast, reach, object_dark, out_off, out_good):
    """The sub-pixel edge along each normal (module docstring, step 3), one loop over the points.

    Parameters: ``grey`` (H, W) uint8; ``px``, ``py`` (N,) the contour pixels; ``nx``, ``ny``
    (N,) unit normals (either sense); ``K`` samples ``step`` px apart centred on the pixel;
    ``min_contrast`` grey levels; ``reach`` where the side levels are read (samples from the
    edge); ``object_dark``. Writes ``out_off`` (N,) the edge's offset along (nx, ny) (px) and
    ``out_good`` (N,) whether a clear edge was found.
    """
    h, w = grey.shape
    half = (K - 1) // 2
    W = 6
    prof = np.empty(K)
    for i in range(px.shape[0]):
        for k in range(K):  # bilinear samples, the border replicated
            x = min(max(px[i] + (k - half) * step * nx[i], 0.0), w - 1.0)
            y = min(max(py[i] + (k - half) * step * ny[i], 0.0), h - 1.0)
            x0 = min(int(x), w - 2)
            y0 = min(int(y), h - 2)
            fx = x - x0
            fy = y - y0
            v = ((grey[y0, x0] * (1 - fx) + grey[y0, x0 + 1] * fx) * (1 - fy)
                 + (grey[y0 + 1, x0] * (1 - fx) + grey[y0 + 1, x0 + 1] * fx) * fy)
            prof[k] = v if object_dark else 255.0 - v
        lo = 0.5 * (prof[0] + prof[1])
        hi = 0.5 * (prof[K - 2] + prof[K - 1])
        sign = 1.0
        if hi < lo:  # orient from the object (dark) to free space (bright)
            for j in range(K // 2):
                prof[j], prof[K - 1 - j] = prof[K - 1 - j], prof[j]
            lo, hi = hi, lo
            sign = -1.0
        out_good[i] = False
        if hi - lo < min_contrast:
            continue
        peak, gmax = 1, -1e30
        for j in range(1, K - 1):
            g = prof[j + 1] - prof[j - 1]
            if g > gmax:
                gmax, peak = g, j
        x = float(peak)
        ok = True
        for it in range(3):
            if it:  # the side levels symmetric about the last estimate
                lo = _interp(prof, x - reach)
                hi = _interp(prof, x + reach)
            mid = 0.5 * (lo + hi)
            j0 = min(max(int(x) - (W // 2 - 1), 0), K - W)
            best, xb = 1e30, x
            for j in range(j0, j0 + W - 1):
                if prof[j] < mid <= prof[j + 1]:
                    xj = j + (mid - prof[j]) / (prof[j + 1] - prof[j])
                    if abs(xj - x) < best:
                        best, xb = abs(xj - x), xj
            if best == 1e30:
                ok = False
                break
            x = xb
        if ok:
            out_off[i] = sign * (x - half) * step
            out_good[i] = True


@njit(cache=True, nogil=True, inline="always")
def _interp(prof, x):
    K = prof.shape[0]
    x = min(max(x, 0.0), K - 1.001)
    j = int(x)
    f = x - j
    return prof[j] * (1 - f) + prof[j + 1] * f


def _refine(grey: np.ndarray, contours: list[np.ndarray], config: ExtractConfig):
    """Sub-pixel edge points of the contour pixels (module docstring, step 3).

    Returns (points (N, 2) float px, border (N,) bool, starts (C + 1,) offsets of each contour).
    """
    lengths = np.array([len(c) for c in contours])
    starts = np.concatenate([[0], np.cumsum(lengths)])
    p = np.concatenate(contours).astype(np.float64)
    n_pts = len(p)
    seg = np.repeat(np.arange(len(contours)), lengths)
    local = np.arange(n_pts) - starts[seg]
    L = lengths[seg]
    k = 2
    ahead = starts[seg] + (local + k) % L
    behind = starts[seg] + (local - k) % L
    t = p[ahead] - p[behind]
    norm = np.hypot(t[:, 0], t[:, 1])
    flat = norm < 1e-6
    norm[flat] = 1.0
    nx, ny = t[:, 1] / norm, -t[:, 0] / norm
    nx[flat], ny[flat] = 1.0, 0.0

    step = config.profile_step_px
    K = 2 * int(round(config.profile_half_px / step)) + 1
    off = np.zeros(n_pts)
    good = np.zeros(n_pts, np.bool_)
    px, py = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])
    edge_offsets(grey, px, py, nx, ny, K, step, float(config.min_contrast), config.level_offset_px / step,
                 bool(config.object_dark), off, good)
    good &= ~flat
    off = np.where(good, off, 0.0)

    h, w = grey.shape
    border = (px <= 0) | (py <= 0) | (px >= w - 1) | (py >= h - 1)
    out = np.stack([px + off * nx, py + off * ny], axis=1)
    bx = np.where(px <= 0, -0.5, np.where(px >= w - 1, w - 0.5, px))
    by = np.where(py <= 0, -0.5, np.where(py >= h - 1, h - 0.5, py))
    out[border] = np.stack([bx, by], axis=1)[border]
    return out, border, starts


def _pieces(points: np.ndarray, border: np.ndarray):
    """One outline's surface: [(polyline, closed)], the runs of non-border points."""
    if not border.any():
        return [(points, True)]
    first = int(np.argmax(border))
    pts = np.roll(points, -first, axis=0)
    b = np.roll(border, -first)
    # runs of False in b, which starts with True
    edges = np.diff(b.astype(np.int8))
    begin = np.nonzero(edges == -1)[0] + 1
    end = np.nonzero(edges == 1)[0] + 1
    if len(end) < len(begin):
        end = np.append(end, len(b))
    return [(pts[i:j], False) for i, j in zip(begin, end) if j - i >= 2]


def _simplify(poly: np.ndarray, closed: bool, eps: float) -> np.ndarray:
    if eps <= 0 or len(poly) < 3:
        return poly
    return cv2.approxPolyDP(poly.astype(np.float32).reshape(-1, 1, 2), eps, closed).reshape(-1, 2).astype(float)


def _bad(status: Status, message: str, t0: float) -> Extraction:
    return Extraction(status, message, time_ms=(time.perf_counter() - t0) * 1e3)


def extract_surface(image, calib: Calibration, pose=None, config: ExtractConfig = DEFAULT) -> Extraction:
    """The object's surface in one image.

    Parameters: ``image`` (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA uint8 of the
    calibration's size (anything else gives a bad status); ``calib`` the camera's
    :class:`Calibration` (lens distortion is removed from the points, not the image); ``pose``
    (3, 3) camera plane -> work plane (None: metres in the camera plane); ``config``.
    Returns: an :class:`Extraction` (status ``ok`` with the polylines and outlines, possibly
    none, or the reason the frame could not be read). Never raises for a bad frame.
    """
    t0 = time.perf_counter()
    grey, status, message = check_frame(image, calib)
    if grey is None:
        return _bad(status, message, t0)
    h, w = grey.shape
    cs = config.cell_px
    small = cv2.resize(grey, (max(1, w // cs), max(1, h // cs)), interpolation=cv2.INTER_AREA)
    if small.max() <= config.black_level:
        return _bad(Status.ALL_BLACK, f"the image is all black (cell means <= {config.black_level:g})", t0)
    if small.min() >= config.white_level:
        return _bad(Status.ALL_WHITE, f"the image is all white (cell means >= {config.white_level:g})", t0)
    ker = np.ones((config.window_cells, config.window_cells), np.uint8)
    mx, mn = cv2.dilate(small, ker), cv2.erode(small, ker)
    decided = ((mx.astype(np.int16) - mn) >= config.min_contrast) & (mx >= config.min_ratio * mn.astype(np.float32))
    if not decided.any():
        return _uniform(grey, small, calib, pose, config, t0)
    thr = _threshold_surface(grey, small, mx, mn, decided, config.object_dark)
    mask = cv2.compare(grey, thr, cv2.CMP_LT if config.object_dark else cv2.CMP_GT)
    k3 = np.ones((3, 3), np.uint8)
    mask = cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, k3), cv2.MORPH_CLOSE, k3)
    contours = _contours(mask, config.min_area_px)
    if not contours:
        return _result([], [], [], calib, pose, t0)
    pts, border, starts = _refine(grey, contours, config)
    outlines, polylines, closed = [], [], []
    for i in range(len(contours)):
        a, b = starts[i], starts[i + 1]
        outlines.append(pts[a:b])
        for poly, cl in _pieces(pts[a:b], border[a:b]):
            polylines.append(_simplify(poly, cl, config.simplify_px))
            closed.append(cl)
    return _result(outlines, polylines, closed, calib, pose, t0)


def _uniform(grey, small, calib, pose, config, t0) -> Extraction:
    """A frame with no edge in view: all object or all free by ``uniform_level``, or not
    classified."""
    if config.uniform_level is None:
        return _bad(Status.UNIFORM, "no edge in view and no uniform_level to tell object from free space "
                    "(allowed: set ExtractConfig.uniform_level)", t0)
    level = float(small.mean())
    inside = level < config.uniform_level if config.object_dark else level > config.uniform_level
    outlines = [calib.border_px()] if inside else []
    return _result(outlines, [], [], calib, pose, t0)


def _result(outlines, polylines, closed, calib: Calibration, pose, t0: float) -> Extraction:
    """Convert to metres in one batch and time the whole."""
    allp = outlines + polylines
    if allp:
        cat = np.concatenate(allp)
        metres = calib.pixels_to_work(cat, pose)
        cuts = np.cumsum([len(x) for x in allp])[:-1]
        parts = np.split(metres, cuts)
    else:
        parts = []
    no = len(outlines)
    return Extraction(Status.OK, "", tuple(polylines), tuple(closed), tuple(outlines),
                      tuple(parts[no:]), tuple(parts[:no]), (time.perf_counter() - t0) * 1e3,
                      len(outlines), int(sum(len(p) for p in polylines)),
                      None if pose is None else np.asarray(pose, float))


def warm_up() -> float:
    """Load (or compile) the compiled kernel before the first frame, so that no frame pays for
    it (the first numba call in a process costs about 0.4 s even from the cache). Returns the
    seconds it took."""
    t0 = time.perf_counter()
    grey = np.full((32, 32), 200, np.uint8)
    grey[8:24, 8:24] = 60
    calib = Calibration(np.eye(3), (32, 32))
    extract_surface(grey, calib)
    return time.perf_counter() - t0


# --------------------------------------------------------------------------- files


def load_image(path) -> tuple[np.ndarray | None, Status, str]:
    """Read an image file as grey uint8: (image, Status.OK, "") or (None, status, message) for a
    file that is missing, truncated or not an image (PNG without its IEND chunk, JPEG without
    its end marker, or one ``cv2.imdecode`` cannot read)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        return None, Status.UNDECODABLE, f"{path}: cannot read: {e.strerror}"
    if not data:
        return None, Status.EMPTY, f"{path}: the file is empty"
    if data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-16:]:
        return None, Status.UNDECODABLE, f"{path}: truncated PNG (no IEND chunk)"
    if data[:2] == b"\xff\xd8" and not data.rstrip(b"\x00").endswith(b"\xff\xd9"):
        return None, Status.UNDECODABLE, f"{path}: truncated JPEG (no end-of-image marker)"
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        return None, Status.UNDECODABLE, f"{path}: not an image OpenCV can decode"
    return img, Status.OK, ""
