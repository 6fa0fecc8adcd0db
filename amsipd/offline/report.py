"""What a run leaves behind, the offline simulator's and the service's alike: the per-frame
:class:`Trace`, its summary (tracking error, S of the actual arm, collisions, GA / max),
``log.csv`` and, for a daemon run, the same files written from its frame records."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.index import clearance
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


def write_log(tr: Trace, path: Path, m: int) -> None:
    n = tr.q.shape[1]
    axes = "xyz"[:m]
    header = (["t"] + [f"q{i + 1}" for i in range(n)] + list(axes) + [a + "d" for a in axes]
              + ["E", "U", "S", "S_ga", "S_max"])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for f in range(len(tr.t)):
            smax = "" if not np.isfinite(tr.S_max[f]) else repr(float(tr.S_max[f]))
            w.writerow([f"{tr.t[f]:.6f}", *(repr(float(v)) for v in tr.q[f]),
                        *(repr(float(v)) for v in tr.x[f]), *(repr(float(v)) for v in tr.xd[f]),
                        repr(float(tr.E[f])), repr(float(tr.U[f])), repr(float(tr.S[f])),
                        repr(float(tr.S_ga[f])), smax])


def daemon_trace(world: World, t, q, E, U, S, S_ga, q_target) -> Trace:
    """The trace of a daemon run from its frame records (path time (s), the actual q (rad), its
    E, U, S, the imaginary arm's S and q_d); the reference S_max and the safety-layer columns,
    which a real-time run does not record, are NaN."""
    arm, sc = world.arm, world.scene
    t, q = np.asarray(t, float), np.asarray(q, float)
    body, handc = clearance(arm, sc, q)
    nan = np.full(len(t), np.nan)
    return Trace(t, q, hand(arm, q), sc.path.position(t), np.asarray(E, float), np.asarray(U, float),
                 np.asarray(S, float), np.asarray(S_ga, float), nan.copy(), np.asarray(q_target, float),
                 body, handc, nan.copy(), nan.copy())


def write_summary(summary: dict, path: Path) -> None:
    Path(path).write_text(json.dumps(summary, indent=2) + "\n")


def write_run_report(world: World, records: dict, frame_summary: dict, control_summary: dict,
                     cfg, out: Path) -> dict:
    """``amsipd run --out DIR``: DIR/log.csv, summary.json, fig_tracking.png and fig_shapes.png
    from the daemon's frame records, and the timing summary on stdout. Returns the summary."""
    from . import figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tr = daemon_trace(world, records["t"], records["q"], records["E"], records["U"], records["S"],
                      records["S_ga"], records["q_target"])
    write_log(tr, out / "log.csv", world.arm.m)
    summary = summarize(tr, 0, float(tr.t[-1]))
    summary.update({"frame": frame_summary, "control": control_summary})
    write_summary(summary, out / "summary.json")
    figures.fig_tracking(world, tr, out)
    figures.fig_shapes(world, tr, out)
    print(f"run of {cfg.robot_id} ({world.scene.name}), {tr.t[-1]:.1f} s: S of the actual "
          f"arm min {summary['S_actual_min']:.3f}, collisions {summary['collisions']}, "
          f"tracking error max {1e3 * summary['tracking_error_max_m']:.2f} mm")
    for name, st, hz in (("frame", frame_summary, cfg.loop.frame_rate_hz),
                         ("control", control_summary, cfg.loop.control_rate_hz)):
        print(f"  {name:7} {hz:5g} Hz: lateness p99 {1e3 * st.get('lateness_p99_s', 0):.3f} ms, "
              f"max {1e3 * st.get('lateness_max_s', 0):.3f} ms, overruns {st['overruns']}")
    print(f"  wrote {out}/log.csv, summary.json, fig_tracking.png, fig_shapes.png")
    return summary
