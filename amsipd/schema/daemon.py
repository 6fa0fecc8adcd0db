"""The daemon's YAML (``amsipd run --config FILE [--set dotted.key=value ...]``).

Validated like the robot and scene files: unknown keys are errors and every problem is one line
``FILE: dotted.path: what is wrong (allowed: ...)``; a bad ``--set`` names itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from ..errors import ConfigError
from .loading import parse_yaml, read_yaml, validate
from .models import ControlConfig, FieldProblem, GAConfig, Strict, Vec2, number, polygon_problem
from .network import ALLOWED_ENDPOINTS, ALLOWED_HOSTPORTS, endpoint_problem, hostport_problem


class DriverSection(Strict):
    name: str
    config: dict[str, Any] = {}


class MapSection(Strict):
    """The object map over the work plane (planar scenes): what the camera has seen."""

    origin_m: Vec2 = (-1.0, -0.5)  # the work-plane corner of cell [0, 0]
    size_m: Vec2 = (4.5, 4.0)
    cell_m: number(ge=0.001, le=0.1) = 0.005
    margin_m: number(ge=0.02, le=1) = 0.05  # the distance field is exact this far beyond the bands
    # space the site knows to hold nothing (the arm's work cell outside the workpiece's
    # envelope), as work-plane polygons (m): known from the start. The rest of the map counts as
    # not free to the safety layer until the camera has seen it (docs: camera, "Never seen is
    # not free"); what the camera later sees in a declared polygon still counts.
    known_free_m: list[Annotated[list[Vec2], Field(min_length=3, max_length=1000)]] = \
        Field(default=[], max_length=100)

    @field_validator("known_free_m")
    @classmethod
    def _simple(cls, v):
        for i, poly in enumerate(v):
            why = polygon_problem(poly)
            if why is not None:
                raise ValueError(f"polygon {i}: {why} (allowed: simple polygons of work-plane m)")
        return v


class CameraSection(DriverSection):
    """The camera: its driver, and how the daemon reads its frames. With ``calibration`` (a
    YAML file of ``amsipd calibrate``, relative to this file) the camera gives images and the
    daemon extracts the surface, keeps the object map and takes the hand path from the surface;
    without, the driver gives outlines (the scene camera)."""

    name: str = "scene_camera"
    calibration: str | None = None
    lookahead_s: number(ge=0, le=600) = 5.0  # the view's centre follows the hand this far ahead
    hold_s: number(gt=0, le=600) = 1.0  # no usable frame this long: the arm slows to a stop
    path_from_camera: bool = True  # r_d(t) from the extracted surface (False: the scene's path)
    uniform_level: number(ge=0, le=255) | None = None  # a frame with no edge: object below it
    map: MapSection = MapSection()


# The safety layer checks every command one control period ahead: below this rate a period is
# long enough for a body point to cross the clearance margin between two checks.
MIN_CONTROL_RATE_HZ = 50.0


class LoopSection(Strict):
    frame_rate_hz: number(ge=1, le=200) = 33.0
    control_rate_hz: number(ge=MIN_CONTROL_RATE_HZ, le=2000) = 100.0
    optimizer_stale_s: number(gt=0, le=10) = 0.5  # older optimizer result: hold the shape
    state_stale_s: number(gt=0, le=1) = 0.1  # older arm state: stop the arm
    stats_interval_s: number(gt=0, le=3600) = 10.0
    # process: the control loop and the driver in a child process that shares no interpreter
    # lock with the frame loop, perception, telemetry and the viewing (the shipped configs);
    # thread: in the daemon (the tests that read the driver's record)
    control_isolation: Literal["thread", "process"] = "thread"

    @model_validator(mode="after")
    def _consistent(self) -> "LoopSection":
        if self.control_rate_hz < self.frame_rate_hz:
            raise FieldProblem("control_rate_hz", f"{self.control_rate_hz:g} Hz is below the frame "
                               f"rate {self.frame_rate_hz:g} Hz (allowed: >= frame_rate_hz)")
        if self.state_stale_s < 2.0 / self.control_rate_hz:
            raise FieldProblem("state_stale_s", f"{self.state_stale_s:g} s is under two control "
                               f"periods (allowed: >= {2.0 / self.control_rate_hz:g} s)")
        return self


class SupervisorSection(Strict):
    """How long each part may show no life before the daemon stops the arm and exits (s)."""

    control_s: number(gt=0, le=2) = 0.2
    frames_s: number(gt=0, le=2) = 0.3
    optimizer_s: number(gt=0, le=10) = 0.3
    camera_s: number(gt=0, le=10) = 0.3
    telemetry_s: number(gt=0, le=10) = 0.4
    start_timeout_s: number(gt=0, le=3600) = 120.0  # the optimizer loading its kernels


class TrackingSection(Strict):
    """How the daemon keeps the hand on the path: the servo model's feed-forward, the path clock
    that waits for the arm, and the path tolerance (ros2_control's goal tolerances)."""

    servo_time_constant_s: number(ge=0, le=1) = 0.0  # the servo's first-order lag (0: none)
    servo_lead_gain: number(ge=0, le=1) = 1.0  # of the deadbeat lead (1: deadbeat, 0: none)
    # the hand slows into each corner of the path and at its ends with this acceleration, to
    # corner_speed_fraction of the path speed (0: corners at full speed); the geometry is kept
    corner_accel_m_s2: number(ge=0, le=100) = 0.0
    corner_speed_fraction: number(gt=0, le=1) = 0.05
    # the optimizer's target q_d is followed through a first-order filter of this time constant,
    # so that a new target is no joint-velocity step for the servo (0: no filter)
    target_filter_s: number(ge=0, le=10) = 0.0
    slow_error_m: number(gt=0, le=1) = 0.002  # tracking error where the path clock starts to slow
    stop_error_m: number(gt=0, le=1) = 0.02  # ... where it stops; beyond it the arm is stopped
    held_limit_s: number(gt=0, le=60) = 2.0  # the clock stopped this long: the path tolerance fault

    @model_validator(mode="after")
    def _ordered(self) -> "TrackingSection":
        if self.stop_error_m <= self.slow_error_m:
            raise FieldProblem("stop_error_m", f"{self.stop_error_m:g} m is not above slow_error_m "
                               f"{self.slow_error_m:g} m (allowed: > slow_error_m)")
        return self


class OptimizerSection(Strict):
    isolation: Literal["thread", "process"] = "thread"
    ga: GAConfig | None = None  # overrides the scene's optimizer section


class RealtimeSection(Strict):
    sched_fifo_priority: Annotated[int, Field(ge=0, le=99)] = 0  # 0: leave the scheduler alone
    mlockall: bool = False
    gc_freeze: bool = True
    switch_interval_s: number(gt=0, le=0.1) = 0.0005


# rmw_zenohd, the router every ROS 2 host with rmw_zenoh runs, listens on port 7447 (on every
# interface: rmw_zenoh_cpp/config/DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5, "listen" endpoints
# "tcp/[::]:7447"), the same port as our own telemetry default: with ROS 2 on, the daemon
# connects to the router there and its own listen endpoint must be another port.
RMW_ZENOH_ROUTER = "tcp/127.0.0.1:7447"


class FoxgloveSection(Strict):
    """The live Foxglove view (foxglove-sdk's WebSocket server, README "Foxglove, MCAP and ROS 2")."""

    enabled: bool = False
    listen: str = "127.0.0.1:8765"  # HOST:PORT on the loopback (port 0: any free one)
    backlog: Annotated[int, Field(ge=4, le=100000)] = 64  # per viewer; the oldest are dropped
    image_every_n_frames: Annotated[int, Field(ge=1, le=1000)] = 3  # the camera image at 11 Hz
    image_width_px: Annotated[int, Field(ge=16, le=4096)] = 320  # downscaled to this width

    @field_validator("listen")
    @classmethod
    def _loopback(cls, v: str) -> str:
        why = hostport_problem(v)
        if why is not None:
            raise ValueError(f"{why}: the viewer stays on the loopback (allowed: {ALLOWED_HOSTPORTS})")
        return v


class McapSection(Strict):
    """The daemon's own MCAP recording of the Foxglove channels (``amsipd run --out DIR`` sets
    ``path`` to ``DIR/run.mcap``)."""

    path: str | None = None
    compression: Literal["lz4", "none"] = "lz4"  # zstd chunk writes stalled up to 3 ms


class Ros2Section(Strict):
    """ROS 2 topics over rmw_zenoh on the daemon's own Zenoh session."""

    enabled: bool = False
    domain_id: Annotated[int, Field(ge=0, le=232)] = 0
    node_name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = "amsipd"
    router: str | None = RMW_ZENOH_ROUTER  # rmw_zenohd to connect to (null: none)

    @field_validator("router")
    @classmethod
    def _loopback(cls, v: str | None) -> str | None:
        why = None if v is None else endpoint_problem(v, listen=False)
        if why is not None:
            raise ValueError(f"{why}: telemetry stays on the loopback (allowed: {ALLOWED_ENDPOINTS})")
        return v


class TelemetrySection(Strict):
    enabled: bool = True
    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = ["tcp/127.0.0.1:7447"]
    connect: list[str] = []
    every_n_frames: Annotated[int, Field(ge=1, le=1000)] = 1
    foxglove: FoxgloveSection = FoxgloveSection()
    mcap: McapSection = McapSection()
    ros2: Ros2Section = Ros2Section()

    @model_validator(mode="after")
    def _ros2_fits(self) -> "TelemetrySection":
        if not self.ros2.enabled:
            return self
        if not self.enabled:
            raise FieldProblem("ros2.enabled", "ROS 2 publishes on the daemon's Zenoh session, "
                               "which telemetry.enabled = false turns off (allowed: false, or "
                               "telemetry.enabled = true)")
        router = self.ros2.router
        port = None if router is None else router.rsplit(":", 1)[1]
        for i, e in enumerate(self.listen):
            if port is not None and e.rsplit(":", 1)[1] == port:
                raise FieldProblem(f"listen.{i}", f"{e!r} takes the port of rmw_zenohd "
                                   f"(telemetry.ros2.router {router}), which the daemon connects "
                                   f"to with ROS 2 on (allowed: another port, e.g. "
                                   f"tcp/127.0.0.1:7448)")
        return self

    @field_validator("listen", "connect")
    @classmethod
    def _loopback(cls, v: list[str], info) -> list[str]:
        for e in v:
            why = endpoint_problem(e, listen=info.field_name == "listen")
            if why is not None:
                raise ValueError(f"{why}: telemetry stays on the loopback (allowed: "
                                 f"{ALLOWED_ENDPOINTS})")
        return v


class DaemonConfig(Strict):
    robot_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]+$")]
    scene: str
    driver: DriverSection
    camera: CameraSection = CameraSection()
    control: ControlConfig | None = None  # overrides the scene's control section
    loop: LoopSection = LoopSection()
    supervisor: SupervisorSection = SupervisorSection()
    tracking: TrackingSection = TrackingSection()
    optimizer: OptimizerSection = OptimizerSection()
    realtime: RealtimeSection = RealtimeSection()
    telemetry: TelemetrySection = TelemetrySection()


# fields that SIGHUP may change while the arm moves; everything else needs a restart
LIVE_FIELDS = ("control", "optimizer.ga", "telemetry.every_n_frames", "loop.stats_interval_s")


def apply_sets(data: dict, sets: list[str]) -> dict:
    """Apply ``dotted.key=value`` overrides (values parsed as YAML) to a config mapping."""
    for item in sets:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError([f"--set {item}: <argument>: not dotted.key=value "
                               f"(allowed: e.g. --set loop.control_rate_hz=500)"])
        try:
            value = parse_yaml(raw, f"--set {item}")
        except ConfigError:
            raise ConfigError([f"--set {item}: {key}: value is not YAML within the limits "
                               f"(allowed: a number, string, list or mapping)"]) from None
        node = data
        parts = key.split(".")
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError([f"--set {item}: {key}: {p} is not a section (allowed: a "
                                   f"dotted path into the mapping)"])
            node = nxt
        node[parts[-1]] = value
    return data


def load_daemon_config(path: str | Path, sets: list[str] | None = None) -> DaemonConfig:
    """Read, override and validate; a problem raises ConfigError naming the file or the --set."""
    path = Path(path)
    data = apply_sets(read_yaml(path), sets or [])
    label = f"{path} (with --set {' '.join(sets)})" if sets else path
    return validate(DaemonConfig, data, label)
