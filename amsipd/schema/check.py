"""``amsipd check-config``: the problems of robot, scene and daemon files, one line each."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .daemon import DaemonConfig
from .loading import load_robot, load_scene, read_yaml, validate

SCENE_KEYS = {"robot", "object", "potential", "path", "preview_s"}
ROBOT_KEYS = {"kind", "joints", "links_m", "dh", "urdf", "amsi_points", "specified_points"}


def check_file(path: Path | str) -> list[str]:
    """Problems of one configuration file (robot or scene, told apart by their keys); [] if valid."""
    path = Path(path)
    try:
        data = read_yaml(path)
        if "driver" in data:
            cfg = validate(DaemonConfig, data, path)
            load_scene(cfg.scene)
        elif SCENE_KEYS & data.keys():
            load_scene(str(path))
        elif ROBOT_KEYS & data.keys():
            load_robot(path)  # a urdf robot's URDF too
        else:
            return [
                f"{path}: <document>: not a robot, scene or daemon file (allowed: a robot with "
                f"kind and joints, a scene with robot, object, potential, path, preview_s, a "
                f"daemon configuration with robot_id, scene, driver)"
            ]
    except ConfigError as e:
        return e.problems
    return []




def is_daemon_file(path: Path | str) -> bool:
    """Whether a (readable) configuration file is a daemon configuration."""
    return "driver" in read_yaml(Path(path))


def scene_of(path: Path | str) -> str | None:
    """The scene a valid scene or daemon file names (a path or a name), None for a robot file."""
    data = read_yaml(Path(path))
    if "driver" in data:
        return validate(DaemonConfig, data, path).scene
    if SCENE_KEYS & data.keys():
        return str(path)
    return None
