"""Find driver classes by name: the entry-point group ``amsipd.drivers`` (as python-can's
``can.interface``), with :data:`BUILTIN` as a fallback for the drivers shipped in this tree.

The fallback keeps a source checkout working when the installed metadata is stale (the package
was installed before an entry point was added) or absent; an installed entry point of the same
name wins.
"""

from __future__ import annotations

import importlib
import importlib.metadata

from .arm import DriverConfigError

GROUP = "amsipd.drivers"

BUILTIN: dict[str, str] = {
    "pa10_sim": "drivers.pa10_sim:SimArm",
    "scene_camera": "drivers.pa10_sim:SceneCamera",
}


def _entry_points() -> dict:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=GROUP)}


def available() -> dict[str, str]:
    """Every driver name and its ``module:Class`` reference, sorted by name."""
    found = dict(BUILTIN)
    found.update({name: ep.value for name, ep in _entry_points().items()})
    return dict(sorted(found.items()))


def load_driver(name: str, kind: type) -> type:
    """The driver class registered as ``name``, which must subclass ``kind`` (ArmDriver or
    CameraDriver).

    Returns: the class (not an instance).
    Raises: DriverConfigError for an unknown name (listing the available ones), a reference that
    does not import, or a class of the wrong kind.
    """
    eps = _entry_points()
    ref = eps[name].value if name in eps else BUILTIN.get(name)
    if ref is None:
        raise DriverConfigError(
            f"driver {name!r}", "unknown driver name", f"allowed: {', '.join(available())}"
        )
    try:
        if name in eps:
            obj = eps[name].load()
        else:
            module, _, attr = ref.partition(":")
            obj = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise DriverConfigError(
            f"driver {name!r}", f"{ref} does not load: {type(e).__name__}: {e}",
            "reinstall amsipd (pip install -e .) or fix the entry point",
        ) from e
    if not (isinstance(obj, type) and issubclass(obj, kind)):
        raise DriverConfigError(
            f"driver {name!r}", f"{ref} is not a subclass of {kind.__name__}",
            f"allowed: the name of a {kind.__name__} from {', '.join(available())}",
        )
    return obj
