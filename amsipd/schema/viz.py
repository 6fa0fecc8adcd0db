"""The Foxglove view's wire format: its topics and the JSON schemas of its JSON channels (the
index, optimizer, timing and status payloads of :mod:`amsipd.runtime.payloads`), shared by the
live server, the MCAP recordings and the layout in ``config/foxglove/``.

Topics (the same in a live view and in an MCAP file)::

    /amsip/scene          foxglove.SceneUpdate   arms, object and bands, path, targets, points
    /amsip/joint_states   foxglove.JointStates   the actual arm: position (rad), velocity (rad/s)
    /amsip/joint_command  foxglove.JointStates   the command: velocity (rad/s); position: q_d(t*)
    /amsip/state          JSON                   t, q, qdot, command, hand, hand_desired
    /amsip/index          JSON                   E, U, S of the actual and the imaginary arm
    /amsip/optimizer      JSON                   generation, best, mean, q_target, eval_time_s
    /amsip/timing         JSON                   lateness and overruns of both loops
    /amsip/status         JSON                   lifecycle, faults, message
    /amsip/log            foxglove.Log           the daemon's log lines
    /amsip/camera/image   foxglove.CompressedImage  the frame the camera thread grabbed (JPEG,
                                                 downscaled, throttled)
    /amsip/camera/surface foxglove.ImageAnnotations the extracted surface drawn on that image

The JSON channels carry the Zenoh telemetry's payloads as they are (with its ``schema``,
``robot_id``, ``zid`` and ``seq`` stamp), so that an MCAP file and a JSONL recording give the
same figures (``amsipd plot``).

Band codes of specified points: 0 inside the object, k = 1..nk in band u_k (eqs. 9-10), nk + 1
beyond the bands (:func:`amsipd.core.bands.band_code`).
"""

from __future__ import annotations

PREFIX = "/amsip"
SCENE = f"{PREFIX}/scene"
JOINT_STATES = f"{PREFIX}/joint_states"
JOINT_COMMAND = f"{PREFIX}/joint_command"
STATE = f"{PREFIX}/state"
INDEX = f"{PREFIX}/index"
OPTIMIZER = f"{PREFIX}/optimizer"
TIMING = f"{PREFIX}/timing"
STATUS = f"{PREFIX}/status"
LOG = f"{PREFIX}/log"
IMAGE = f"{PREFIX}/camera/image"
IMAGE_SURFACE = f"{PREFIX}/camera/surface"
CAMERA_FRAME = "camera"
WORLD_FRAME = "world"

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_STAMP = {"t": {"type": "number", "description": "controller clock (s)"},
          "schema": {"type": "string"}, "robot_id": {"type": "string"}, "seq": _INT}
_EUS = {"type": "object", "properties": {"E": _NUM, "U": _NUM, "S": _NUM}}
_LOOP = {"type": "object", "properties": {
    "cycles": _INT, "overruns": _INT, "lateness_p50_s": _NUM, "lateness_p99_s": _NUM,
    "lateness_max_s": _NUM, "work_p50_s": _NUM, "work_p99_s": _NUM, "work_max_s": _NUM}}


def _schema(title: str, description: str, props: dict, required: tuple[str, ...]) -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, "type": "object", "properties": {**_STAMP, **props},
            "required": list(required)}


_VEC = {"type": "array", "items": _NUM}
JSON_SCHEMAS: dict[str, dict] = {
    STATE: _schema("amsipd.state", "The actual arm: q (rad), qdot (rad/s), the command (rad/s), "
                   "the hand and the desired hand r_d(t) (m)", {
        "q": _VEC, "qdot": _VEC, "command": _VEC, "hand": _VEC, "hand_desired": _VEC,
        "held": {"type": "boolean"}}, ("t", "q")),
    INDEX: _schema("amsipd.index", "AMSIP E, U and S = E + U (eqs. 6-18) of the actual arm and of "
                   "the imaginary arm at t*", {"actual": _EUS, "imaginary": _EUS},
                   ("t", "actual")),
    OPTIMIZER: _schema("amsipd.optimizer", "The 1-step GA's last generation at t*", {
        "generation": _INT, "best": _NUM, "mean": _NUM, "reachable": _NUM_OR_NULL,
        "q_target": {"type": "array", "items": _NUM, "description": "q_d(t*) (rad)"},
        "eval_time_s": _NUM, "workpiece_version": _INT}, ("t", "generation", "best")),
    TIMING: _schema("amsipd.timing", "Lateness (s) and overruns of the frame loop, with 2 s "
                    "summaries of both loops", {
        "period_s": _NUM, "lateness_s": _NUM, "lateness_p99_s": _NUM, "lateness_max_s": _NUM,
        "overruns": _INT,
        "stage_s": {"type": "object", "properties": {"frame_work": _NUM,
                                                     "optimizer": _NUM_OR_NULL,
                                                     "control_work_p99": _NUM}},
        "control": _LOOP, "frame": _LOOP}, ("t", "lateness_s")),
    STATUS: _schema("amsipd.status", "Lifecycle, faults and what the daemon is doing", {
        "lifecycle": {"type": "string"}, "faults": {"type": "array", "items": {"type": "string"}},
        "message": {"type": "string"}, "gains": {"type": "object"}, "workpiece_version": _INT},
        ("t", "lifecycle")),
}

# telemetry topic (amsipd.schema.telemetry.TOPICS) -> Foxglove JSON topic
JSON_TOPIC_OF = {"state": STATE, "index": INDEX, "optimizer": OPTIMIZER, "timing": TIMING, "status": STATUS}
TELEMETRY_TOPIC_OF = {v: k for k, v in JSON_TOPIC_OF.items()}
