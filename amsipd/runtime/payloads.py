"""The telemetry payloads of one frame, built from the frame's snapshots as the types of
:mod:`amsipd.schema.telemetry` declare them (every field there, none other: the test on a running
daemon's samples holds them to the JSON schemas); no I/O here."""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.index import IndexResult
from ..core.kinematics import hand
from ..core.model import ArmModel, HandPath
from ..core.rotations import matrix_quat
from ..core.task import orientation_error_deg, tcp_pose
from ..schema.job import JobStatus, idle_status
from ..schema.telemetry import (EUS, Gains, Index, LoopSummary, Optimizer, Stages, State, Status,
                                Timing)
from .control_loop import ArmSample
from .timing import CycleStats
from .results import OptimizerResult


class Hold(enum.Enum):
    """Why the frame loop holds the arm still, and how each is said: ``level`` the line when the
    hold begins (None: said elsewhere, or routine), ``says_release`` whether its end gets a line."""

    STARTING = ("starting", None, False)  # before the first frame has judged
    FIRST_FRAME = ("first frame", logging.INFO, True)  # waiting for the first usable camera frame
    FIRST_PATH = ("first path", logging.INFO, True)  # waiting for the camera's first path
    NO_FRAME = ("no frame", None, False)  # no usable frame for camera.hold_s (the camera's line says so)
    BLIND = ("blind", logging.WARNING, True)  # a point of the arm in never-seen space

    def __init__(self, label: str, level: int | None, says_release: bool):
        self.label, self.level, self.says_release = label, level, says_release


@dataclass(frozen=True)
class FrameView:
    """Everything one frame's telemetry shows."""

    sample: ArmSample
    result: OptimizerResult | None
    index: IndexResult  # of the actual arm
    lifecycle: str
    fault: str | None
    gains: dict
    workpiece_version: int
    camera_status: str = "ok"
    camera_degraded: bool = False
    camera_message: str = ""
    # for the viewing stage: the newest perception result (its frame and extracted surface),
    # the workpiece and the hand path in use with its version
    perception: Any = None
    workpiece: Any = None
    path: HandPath | None = None
    path_version: int = 0
    hold: Hold | None = None  # why the frame loop holds the arm still (None: it may move)
    hold_reason: str | None = None  # the same as a line
    job: JobStatus | None = None  # the running job's status (None: no job, the idle status)


def tcp_quaternion(arm: ArmModel, q) -> np.ndarray:
    """The TCP's orientation at ``q`` (n,) rad as a unit quaternion (4,) [x, y, z, w], w >= 0
    (the telemetry's, the ROS 2 hand pose's)."""
    return matrix_quat(tcp_pose(arm, q)[1])


def pose_state(arm: ArmModel, path: HandPath, q, t_s: float):
    """The TCP's orientation at ``q`` (n,) rad and path time ``t_s`` (s): its unit quaternion
    (4,) [x, y, z, w], the path's desired R_d(t)'s (None: a path without orientation) and the
    task's orientation error (deg: the rotation angle, the tool axis's angle for an axis task;
    None for a position task or a path without orientation). The daemon's warm-up calls it
    once, so that its kernels are loaded before the loops run."""
    quat = tcp_quaternion(arm, q)
    R_d = path.rotation(t_s)
    if R_d is None:
        return quat, None, None
    err = None
    if arm.task_kind != "position":
        err = float(orientation_error_deg(arm, q, path.target(arm, t_s)))
    return quat, matrix_quat(R_d), err


def recent(stats: CycleStats, rate_hz: float, seconds: float) -> dict:
    """Statistics over the last ``seconds`` (cheap enough per frame)."""
    return stats.summary(int(seconds * rate_hz) + 1)


def frame_payloads(v: FrameView, arm: ArmModel, path: HandPath, frame_stats: CycleStats,
                   control_stats: CycleStats, frame_hz: float, control_hz: float) -> dict[str, dict]:
    """topic -> payload (without the stamp the publisher adds)."""
    s, res, idx = v.sample, v.result, v.index
    quat, quat_d, err_deg = pose_state(arm, path, s.q, s.t_path)
    if err_deg is not None and s.error_deg == s.error_deg:  # the control loop's own, on the
        err_deg = float(s.error_deg)  # path it followed in that cycle (not NaN: it has one)
    state = State(t=s.t_path, q=s.q.tolist(), qdot=s.qdot.tolist(), command=s.command.tolist(),
                  hand=hand(arm, s.q).tolist(), hand_desired=path.position(s.t_path).tolist(),
                  hand_orientation=quat.tolist(), held=s.held)
    if quat_d is not None:
        state["hand_orientation_desired"] = quat_d.tolist()
    out = {
        "state": state,
        "index": Index(t=s.t_path, actual=EUS(E=float(idx.E), U=float(idx.U), S=float(idx.S)),
                       imaginary={} if res is None else EUS(S=res.S, E=res.E, U=res.U)),
    }
    if res is not None:
        out["optimizer"] = Optimizer(t=s.t_path, generation=res.generation, best=res.S,
                                     mean=res.mean_S, reachable=res.S_reachable,
                                     q_target=res.q_target.tolist(), eval_time_s=res.eval_time_s,
                                     workpiece_version=res.workpiece_version)
    fs = frame_stats
    last = (fs.n - 1) % fs.late.shape[0]
    f_sum = recent(fs, frame_hz, 2.0)
    c_sum = recent(control_stats, control_hz, 2.0)
    out["timing"] = Timing(
        t=s.t_path, period_s=1.0 / frame_hz,
        lateness_s=float(fs.late[last]) if fs.n else 0.0,
        lateness_p99_s=f_sum.get("lateness_p99_s", 0.0),
        lateness_max_s=f_sum.get("lateness_max_s", 0.0), overruns=fs.overruns,
        stage_s=Stages(frame_work=float(fs.work[last]) if fs.n else 0.0,
                       optimizer=None if res is None else res.eval_time_s,
                       control_work_p99=c_sum.get("work_p99_s", 0.0)),
        control=LoopSummary(**c_sum), frame=LoopSummary(**f_sum))
    if v.camera_degraded:
        message = f"no usable camera frame ({v.camera_status}): the arm slows to a stop"
    elif v.hold is Hold.FIRST_FRAME:
        message = f"no usable camera frame yet ({v.camera_status}): the arm holds still"
    elif v.hold_reason is not None:
        message = f"holding the arm still: {v.hold_reason}"
    elif s.held:
        message = "holding the shape (optimizer result stale)"
    else:
        message = "running"
    out["status"] = Status(t=s.t_path, lifecycle=v.lifecycle,
                           faults=[] if v.fault is None else [v.fault], message=message,
                           gains=Gains(**v.gains), workpiece_version=v.workpiece_version,
                           camera=v.camera_status, camera_message=v.camera_message,
                           path_rate=s.rate, tracking_error_m=s.error_m,
                           tracking_error_deg=err_deg)
    out["job"] = v.job if v.job is not None else idle_status()
    return out
