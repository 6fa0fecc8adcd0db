"""The Foxglove view's wire format: its topics and the JSON schemas of its JSON channels (the
telemetry's payloads, declared in :mod:`amsipd.schema.telemetry`), shared by the live server,
the MCAP recordings and the layout in ``config/foxglove/``.

Topics (the same in a live view and in an MCAP file)::

    /amsip/scene          foxglove.SceneUpdate   arms, object and bands, path, targets, points,
                                                 the tool frame (axes at the TCP; the desired)
    /amsip/joint_states   foxglove.JointStates   the actual arm: position (rad), velocity (rad/s)
    /amsip/joint_command  foxglove.JointStates   the command: velocity (rad/s); position: q_d(t*)
    /amsip/state          JSON                   the telemetry's payloads, one channel per topic
    /amsip/index          JSON                   (amsipd.schema.telemetry.PAYLOADS: every field,
    /amsip/optimizer      JSON                   its unit and meaning; docs/telemetry.md)
    /amsip/timing         JSON
    /amsip/status         JSON
    /amsip/job            JSON                   the running job (amsipd.schema.job.JobStatus)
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

from .telemetry import PAYLOADS, json_schema

PREFIX = "/amsip"
SCENE = f"{PREFIX}/scene"
JOINT_STATES = f"{PREFIX}/joint_states"
JOINT_COMMAND = f"{PREFIX}/joint_command"
STATE = f"{PREFIX}/state"
INDEX = f"{PREFIX}/index"
OPTIMIZER = f"{PREFIX}/optimizer"
TIMING = f"{PREFIX}/timing"
STATUS = f"{PREFIX}/status"
JOB = f"{PREFIX}/job"
LOG = f"{PREFIX}/log"
IMAGE = f"{PREFIX}/camera/image"
IMAGE_SURFACE = f"{PREFIX}/camera/surface"
CAMERA_FRAME = "camera"
WORLD_FRAME = "world"

# telemetry topic (amsipd.schema.telemetry.TOPICS) -> Foxglove JSON topic
JSON_TOPIC_OF = {"state": STATE, "index": INDEX, "optimizer": OPTIMIZER, "timing": TIMING, "status": STATUS,
                "job": JOB}
TELEMETRY_TOPIC_OF = {v: k for k, v in JSON_TOPIC_OF.items()}
# the JSON channels' schemas: the telemetry's declaration (no field it does not name)
JSON_SCHEMAS: dict[str, dict] = {JSON_TOPIC_OF[t]: json_schema(t) for t in PAYLOADS}
