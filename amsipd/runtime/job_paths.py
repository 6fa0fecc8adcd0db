"""The paths a job adds to its own, and where a job is along one: the approach (a straight
segment from where the TCP is to the path's start, its orientation turned by slerp on the way),
the shortened path of a cancel (the hand braked along the path to a stop, by the path clock's
corner braking at the new end), and a path's arclength at a path time.

All are :class:`amsipd.core.model.HandPath` values, followed by the same control law and safety
layer as any path; nothing here runs in the control loop.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.model import HandPath
from ..core.rotations import rot_z, so3_log
from ..core.task import tcp_pose

# the approach turns the TCP at approach_speed_m_s / TURN_M rad/s (0.05 m/s: 0.5 rad/s)
TURN_M = 0.1
SKIP_M = 5e-4  # a hand this near the path's start (m) ...
SKIP_RAD = math.radians(0.5)  # ... and its orientation this near: no approach
MIN_APPROACH_S = 0.3  # an approach takes at least this long (s): the clock slews up and down
BRAKE_M_S2 = 0.2  # a cancel's deceleration where tracking.corner_accel_m_s2 is 0 (m/s^2)
BRAKE_MARGIN_S = 0.05  # a cancel stops this much further on at the speed it had (one frame+)
TINY_M = 1e-6  # the shortest segment a path is given (m)


def hand_pose(arm, q) -> tuple[np.ndarray, np.ndarray]:
    """The TCP's position (arm.m,) m and rotation (3, 3) at q (n,) rad."""
    p, R = tcp_pose(arm, np.asarray(q, float))
    return p[: arm.m].copy(), R.copy()


def path_pose(path: HandPath, t_s: float) -> tuple[np.ndarray, np.ndarray | None]:
    """The path's position (m) and orientation (None: a position-only path) at path time
    ``t_s`` (s): 0 for its start, its duration for its end."""
    R = path.rotation(t_s)
    return path.position(t_s), None if R is None else np.asarray(R)


def _turn(arm, R0: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) rad from R0 to R1 (base frame), the short way round; a planar
    hand's angle about z only."""
    w = so3_log(R1 @ R0.T)
    if arm.kind == "planar":
        return np.array([0.0, 0.0, float(w[2])])
    return np.asarray(w, float)


def straight(arm, p0, R0, p1, R1, speed_m_s: float, axis_only: bool = False) -> HandPath | None:
    """A straight segment from (p0, R0) to (p1, R1) at ``speed_m_s`` (m/s), the orientation
    turned by slerp at constant rate (R1 None, or a position task: positions only); None where
    the two are the same within SKIP_M and SKIP_RAD."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    oriented = R1 is not None and arm.task_kind != "position"
    w = _turn(arm, np.asarray(R0), np.asarray(R1)) if oriented else np.zeros(3)
    d, ang = float(np.linalg.norm(p1 - p0)), float(np.linalg.norm(w))
    if d < SKIP_M and ang < SKIP_RAD:
        return None
    if d < TINY_M:  # a turn on the spot: the start moved by a micrometre keeps a segment
        p0 = p1 - np.eye(len(p1))[0] * TINY_M
        d = TINY_M
    duration = max(d / speed_m_s, ang * TURN_M / speed_m_s, MIN_APPROACH_S)
    v = np.stack([p0, p1])
    cum = np.array([0.0, d])
    rotations = rotvecs = None
    if oriented:
        R0 = rot_z(math.atan2(R0[1, 0], R0[0, 0])) if arm.kind == "planar" else np.asarray(R0)
        rotations = np.stack([R0, R1])
        rotvecs = w[None].copy()
    # timed: the duration may be the turn's, longer than the distance at the speed
    return HandPath(v, cum, d / duration, duration, np.array([0.0, duration]), rotations,
                    rotvecs, axis_only)


def approach_path(arm, q, path: HandPath, speed_m_s: float) -> HandPath | None:
    """The approach from the TCP at q (n,) rad to the start of ``path`` (None: already there)."""
    p0, R0 = hand_pose(arm, q)
    p1, R1 = path_pose(path, 0.0)
    return straight(arm, p0, R0, p1, R1, speed_m_s, path.axis_only)


def brake_time(path: HandPath, t_s: float, rate: float, accel_m_s2: float) -> float | None:
    """The path time at which a hand at ``t_s`` (s), moving at ``rate`` times the path's speed,
    stops when braked at ``accel_m_s2`` (m/s^2; 0: BRAKE_M_S2) along the path; None when that
    is at or past the path's end (the path ends first)."""
    a = accel_m_s2 if accel_m_s2 > 0 else BRAKE_M_S2
    v = float(np.linalg.norm(path.velocity(t_s))) * max(rate, 0.0)
    s_stop = path.arclength_at(t_s) + v * v / (2.0 * a) + v * BRAKE_MARGIN_S + TINY_M
    if s_stop >= path.length_m - TINY_M:
        return None
    return float(path.time_at_arclength(s_stop))


def cut_path(path: HandPath, t_stop_s: float) -> HandPath:
    """``path`` up to path time ``t_stop_s`` (s): the same geometry and timing, ending there
    (the clock's corner braking slows the hand into the new end)."""
    s_stop = path.arclength_at(t_stop_s)
    cum = path.cum_s_m
    k = int(np.searchsorted(cum, s_stop, side="left"))  # vertices [0, k) lie before s_stop
    k = max(k, 1)
    v = np.concatenate([path.vertices_m[:k], path.at_arclength(s_stop)[None]])
    c = np.concatenate([cum[:k], [s_stop]])
    times = None if path.times_s is None else np.concatenate([path.times_s[:k], [t_stop_s]])
    if c[-1] - c[-2] < TINY_M:  # the stop on a vertex: that vertex is the end
        v, c = v[:-1], c[:-1]
        times = None if times is None else times[:-1]
        if len(c) < 2:  # the stop at the very start: a micrometre of path
            return cut_path(path, float(path.time_at_arclength(TINY_M)))
    rotations = rotvecs = None
    if path.rotations is not None:
        j = len(c) - 1  # the last kept vertex's index in the original: j - 1 full segments
        rotations = np.concatenate([path.rotations[: j], np.asarray(path.rotation(
            float(t_stop_s if times is None else times[-1])))[None]])
        T = path.vertex_times_s
        seg = min(j - 1, len(T) - 2)
        u = (float(t_stop_s) - T[seg]) / max(T[seg + 1] - T[seg], 1e-12)
        rotvecs = np.concatenate([path.rotvecs_rad[: j - 1],
                                  path.rotvecs_rad[seg][None] * min(max(u, 0.0), 1.0)])
    duration = float(times[-1]) if times is not None else float(c[-1] / path.speed_m_s)
    speed = path.speed_m_s if times is None else float(c[-1] / duration)
    return HandPath(v, c, speed, duration, times, rotations, rotvecs, path.axis_only)
