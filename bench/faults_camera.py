"""The camera's and the workpiece's kinds of ``bench_faults.py`` (issue 22): a camera with no
usable frame at the start, a camera read that stalls (8000 x 6000 frames), and a workpiece
that moves onto the arm (the protective stop). Each is a kind dict of ``bench_faults``
(``code``, ``sets``, ``check`` ...); ``check`` reads what the run left: its log, the simulated
arm's command log and, with ``--out``, the report judged against the scene file's truth.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CAMERA = ROOT / "config" / "planar4_camera.yaml"
BLIND_S = 3.0  # no usable frame for this long after the camera's first grab
STAMP = re.compile(r"\(at monotonic ([0-9.]+) s\)")
STILL_RAD_S = 1e-3  # "still": at most a hand's feedback, no shape, no path motion (rad/s)


def _report(tmp: Path) -> tuple[dict | None, list[str]]:
    f = tmp / "out" / "summary.json"
    if not f.exists():
        return None, ["no summary.json: the report was not written"]
    return json.loads(f.read_text()), []


def _clear_of_the_workpiece(summary: dict) -> list[str]:
    """The actual arm against the scene file's workpiece (the report's truth)."""
    bad = []
    if summary.get("collisions", 1) != 0:
        bad.append(f"collisions {summary.get('collisions')}")
    s_min = summary.get("S_actual_min")
    if s_min is None or not s_min > 0:
        bad.append(f"S of the actual arm min {s_min}")
    return bad


def check_no_frames_at_start(text: str, tmp: Path, result: dict) -> list[str]:
    """Still until the first usable frame (every command before it zero: the simulated arm's
    command log), then the run, clear of the workpiece throughout (the report's truth)."""
    bad = []
    t_first = _first_usable(text)
    if t_first is None:
        return ["no hold line for the first usable frame, or no line after it"]
    writes = [(float(t), float(v)) for t, kind, v in
              (line.split(",") for line in (tmp / "commands.csv").read_text().splitlines())
              if kind == "write"]
    before = [v for t, v in writes if t < t_first]
    result["writes_before_first_frame"] = len(before)
    result["qdot_max_before_first_frame"] = max(before, default=float("nan"))
    if len(before) < 0.8 * 100 * BLIND_S or not max(before) < STILL_RAD_S:
        bad.append(f"{len(before)} commands before the first usable frame, max "
                   f"{max(before, default=float('nan')):.4f} rad/s")
    summary, why = _report(tmp)
    if summary is None:
        return bad + why
    bad += _clear_of_the_workpiece(summary)
    lines = (tmp / "out" / "log.csv").read_text().splitlines()
    t_path = max((float(line.split(",")[0]) for line in lines[1:]), default=0.0)
    result["path_time_reached_s"] = t_path
    if t_path < 1.0:
        bad.append(f"the path did not go on after the first usable frame (t = {t_path:.2f} s)")
    return bad


def _first_usable(text: str) -> float | None:
    """The monotonic time the hold for the first usable frame ended: the next hold line's."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if "holding the arm still: waiting for the first usable camera frame" in line:
            for later in lines[i + 1:]:
                m = STAMP.search(later)
                if "waiting for the first usable camera frame" in later:
                    continue  # the same hold said again (the frame loop's and the status line)
                if m and ("holding the arm still" in later or "the arm may move" in later):
                    return float(m.group(1))
    return None


def check_no_crash(text: str, tmp: Path, result: dict) -> list[str]:
    """The camera thread is still inside read() when the daemon leaves: no segfault (-11)."""
    return ["segmentation fault"] if result["exit_code"] == -11 else []


def make_big_video(tmp: Path) -> list[str]:
    """An MJPG video of 8000 x 6000 frames (1.6 MB): each read() decodes for 0.5-1.5 s here."""
    import cv2

    video = tmp / "big.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 33, (8000, 6000))
    img = np.full((6000, 8000, 3), 128, np.uint8)
    cv2.rectangle(img, (1000, 1000), (5000, 4000), (40, 40, 40), -1)
    for _ in range(4):
        w.write(img)
    w.release()
    return ["camera.name=opencv_camera", f"camera.config={{source: {video}, loop: true}}"]


KINDS = {
    "no frames at start": dict(
        code=0, judge="run", config=CAMERA, duration=BLIND_S + 6.0, out=True,
        sets=["camera.config.drop_after_s=0", f"camera.config.drop_for_s={BLIND_S}"],
        check=check_no_frames_at_start),
    "a stalled camera read": dict(
        code=6, config=CAMERA, fault_at="ready", prepare=make_big_video, check=check_no_crash),
    "the workpiece moves onto the arm": dict(
        code=9, sets=["camera.config.shift_after_s=GRAB_DELAY", "camera.config.shift_m=[0.0, -0.6]"]),
}
