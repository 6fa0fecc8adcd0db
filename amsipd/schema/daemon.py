"""The daemon's YAML (``amsipd run --config FILE [--set dotted.key=value ...]``).

Validated like the robot and scene files: unknown keys are errors and every problem is one line
``FILE: dotted.path: what is wrong (allowed: ...)``; a bad ``--set`` names itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from ..errors import ConfigError
from .job import JobsConfig
from .loading import parse_yaml, read_yaml, validate
from .robot_scene import ControlConfig, FieldProblem, GAConfig, Strict, Vec2, number, polygon_problem
from .network import ALLOWED_ENDPOINTS, ALLOWED_HOSTPORTS, endpoint_problem, hostport_problem


class DriverSection(Strict):
    """The arm's driver, found by name in the entry-point group ``amsipd.drivers``."""

    name: str = Field(description="the driver's entry point name (sim_arm, pa10_can, ...)")
    config: dict[str, Any] = Field({}, description="the driver's own options, checked by the "
                                   "driver (its README lists them)")


class MapSection(Strict):
    """The object map over the work plane (planar scenes): what the camera has seen."""

    origin_m: Vec2 = Field((-1.0, -0.5), description="the work-plane corner of cell [0, 0]")
    size_m: Vec2 = Field((4.5, 4.0), description="the map's extent on the work plane")
    cell_m: number(ge=0.001, le=0.1) = Field(0.005, description="the side of one cell")
    margin_m: number(ge=0.02, le=1) = Field(0.05, description="the distance field is exact this "
                                            "far beyond the bands")
    # The rest of the map counts as not free to the safety layer until the camera has seen it
    # (docs/camera.md, "Never seen is not free"); what the camera later sees in a declared
    # polygon still counts.
    known_free_m: list[Annotated[list[Vec2], Field(min_length=3, max_length=1000)]] = \
        Field(default=[], max_length=100, description="space the site knows to hold nothing (the "
              "work cell outside the workpiece's envelope), as work-plane polygons known from "
              "the start; the rest counts as not free to the safety layer until seen")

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

    name: str = Field("scene_camera", description="the camera driver's entry point name")
    calibration: str | None = Field(None, description="a calibration YAML of amsipd calibrate, "
                                    "relative to this file (null: the driver gives outlines)")
    lookahead_s: number(ge=0, le=600) = Field(5.0, description="the view's centre follows the "
                                              "hand this far ahead on the path")
    hold_s: number(gt=0, le=600) = Field(1.0, description="no usable frame this long: the map is "
                                         "held and the arm slows to a stop")
    path_from_camera: bool = Field(True, description="r_d(t) from the extracted surface (false: "
                                   "the scene's path)")
    uniform_level: number(ge=0, le=255) | None = Field(None, description="a frame with no edge "
                                                       "is object where darker than this level")
    map: MapSection = Field(MapSection(), description="the object map")


# The safety layer checks every command one control period ahead: below this rate a period is
# long enough for a body point to cross the clearance margin between two checks.
MIN_CONTROL_RATE_HZ = 50.0


class LoopSection(Strict):
    frame_rate_hz: number(ge=1, le=200) = Field(33.0, description="the master clock: "
                                                "perception, one GA generation, telemetry")
    control_rate_hz: number(ge=MIN_CONTROL_RATE_HZ, le=2000) = Field(
        100.0, description="the control loop's rate, at least the frame rate")
    optimizer_stale_s: number(gt=0, le=10) = Field(0.5, description="an optimizer result older "
                                                   "than this: the shape is held")
    state_stale_s: number(gt=0, le=1) = Field(0.1, description="an arm state older than this: "
                                              "the arm is stopped (exit 5)")
    stats_interval_s: number(gt=0, le=3600) = Field(10.0, description="how often the timing "
                                                    "summary is logged and sent as STATUS=")
    control_isolation: Literal["thread", "process"] = Field(
        "thread", description="process: the control loop and the driver in a child process "
        "sharing no interpreter lock with the rest (the shipped configs); thread: in the daemon")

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

    control_s: number(gt=0, le=2) = Field(0.2, description="the control loop (exit 7)")
    frames_s: number(gt=0, le=2) = Field(0.3, description="the frame loop (exit 7)")
    optimizer_s: number(gt=0, le=10) = Field(0.3, description="the optimizer, thread or process "
                                             "(exit 4)")
    camera_s: number(gt=0, le=10) = Field(0.3, description="the camera's grab() (exit 6)")
    telemetry_s: number(gt=0, le=10) = Field(0.4, description="the telemetry stage (exit 7)")
    start_timeout_s: number(gt=0, le=3600) = Field(120.0, description="the optimizer's child "
                                                   "loading its kernels before READY")


class TrackingSection(Strict):
    """How the daemon keeps the hand on the path: the servo model's feed-forward, the path clock
    that waits for the arm, and the path tolerance (ros2_control's goal tolerances)."""

    servo_time_constant_s: number(ge=0, le=1) = Field(0.0, description="the servo's first-order "
                                                      "lag, for the feed-forward (0: none)")
    servo_lead_gain: number(ge=0, le=1) = Field(1.0, description="the fraction of the deadbeat "
                                                "lead applied (1: deadbeat, 0: none)")
    corner_accel_m_s2: number(ge=0, le=100) = Field(
        0.0, description="the hand slows into each corner and at the path's ends with this "
        "acceleration (0: corners at full speed); the geometry is kept")
    corner_speed_fraction: number(gt=0, le=1) = Field(0.05, description="... down to this "
                                                      "fraction of the path speed")
    target_filter_s: number(ge=0, le=10) = Field(
        0.0, description="the optimizer's target q_d is followed through a first-order filter "
        "of this time constant, so that a new target is no velocity step (0: none)")
    slow_error_m: number(gt=0, le=1) = Field(0.002, description="tracking error where the path "
                                             "clock starts to slow")
    stop_error_m: number(gt=0, le=1) = Field(0.02, description="... where it stops; beyond it "
                                             "the arm is stopped (exit 8)")
    slow_error_deg: number(gt=0, le=180) = Field(
        1.0, description="the TCP's orientation error (the rotation angle to the desired one, "
        "the tool axis's angle for an axis task) where the path clock starts to slow; a position "
        "task has none")
    stop_error_deg: number(gt=0, le=180) = Field(10.0, description="... where it stops; beyond "
                                                 "it the arm is stopped (exit 8)")
    held_limit_s: number(gt=0, le=60) = Field(2.0, description="the clock stopped this long: the "
                                              "path tolerance fault (exit 8)")

    @model_validator(mode="after")
    def _ordered(self) -> "TrackingSection":
        if self.stop_error_m <= self.slow_error_m:
            raise FieldProblem("stop_error_m", f"{self.stop_error_m:g} m is not above slow_error_m "
                               f"{self.slow_error_m:g} m (allowed: > slow_error_m)")
        if self.stop_error_deg <= self.slow_error_deg:
            raise FieldProblem("stop_error_deg", f"{self.stop_error_deg:g} deg is not above "
                               f"slow_error_deg {self.slow_error_deg:g} deg (allowed: > "
                               "slow_error_deg)")
        return self


class OptimizerSection(Strict):
    isolation: Literal["thread", "process"] = Field(
        "thread", description="process: the GA and the planner in a child process, off the "
        "control loop's interpreter lock (the shipped configs)")
    ga: GAConfig | None = Field(None, description="overrides the scene's optimizer section")


class RealtimeSection(Strict):
    sched_fifo_priority: Annotated[int, Field(ge=0, le=99)] = Field(
        0, description="SCHED_FIFO for the control loop; the frame loop, viewing and telemetry "
        "threads run 1, 2 and 3 below (0: leave the scheduler alone)")
    mlockall: bool = Field(False, description="lock the daemon's memory (mlockall)")
    gc_freeze: bool = Field(True, description="one full garbage collection and gc.freeze() "
                            "before the loops start; only young generations after")
    switch_interval_s: number(gt=0, le=0.1) = Field(0.0005, description="the interpreter's "
                                                    "switch interval (sys.setswitchinterval)")


# rmw_zenohd, the router every ROS 2 host with rmw_zenoh runs, listens on port 7447 (on every
# interface: rmw_zenoh_cpp/config/DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5, "listen" endpoints
# "tcp/[::]:7447"), the same port as our own telemetry default: with ROS 2 on, the daemon
# connects to the router there and its own listen endpoint must be another port.
RMW_ZENOH_ROUTER = "tcp/127.0.0.1:7447"


class FoxgloveSection(Strict):
    """The live Foxglove view (foxglove-sdk's WebSocket server, docs/viewing.md)."""

    enabled: bool = Field(False, description="the live Foxglove WebSocket server")
    listen: str = Field("127.0.0.1:8765", description="HOST:PORT on the loopback (127.0.0.1, "
                        "localhost, [::1]; port 0: any free one)")
    backlog: Annotated[int, Field(ge=4, le=100000)] = Field(
        64, description="messages queued per viewer; a slow viewer loses the oldest")
    image_every_n_frames: Annotated[int, Field(ge=1, le=1000)] = Field(
        3, description="the camera image every n frames (3: 11 Hz)")
    image_width_px: Annotated[int, Field(ge=16, le=4096)] = Field(
        320, description="the image is downscaled to this width (JPEG)")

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

    path: str | None = Field(None, description="the daemon's own MCAP file (null: none)")
    compression: Literal["lz4", "none"] = Field("lz4", description="chunk compression (zstd is "
                                                "not offered: its chunk writes stalled up to 3 ms)")


class Ros2Section(Strict):
    """The daemon's ROS 2 topics (docs/viewing.md, ROS 2): over rmw_zenoh on a Zenoh session
    (backend zenoh, the project's wire code), or as an rclpy node on the RMW the environment
    names (backend rclpy: RMW_IMPLEMENTATION, Fast DDS when unset; the extra ros2-rclpy or a
    sourced ROS 2)."""

    enabled: bool = Field(False, description="publish ROS 2 topics (backend zenoh: needs "
                          "telemetry.enabled)")
    backend: Literal["zenoh", "rclpy"] = Field(
        "zenoh", description="zenoh: rmw_zenoh's wire form on a Zenoh session; rclpy: an rclpy "
        "node (RMW from RMW_IMPLEMENTATION, Fast DDS when unset)")
    domain_id: Annotated[int, Field(ge=0, le=232)] | None = Field(
        None, description="the ROS domain (null: the environment's ROS_DOMAIN_ID, 0 when unset)")
    discovery_range: Literal["localhost", "subnet", "off", "system_default"] | None = Field(
        "localhost", description="backend rclpy: ROS_AUTOMATIC_DISCOVERY_RANGE (null: the "
        "environment's; a set ROS_AUTOMATIC_DISCOVERY_RANGE wins either way)")
    node_name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = Field(
        "amsipd", description="the ROS node's name")
    router: str | None = Field(RMW_ZENOH_ROUTER, description="backend zenoh: the rmw_zenohd "
                               "router to connect to, on the loopback (null: none)")
    paths: bool = Field(True, description="take nav_msgs/msg/Path on /amsip/<robot>/path as "
                        "jobs (answers on /amsip/<robot>/job_state)")

    @field_validator("router")
    @classmethod
    def _loopback(cls, v: str | None) -> str | None:
        why = None if v is None else endpoint_problem(v, listen=False)
        if why is not None:
            raise ValueError(f"{why}: telemetry stays on the loopback (allowed: {ALLOWED_ENDPOINTS})")
        return v


class TelemetrySection(Strict):
    """The Zenoh telemetry and the viewing beside it (docs/viewing.md)."""

    enabled: bool = Field(True, description="the Zenoh session: telemetry, liveliness token, "
                          "config queryable")
    mode: Literal["peer", "client"] = Field("peer", description="the Zenoh session's mode")
    listen: list[str] = Field(["tcp/127.0.0.1:7447"], description="endpoints to listen on, "
                              "tcp/ on the loopback only")
    connect: list[str] = Field([], description="endpoints to connect to, on the loopback only")
    every_n_frames: Annotated[int, Field(ge=1, le=1000)] = Field(
        1, description="publish every n-th frame")
    foxglove: FoxgloveSection = Field(FoxgloveSection(), description="the live Foxglove view")
    mcap: McapSection = Field(McapSection(), description="the daemon's MCAP recording")
    ros2: Ros2Section = Field(Ros2Section(), description="ROS 2 topics: over rmw_zenoh or rclpy")

    @model_validator(mode="after")
    def _ros2_fits(self) -> "TelemetrySection":
        if not self.ros2.enabled or self.ros2.backend == "rclpy":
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
    robot_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]+$")] = Field(
        description="the robot's id: telemetry keys amsip/<robot_id>/..., the unit's instance")
    scene: str = Field(description="a scene name (config/scenes/NAME.yaml) or a path")
    driver: DriverSection = Field(description="the arm's driver")
    camera: CameraSection = Field(CameraSection(), description="the camera and the object map")
    control: ControlConfig | None = Field(None, description="overrides the scene's control "
                                          "section")
    loop: LoopSection = Field(LoopSection(), description="the clocks and the stale limits")
    supervisor: SupervisorSection = Field(SupervisorSection(), description="each part's bound "
                                          "for showing life")
    tracking: TrackingSection = Field(TrackingSection(), description="keeping the hand on the "
                                      "path: feed-forward, path clock, path tolerance")
    optimizer: OptimizerSection = Field(OptimizerSection(), description="where the GA runs and "
                                        "its parameters")
    realtime: RealtimeSection = Field(RealtimeSection(), description="scheduling and memory "
                                      "measures")
    telemetry: TelemetrySection = Field(TelemetrySection(), description="Zenoh telemetry, "
                                        "Foxglove, MCAP and ROS 2")
    jobs: JobsConfig = Field(JobsConfig(), description="jobs submitted while the daemon runs: "
                             "the queue and the approach to each path's start")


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
