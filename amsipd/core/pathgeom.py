"""Geometry of a hand path's polyline: its corners, found robustly. Used by the path
clock (the hand slows into corners) and by the camera's hand path (rounded corners sharpened).
"""

from __future__ import annotations

import numpy as np

CORNER_TURN_DEG = 12.0  # a turn sharper than this is a corner ...
CORNER_WINDOW_M = 0.015  # ... measured between the chords 15 mm before and after a vertex


def polyline_at(vertices_m: np.ndarray, cum_s_m: np.ndarray, s_m) -> np.ndarray:
    """Points (..., m) at arclengths ``s_m`` (...) m, clamped to the polyline's ends."""
    s = np.asarray(s_m, float)
    return np.stack([np.interp(s, cum_s_m, vertices_m[:, i]) for i in range(vertices_m.shape[1])], axis=-1)


def corner_indices(vertices_m: np.ndarray, cum_s_m: np.ndarray, window_m: float = CORNER_WINDOW_M,
                   min_turn_deg: float = CORNER_TURN_DEG) -> np.ndarray:
    """Indices of the interior vertices that are corners, by increasing arclength.

    A corner is a vertex where the chord from ``window_m`` before it and the chord to
    ``window_m`` after it turn by more than ``min_turn_deg``, the sharpest one within a window
    (non-maximum suppression). Measured over chords, not single segments, so that the wiggles
    of a surface extracted from camera images (a fraction of a pixel over a few millimetres) are
    not corners, while a polygon's vertices are found where they are. A turn that goes on over
    twice the window is a round surface, not a corner. Vertices nearer than ``window_m`` to
    either end are not judged (their chords would be short)."""
    v, cum = vertices_m, cum_s_m
    if len(v) < 3:
        return np.zeros(0, np.int64)
    s = cum[1:-1]
    turn = _chord_turn_deg(v, cum, window_m)
    # a corner turns within the window: over twice the window a round surface turns twice as
    # much, a corner (sharp, or rounded by the blur well inside the window) hardly more
    concentrated = _chord_turn_deg(v, cum, 2.0 * window_m) < 1.4 * turn
    turn = np.where(concentrated, turn, 0.0)
    # a vertex closer than the window to an end has a short chord, as noisy as the surface
    turn[(s - cum[0] < window_m) | (cum[-1] - s < window_m)] = 0.0
    picked: list[int] = []
    for i in np.argsort(-turn, kind="stable"):
        if turn[i] <= min_turn_deg:
            break
        if all(abs(s[i] - s[j]) > window_m for j in picked):
            picked.append(int(i))
    return np.sort(np.asarray(picked, np.int64)) + 1


def _chord_turn_deg(v: np.ndarray, cum: np.ndarray, window_m: float) -> np.ndarray:
    """At each interior vertex, the angle (deg) between the chord from ``window_m`` before it
    and the chord to ``window_m`` after it."""
    s = cum[1:-1]
    a = v[1:-1] - polyline_at(v, cum, np.maximum(s - window_m, cum[0]))
    b = polyline_at(v, cum, np.minimum(s + window_m, cum[-1])) - v[1:-1]
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ok = (na > 1e-9) & (nb > 1e-9)
    cos = np.sum(a * b, axis=1) / np.where(ok, na * nb, 1.0)
    return np.where(ok, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 0.0)
