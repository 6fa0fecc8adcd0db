"""The daemon's YAML (``amsipd run --config FILE [--set dotted.key=value ...]``).

Validated like the robot and scene files: unknown keys are errors and every problem is one line
``FILE: dotted.path: what is wrong (allowed: ...)``; a bad ``--set`` names itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, field_validator

from ..errors import ConfigError
from .loading import read_yaml, validate
from .models import ControlConfig, GAConfig, Strict
from .network import ALLOWED_ENDPOINTS, endpoint_problem


class DriverSection(Strict):
    name: str
    config: dict[str, Any] = {}


class LoopSection(Strict):
    frame_rate_hz: Annotated[float, Field(gt=0, le=1000)] = 33.0
    control_rate_hz: Annotated[float, Field(gt=0, le=2000)] = 100.0
    optimizer_stale_s: Annotated[float, Field(gt=0)] = 0.5  # older: hold the shape
    state_stale_s: Annotated[float, Field(gt=0)] = 0.1  # older arm state: stop the arm
    stats_interval_s: Annotated[float, Field(gt=0)] = 10.0


class OptimizerSection(Strict):
    isolation: Literal["thread", "process"] = "thread"
    ga: GAConfig | None = None  # overrides the scene's optimizer section


class RealtimeSection(Strict):
    sched_fifo_priority: Annotated[int, Field(ge=0, le=99)] = 0  # 0: leave the scheduler alone
    mlockall: bool = False
    gc_freeze: bool = True
    switch_interval_s: Annotated[float, Field(gt=0, le=0.1)] = 0.0005


class TelemetrySection(Strict):
    enabled: bool = True
    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = ["tcp/127.0.0.1:7447"]
    connect: list[str] = []
    every_n_frames: Annotated[int, Field(ge=1, le=1000)] = 1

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
    camera: DriverSection = DriverSection(name="scene_camera")
    control: ControlConfig | None = None  # overrides the scene's control section
    loop: LoopSection = LoopSection()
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
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError([f"--set {item}: {key}: value is not YAML (allowed: a number, "
                               f"string, list or mapping)"]) from None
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
