"""The global references S_max per scene and frame, computed once and kept on disk.

A reference is :func:`amsipd.offline.simulate.reference_S_max`: the global exploration at the
frame's preview point, the expensive part of a trial (a 361 x 361 x 2 grid on a planar arm,
20,000 projected starts on a chain). It depends on the scene's geometry, its robot, the
exploration's size, the seed of a chain's random starts and the code that computes it, and on
nothing a trial changes (the ``optimizer`` and ``control`` blocks). The cache file of one such
combination is named by a hash of all of them (:func:`reference_key`); a change to any of them,
a line of amsipd/core included, starts a new file.

Only the study's own process writes the cache (each file replaced whole, never appended), so a
study killed mid-way leaves either the old file or the new one.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numba
import numpy as np

from ...core.world import World
from ..simulate import FRAME_RATE_HZ

PACKAGE = Path(__file__).resolve().parents[2]  # amsipd/
# what S_max is computed by: the numeric core, the simulator's reference_S_max, this file
CODE = ("core", "offline/simulate.py", "offline/tune/cache.py")


def code_hash(root: Path = PACKAGE, parts=CODE) -> str:
    """16 hex digits of a hash over the code that computes a reference (every file of
    ``parts`` under ``root``) and numpy's and numba's versions."""
    h = hashlib.sha256(f"numpy {np.__version__} numba {numba.__version__}".encode())
    for part in parts:
        p = root / part
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def reference_doc(world: World, grid: int, seed: int) -> dict:
    """What a reference depends on, as a JSON-able document: the scene but for its name,
    ``optimizer`` and ``control``; its robot (and a urdf robot's URDF file); the exploration's
    size, the seed (chains only: a planar grid has no randomness), the frame rate, the code."""
    cfg = world.config
    robot = cfg.robot
    doc = {
        "scene": cfg.scene.model_dump(mode="json", exclude={"name", "optimizer", "control"}),
        "robot": robot.model_dump(mode="json"),
        "grid": int(grid),
        "seed": None if world.arm.kind == "planar" else int(seed),
        "frame_rate_hz": FRAME_RATE_HZ,
        "code": code_hash(),
    }
    if robot.kind == "urdf":
        doc["urdf_sha256"] = hashlib.sha256((cfg.robot_file.parent / robot.urdf).read_bytes()).hexdigest()
    return doc


def reference_key(doc: dict) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]


class ReferenceCache:
    """A directory of cache files, ``<key>.json``: the document the key was made of and S_max
    per frame index."""

    def __init__(self, root: Path):
        self.root = Path(root)

    def path(self, key: str) -> Path:
        return self.root / f"{key}.json"

    def load(self, key: str) -> dict[int, float]:
        """S_max by frame index; {} when there is no file (or an unreadable one: it is computed
        again and replaced)."""
        try:
            data = json.loads(self.path(key).read_text())
            return {int(f): float(v) for f, v in data["S_max"].items()}
        except (OSError, ValueError, KeyError, TypeError):
            return {}

    def store(self, key: str, doc: dict, values: dict[int, float]) -> None:
        """Add ``values`` to the file of ``key`` (written to a temporary file, then renamed)."""
        merged = self.load(key) | {int(f): float(v) for f, v in values.items()}
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = self.path(key).with_suffix(f".tmp{os.getpid()}")
        body = {"doc": doc, "S_max": {str(f): merged[f] for f in sorted(merged)}}
        tmp.write_text(json.dumps(body, indent=0) + "\n")  # floats as repr: they read back exactly
        os.replace(tmp, self.path(key))


def default_root(environ=os.environ) -> Path:
    """``$XDG_CACHE_HOME/amsipd/references`` (``~/.cache``)."""
    xdg = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "amsipd" / "references"
