"""What a run leaves behind, the offline simulator's and the service's alike: the per-frame
:class:`Trace`, its summary (tracking error, S of the actual arm, collisions, GA / max),
``log.csv`` and, for a daemon run, the same files written from its frame records."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.kinematics import hand
from ..core.world import World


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


def summarize(tr: Trace, seed: int, wall_time_s: float) -> dict:
    err = np.linalg.norm(tr.x - tr.xd, axis=1)
    has = np.isfinite(tr.S_max) & (tr.S_max > 0)
    ratio = tr.S_ga[has] / tr.S_max[has]
    collide = (tr.body_clear_m < 0) | (tr.hand_clear_m < 0)
    return {
        "frames": int(len(tr.t)),
        "tracking_error_rms_m": float(np.sqrt(np.mean(err ** 2))),
        "tracking_error_max_m": float(np.max(err)),
        "S_actual_min": float(np.min(tr.S)),
        "S_actual_mean": float(np.mean(tr.S)),
        "collisions": int(np.count_nonzero(collide)),
        "ga_over_max_mean": float(np.mean(ratio)) if ratio.size else None,
        "ga_over_max_p05": float(np.percentile(ratio, 5)) if ratio.size else None,
        "ga_over_max_frames": int(ratio.size),
        "min_body_clearance_m": float(np.min(tr.body_clear_m)),
        "safety_frames_null_reduced": int(np.count_nonzero(tr.null_scale < 1)),
        "safety_frames_repulsing": int(np.count_nonzero(tr.repulsing > 0)),
        "wall_time_s": wall_time_s,
        "seed": seed,
    }


def write_log(tr: Trace, path: Path, m: int, with_q_d: bool = False) -> None:
    """log.csv: one row per frame; ``with_q_d`` adds a daemon run's q_d (what the actual arm is
    pulled towards), columns qd1..qdn, and the GA's best at t* (the imaginary arm), qga1..qgan."""
    n = tr.q.shape[1]
    axes = "xyz"[:m]
    header = (["t"] + [f"q{i + 1}" for i in range(n)] + list(axes) + [a + "d" for a in axes]
              + ["E", "U", "S", "S_ga", "S_max"]
              + ([f"qd{i + 1}" for i in range(n)] + [f"qga{i + 1}" for i in range(n)] if with_q_d else []))
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for f in range(len(tr.t)):
            smax = "" if not np.isfinite(tr.S_max[f]) else repr(float(tr.S_max[f]))
            w.writerow([f"{tr.t[f]:.6f}", *(repr(float(v)) for v in tr.q[f]),
                        *(repr(float(v)) for v in tr.x[f]), *(repr(float(v)) for v in tr.xd[f]),
                        repr(float(tr.E[f])), repr(float(tr.U[f])), repr(float(tr.S[f])),
                        repr(float(tr.S_ga[f])), smax,
                        *((repr(float(v)) for v in (*tr.q_ga[f], *tr.q_best[f])) if with_q_d else ())])


def daemon_trace(world: World, t, q, E, U, S, S_ga, q_target, q_best=None) -> Trace:
    """The trace of a daemon run from its frame records (path time (s), the actual q (rad), its
    E, U, S as the daemon saw them, the imaginary arm's S and q_d). E, U, S and the clearances
    of the trace are the ground truth (:func:`amsipd.offline.truth.true_index`: the scene file's
    object and obstacles), not what the daemon computed on its own (perhaps camera-made)
    workpiece; the reference S_max and the safety-layer columns, which a real-time run does not
    record, are NaN."""
    from .truth import true_index

    arm, sc = world.arm, world.scene
    t, q = np.asarray(t, float), np.asarray(q, float)
    truth = true_index(world, t, q)
    nan = np.full(len(t), np.nan)
    q_target = np.asarray(q_target, float)
    return Trace(t, q, hand(arm, q), sc.path.position(t), truth.E, truth.U, truth.S,
                 np.asarray(S_ga, float), nan.copy(), q_target,
                 truth.body_clear_m, truth.hand_clear_m, nan.copy(), nan.copy(),
                 q_best=np.full(q_target.shape, np.nan) if q_best is None else np.asarray(q_best, float))


def path_distance_m(path_vertices_m: np.ndarray, x_m: np.ndarray) -> np.ndarray:
    """Distance (m) of hand positions (T, m) to the polyline (V, m) as a curve (not to the
    point of the path at the same time): the hand's error across the path."""
    a, b = path_vertices_m[:-1], path_vertices_m[1:]
    e = b - a
    w = x_m[:, None, :] - a[None]
    t = np.clip(np.sum(w * e, axis=-1) / np.maximum(np.sum(e * e, axis=-1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * e, axis=-1).min(axis=-1)


def write_summary(summary: dict, path: Path) -> None:
    Path(path).write_text(json.dumps(summary, indent=2) + "\n")


def write_run_report(world: World, records: dict, frame_summary: dict, control_summary: dict,
                     cfg, out: Path, views=(), maps=()) -> dict:
    """``amsipd run --out DIR``: DIR/log.csv, summary.json, fig_tracking.png and fig_shapes.png
    from the daemon's frame records, and the timing summary on stdout; with a camera's images
    also fig_camera.png (``views``: what it saw) and fig_map.png (``maps``: the object map over
    time); with the scene's timed obstacles fig_obstacle.png and the summary's "obstacles" (how
    the arms responded, :func:`amsipd.offline.truth.obstacle_response`). Returns the summary."""
    from . import figures
    from .truth import obstacle_response

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tr = daemon_trace(world, records["t"], records["q"], records["E"], records["U"], records["S"],
                      records["S_ga"], records["q_target"], records.get("q_best"))
    write_log(tr, out / "log.csv", world.arm.m, with_q_d=True)
    summary = summarize(tr, 0, float(tr.t[-1]))
    across = path_distance_m(world.scene.path.vertices_m, tr.x)
    seen_S = np.asarray(records["S"], float)
    summary.update({"path_error_max_m": float(across.max()),
                    "path_error_rms_m": float(np.sqrt(np.mean(across ** 2))),
                    "S_seen_min": float(np.min(seen_S)),  # the daemon's own S on its workpiece
                    "frame": frame_summary, "control": control_summary})
    if world.scene.obstacles:
        cam = getattr(cfg, "camera", None)
        tol = cam.map.cell_m / 2 if cam is not None and cam.calibration is not None else 0.0
        summary["obstacles"] = obstacle_response(world, tr.t, tr.q, tr.q_best, tol)
    write_summary(summary, out / "summary.json")
    written = [figures.fig_tracking(world, tr, out), figures.fig_shapes(world, tr, out),
               figures.fig_camera(list(views), out), figures.fig_map(world, list(maps), out),
               figures.fig_obstacle(world, tr, out)]
    print(f"run of {cfg.robot_id} ({world.scene.name}), {tr.t[-1]:.1f} s: S of the actual "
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
    names = ", ".join(f.name for f in written if f is not None)
    print(f"  wrote {out}/log.csv, summary.json, {names}")
    return summary


def _secs(v) -> str:
    return "never" if v is None else f"{v:.2f} s"
