"""What a run leaves behind, the offline simulator's and the service's alike: the per-frame
:class:`Trace`, its summary (tracking error, S of the actual arm, collisions, GA / max),
``log.csv`` and, for a daemon run, the same files from its frame records: :class:`RunLog`
writes log.csv as the run goes and counts every row into the summary, in bounded memory."""

from __future__ import annotations

import csv
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.kinematics import hand
from ..core.rotations import matrix_quat
from ..core.task import orientation_error_deg, tcp_pose
from ..core.world import World

log = logging.getLogger("amsipd")
ROW = ("t", "q", "E", "U", "S", "S_ga", "q_target", "q_best")  # a daemon run's frame record
TRUTH_CHUNK = 256  # records judged on the true geometry at a time (its arrays grow with it)


@dataclass
class Trace:
    """Per-frame arrays of one run."""

    t: np.ndarray
    q: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    E: np.ndarray
    U: np.ndarray
    S: np.ndarray
    S_ga: np.ndarray
    S_max: np.ndarray
    q_ga: np.ndarray
    body_clear_m: np.ndarray
    hand_clear_m: np.ndarray
    null_scale: np.ndarray
    repulsing: np.ndarray
    chosen_rank: np.ndarray | None = None  # source of q_d: 0 held, else SOURCES
    q_best: np.ndarray | None = None  # a daemon run's GA best at t* (rad), the imaginary arm
    # the TCP's orientation (:func:`pose_columns`): unit quaternions (T, 4) x, y, z, w of the
    # TCP and of the path's R_d(t) (NaN: a path without orientation), and the task's orientation
    # error (T,) deg (None: a position task)
    quat_tcp: np.ndarray | None = None
    quat_d: np.ndarray | None = None
    orientation_error_deg: np.ndarray | None = None


def pose_columns(world: World, t, q) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The TCP's orientation at path times ``t`` (T,) s and configurations ``q`` (T, n) rad:
    its unit quaternion (T, 4) [x, y, z, w] (w >= 0), the desired R_d(t)'s (NaN when the path
    has none; an axis path's roll about the tool axis is the path's own, not tracked) and the
    task's orientation error (T,) deg (the rotation angle between R and R_d; the angle between
    the tool's axis and the desired for an axis task; None for a position task)."""
    arm, path = world.arm, world.scene.path
    t, q = np.asarray(t, float), np.asarray(q, float)
    quat = matrix_quat(tcp_pose(arm, q)[1]).reshape(len(t), 4)
    R_d = path.rotation(t)
    quat_d = np.full((len(t), 4), np.nan) if R_d is None else matrix_quat(R_d).reshape(len(t), 4)
    err = None
    if arm.task_kind != "position":
        err = np.asarray(orientation_error_deg(arm, q, path.target(arm, t)), float).reshape(len(t))
    return quat, quat_d, err


def with_pose(world: World, tr: Trace) -> Trace:
    """``tr`` with its orientation columns (:func:`pose_columns`) filled in."""
    tr.quat_tcp, tr.quat_d, tr.orientation_error_deg = pose_columns(world, tr.t, tr.q)
    return tr


def orientation_summary(err_deg: np.ndarray | None) -> dict:
    """summary.json's orientation keys: the largest and the rms orientation error (deg), None
    for a position task."""
    if err_deg is None or not len(err_deg):
        return {"orientation_error_max_deg": None, "orientation_error_rms_deg": None}
    return {"orientation_error_max_deg": float(np.max(err_deg)),
            "orientation_error_rms_deg": float(np.sqrt(np.mean(np.square(err_deg))))}


def ga_over_max(tr: Trace) -> tuple[np.ndarray, np.ndarray]:
    """GA / max (Fig. 11a): the frames with a reference S_max > 0 and the GA's S at t* over it
    there (the figure ``simulate --scan-every`` and ``amsipd tune`` both score)."""
    frames = np.flatnonzero(np.isfinite(tr.S_max) & (tr.S_max > 0))
    return frames, tr.S_ga[frames] / tr.S_max[frames]


def collision_frames(tr: Trace) -> int:
    """Frames with the body or the hand inside the object (a negative clearance)."""
    return int(np.count_nonzero((tr.body_clear_m < 0) | (tr.hand_clear_m < 0)))


def summarize(tr: Trace, seed: int, wall_time_s: float) -> dict:
    err = np.linalg.norm(tr.x - tr.xd, axis=1)
    _, ratio = ga_over_max(tr)
    return {
        "frames": int(len(tr.t)),
        "tracking_error_rms_m": float(np.sqrt(np.mean(err ** 2))),
        "tracking_error_max_m": float(np.max(err)),
        "S_actual_min": float(np.min(tr.S)),
        "S_actual_mean": float(np.mean(tr.S)),
        "collisions": collision_frames(tr),
        "ga_over_max_mean": float(np.mean(ratio)) if ratio.size else None,
        "ga_over_max_p05": float(np.percentile(ratio, 5)) if ratio.size else None,
        "ga_over_max_frames": int(ratio.size),
        "min_body_clearance_m": float(np.min(tr.body_clear_m)),
        "safety_frames_null_reduced": int(np.count_nonzero(tr.null_scale < 1)),
        "safety_frames_repulsing": int(np.count_nonzero(tr.repulsing > 0)),
        **orientation_summary(tr.orientation_error_deg),
        "wall_time_s": wall_time_s,
        "seed": seed,
    }


QUAT_COLUMNS = ["qx_tcp", "qy_tcp", "qz_tcp", "qw_tcp", "qx_d", "qy_d", "qz_d", "qw_d"]


def log_header(n: int, m: int, with_q_d: bool = False) -> list[str]:
    """log.csv's columns: t, q1..qn, the TCP (x, y, z) and r_d (xd, yd, zd), the TCP's
    orientation and the desired as unit quaternions (qx_tcp, qy_tcp, qz_tcp, qw_tcp, qx_d, qy_d,
    qz_d, qw_d; the desired empty for a path without orientation), E, U, S, S_ga, S_max;
    ``with_q_d`` adds a daemon run's q_d (what the actual arm is pulled towards), columns
    qd1..qdn, and the GA's best at t* (the imaginary arm), qga1..qgan."""
    axes = "xyz"[:m]
    return (["t"] + [f"q{i + 1}" for i in range(n)] + list(axes) + [a + "d" for a in axes]
            + QUAT_COLUMNS + ["E", "U", "S", "S_ga", "S_max"]
            + ([f"qd{i + 1}" for i in range(n)] + [f"qga{i + 1}" for i in range(n)] if with_q_d else []))


def log_rows(tr: Trace, with_q_d: bool = False):
    """log.csv's rows of ``tr``, one per frame (:func:`log_header`'s columns; a NaN, or an
    orientation the trace has not got, is an empty cell)."""
    nan4 = np.full((len(tr.t), 4), np.nan)
    quat = np.hstack([nan4 if tr.quat_tcp is None else tr.quat_tcp,
                      nan4 if tr.quat_d is None else tr.quat_d])
    for f in range(len(tr.t)):
        smax = "" if not np.isfinite(tr.S_max[f]) else repr(float(tr.S_max[f]))
        yield [f"{tr.t[f]:.6f}", *(repr(float(v)) for v in tr.q[f]),
               *(repr(float(v)) for v in tr.x[f]), *(repr(float(v)) for v in tr.xd[f]),
               *(repr(float(v)) if np.isfinite(v) else "" for v in quat[f]),
               repr(float(tr.E[f])), repr(float(tr.U[f])), repr(float(tr.S[f])),
               repr(float(tr.S_ga[f])), smax,
               *((repr(float(v)) for v in (*tr.q_ga[f], *tr.q_best[f])) if with_q_d else ())]


def write_log(tr: Trace, path: Path, m: int, with_q_d: bool = False) -> None:
    """log.csv: one row per frame (:func:`log_header`)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(log_header(tr.q.shape[1], m, with_q_d))
        w.writerows(log_rows(tr, with_q_d))


def daemon_trace(world: World, t, q, E, U, S, S_ga, q_target, q_best=None) -> Trace:
    """The trace of a daemon run from its frame records (path time (s), the actual q (rad), its
    E, U, S as the daemon saw them, the imaginary arm's S and q_d). E, U, S and the clearances
    of the trace are the ground truth (:func:`amsipd.offline.truth.true_index`: the scene file's
    object and obstacles, judged :data:`TRUTH_CHUNK` records at a time: 8,192 at once took 1.3
    GB), not what the daemon computed on its own (perhaps camera-made) workpiece; the reference
    S_max and the safety-layer columns, which a real-time run does not record, are NaN."""
    from .truth import TrueIndex, true_index

    arm, sc = world.arm, world.scene
    t, q = np.asarray(t, float), np.asarray(q, float)
    parts = [true_index(world, t[k:k + TRUTH_CHUNK], q[k:k + TRUTH_CHUNK])
             for k in range(0, len(t), TRUTH_CHUNK)] or [true_index(world, t, q)]
    truth = TrueIndex(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                        ("E", "U", "S", "body_clear_m", "hand_clear_m")))
    nan = np.full(len(t), np.nan)
    q_target = np.asarray(q_target, float)
    return with_pose(world, Trace(
        t, q, hand(arm, q), sc.path.position(t), truth.E, truth.U, truth.S,
        np.asarray(S_ga, float), nan.copy(), q_target,
        truth.body_clear_m, truth.hand_clear_m, nan.copy(), nan.copy(),
        q_best=np.full(q_target.shape, np.nan) if q_best is None else np.asarray(q_best, float)))


def path_distance_m(path_vertices_m: np.ndarray, x_m: np.ndarray) -> np.ndarray:
    """Distance (m) of hand positions (T, m) to the polyline (V, m) as a curve (not to the
    point of the path at the same time): the hand's error across the path."""
    a, b = path_vertices_m[:-1], path_vertices_m[1:]
    e = b - a
    w = x_m[:, None, :] - a[None]
    t = np.clip(np.sum(w * e, axis=-1) / np.maximum(np.sum(e * e, axis=-1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * e, axis=-1).min(axis=-1)


def write_summary(summary: dict, path: Path) -> None:
    """summary.json; an OSError names the file (a failed write() does not)."""
    try:
        Path(path).write_text(json.dumps(summary, indent=2) + "\n")
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from None


class RunTotals:
    """:func:`summarize`'s figures of a daemon run (no reference S_max, no safety-layer columns:
    NaN in :func:`daemon_trace`) with the hand's error across the path and the daemon's own S,
    counted batch by batch: the same numbers as over the whole trace, in constant memory."""

    def __init__(self, path_vertices_m: np.ndarray):
        self.vertices = np.asarray(path_vertices_m, float)
        self.frames = self.collisions = 0
        self.err2 = self.across2 = self.S_sum = 0.0
        self.err_max = self.across_max = -np.inf
        self.S_min = self.body_min = self.seen_min = np.inf
        self.t_last = float("nan")
        self.rot2, self.rot_max = 0.0, None  # the orientation error (deg); None: a position task

    def add(self, tr: Trace, seen_S) -> None:
        if not len(tr.t):
            return
        err = np.linalg.norm(tr.x - tr.xd, axis=1)
        across = path_distance_m(self.vertices, tr.x)
        self.frames += len(tr.t)
        self.err2 += float(np.sum(err ** 2))
        self.err_max = max(self.err_max, float(np.max(err)))
        self.across2 += float(np.sum(across ** 2))
        self.across_max = max(self.across_max, float(np.max(across)))
        self.S_min = min(self.S_min, float(np.min(tr.S)))
        self.S_sum += float(np.sum(tr.S))
        self.collisions += int(np.count_nonzero((tr.body_clear_m < 0) | (tr.hand_clear_m < 0)))
        self.body_min = min(self.body_min, float(np.min(tr.body_clear_m)))
        self.seen_min = min(self.seen_min, float(np.min(seen_S)))
        self.t_last = float(tr.t[-1])
        if tr.orientation_error_deg is not None:
            e = tr.orientation_error_deg
            self.rot2 += float(np.sum(np.square(e)))
            self.rot_max = max(-np.inf if self.rot_max is None else self.rot_max, float(np.max(e)))

    def summary(self) -> dict:
        n = max(self.frames, 1)
        return {"frames": self.frames, "tracking_error_rms_m": float(np.sqrt(self.err2 / n)),
                "tracking_error_max_m": self.err_max, "S_actual_min": self.S_min,
                "S_actual_mean": self.S_sum / n, "collisions": self.collisions,
                "ga_over_max_mean": None, "ga_over_max_p05": None, "ga_over_max_frames": 0,
                "min_body_clearance_m": self.body_min, "safety_frames_null_reduced": 0,
                "safety_frames_repulsing": 0,
                "orientation_error_max_deg": self.rot_max,
                "orientation_error_rms_deg": None if self.rot_max is None else
                float(np.sqrt(self.rot2 / n)),
                "wall_time_s": self.t_last, "seed": 0,
                "path_error_max_m": self.across_max,
                "path_error_rms_m": float(np.sqrt(self.across2 / n)),
                "S_seen_min": self.seen_min}  # the daemon's own S on its workpiece


class RunLog:
    """A daemon run's DIR/log.csv, written as the run goes: the sink of
    :class:`amsipd.runtime.records.FrameRecords`, called from its thread with batches of frame
    records (tuples in :data:`ROW` order). Each batch is judged on the true geometry
    (:func:`daemon_trace`), written and flushed (the file is at most a batch behind the run),
    and counted into :attr:`totals`, which so cover every frame, however long the run.

    A write that fails (a full disk) raises OSError once, naming the file, with ``t_fail_s``
    (monotonic s): the file is closed, no write is tried again, and the later batches are still
    counted, not written (``failed``). Opening raises OSError like ``open``."""

    def __init__(self, world: World, path: Path):
        self.world, self.path = world, Path(path)
        self.totals = RunTotals(world.scene.path.vertices_m)
        self.failed: OSError | None = None
        self.rows = 0  # rows written
        self.fh = open(self.path, "w", newline="", buffering=1 << 16)
        self.csv = csv.writer(self.fh)
        self.csv.writerow(log_header(world.arm.n, world.arm.m, with_q_d=True))

    def warm(self, q: np.ndarray) -> None:
        """Judge two records at ``q`` once (the truth's kernels with a batch's array types,
        loaded now rather than in the writer thread while the loops run); counts nothing."""
        qq = np.repeat(np.asarray(q, float)[None], 2, axis=0)
        t = np.zeros(2)
        daemon_trace(self.world, t, qq, t, t, t, t, qq, qq)

    def add(self, rows: list) -> None:
        """One batch of frame records: judged, written (unless the file failed), counted."""
        cols = {c: np.array([r[i] for r in rows]) for i, c in enumerate(ROW)}
        tr = daemon_trace(self.world, cols["t"], cols["q"], cols["E"], cols["U"], cols["S"],
                          cols["S_ga"], cols["q_target"], cols["q_best"])
        self.totals.add(tr, cols["S"])
        if self.fh is None:
            return
        try:
            self.csv.writerows(log_rows(tr, with_q_d=True))
            self.fh.flush()
            self.rows += len(rows)
        except OSError as e:
            self._fail(e)
            raise self.failed from None

    def _fail(self, e: OSError) -> None:
        self.failed = OSError(e.errno, e.strerror, str(self.path))
        self.failed.t_fail_s = time.monotonic()
        fh, self.fh = self.fh, None
        raw = fh.buffer.raw  # closed first: the buffered bytes (they would not fit) are not
        for f in (raw, fh):  # tried again by the text layer's close
            try:
                f.close()
            except (OSError, ValueError):
                pass

    def close(self) -> None:
        if self.fh is not None:
            try:
                self.fh.close()
            except OSError as e:
                self.fh = None
                self._fail(e)
                raise self.failed from None
            self.fh = None


def write_run_report(world: World, records: dict, frame_summary: dict, control_summary: dict,
                     cfg, out: Path, views=(), maps=(), run_log: RunLog | None = None,
                     driver_summary: dict | None = None) -> dict:
    """``amsipd run --out DIR``: DIR/log.csv, summary.json, fig_tracking.png and fig_shapes.png
    from the daemon's frame records, and the timing summary on stdout; with a camera's images
    also fig_camera.png (``views``: what it saw) and fig_map.png (``maps``: the object map over
    time); with the scene's timed obstacles fig_obstacle.png and the summary's "obstacles" (how
    the arms responded, :func:`amsipd.offline.truth.obstacle_response`). Returns the summary.

    ``records`` are the frame records' arrays (:data:`ROW`); with ``run_log`` (the RunLog that
    wrote DIR/log.csv during the run) the summary is its totals, over every frame, and
    ``records`` (the records' bounded decimated copy) only make the figures and the obstacle
    response. ``driver_summary`` is the driver's own sections (:class:`hal.Summarized`, e.g.
    ``"mujoco"``), merged beside the daemon's keys (which win). A file that cannot be written
    raises OSError after the summary is printed."""
    from . import figures
    from .truth import obstacle_response

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tr = daemon_trace(world, records["t"], records["q"], records["E"], records["U"], records["S"],
                      records["S_ga"], records["q_target"], records.get("q_best"))
    if run_log is None:
        totals = RunTotals(world.scene.path.vertices_m)
        totals.add(tr, np.asarray(records["S"], float))
    else:
        totals = run_log.totals
    summary = totals.summary()
    summary.update({"frame": frame_summary, "control": control_summary})
    if world.scene.obstacles:
        cam = getattr(cfg, "camera", None)
        tol = cam.map.cell_m / 2 if cam is not None and cam.calibration is not None else 0.0
        summary["obstacles"] = obstacle_response(world, tr.t, tr.q, tr.q_best, tol)
    extra = {k: v for k, v in (driver_summary or {}).items() if k not in summary}
    summary.update(extra)
    _print_summary(world, cfg, summary, frame_summary, control_summary)
    for key, section in extra.items():  # one line each: the driver's scalar figures
        plain = {k: v for k, v in section.items() if isinstance(v, (int, float, str))} \
            if isinstance(section, dict) else {}
        print(f"  {key}: " + ", ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}"
                                       for k, v in plain.items()))
    if run_log is None:
        write_log(tr, out / "log.csv", world.arm.m, with_q_d=True)
    write_summary(summary, out / "summary.json")
    written = [figures.fig_tracking(world, tr, out), figures.fig_shapes(world, tr, out),
               figures.fig_camera(list(views), out), figures.fig_map(world, list(maps), out),
               figures.fig_obstacle(world, tr, out)]
    names = ", ".join(f.name for f in written if f is not None)
    print(f"  wrote {out}/log.csv, summary.json, {names}")
    return summary


def _print_summary(world: World, cfg, summary: dict, frame_summary: dict,
                   control_summary: dict) -> None:
    print(f"run of {cfg.robot_id} ({world.scene.name}), {summary['wall_time_s']:.1f} s: S of the actual "
          f"arm min {summary['S_actual_min']:.3f}, collisions {summary['collisions']}, "
          f"tracking error max {1e3 * summary['tracking_error_max_m']:.2f} mm, across the "
          f"path max {1e3 * summary['path_error_max_m']:.2f} mm rms "
          f"{1e3 * summary['path_error_rms_m']:.2f} mm (true geometry)")
    for name, st, hz in (("frame", frame_summary, cfg.loop.frame_rate_hz),
                         ("control", control_summary, cfg.loop.control_rate_hz)):
        print(f"  {name:7} {hz:5g} Hz: lateness p99 {1e3 * st.get('lateness_p99_s', 0):.3f} ms, "
              f"max {1e3 * st.get('lateness_max_s', 0):.3f} ms, overruns {st['overruns']}")
    for ob in summary.get("obstacles", []):
        print(f"  obstacle {ob['obstacle']} at t = {ob['appear_at_s']:g} s: the imaginary arm clear of it "
              f"after {_secs(ob['imaginary_clear_after_s'])} (to within "
              f"{1e3 * ob['tolerance_m']:g} mm after {_secs(ob['imaginary_clear_within_tolerance_after_s'])}; "
              f"closest {1e3 * ob['imaginary_min_clearance_m']:.1f} mm), the actual arm changes shape "
              f"after {_secs(ob['actual_shape_change_after_s'])} and comes within "
              f"{1e3 * ob['actual_min_clearance_m']:.1f} mm of it")


def _secs(v) -> str:
    return "never" if v is None else f"{v:.2f} s"
