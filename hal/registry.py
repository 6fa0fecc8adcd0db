"""Find driver classes by name through the entry-point group ``amsipd.drivers`` (as python-can
finds its interfaces through ``can.interface``). The HAL names no driver itself: a driver exists
for the daemon once its package declares the entry point and is installed."""

from __future__ import annotations

import importlib.metadata

from .faults import DriverConfigError

GROUP = "amsipd.drivers"
REINSTALL = "reinstall the package that provides it (pip install -e . in a checkout of amsipd)"


def _entry_points() -> dict:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=GROUP)}


def available() -> dict[str, str]:
    """Every installed driver name and its ``module:Class`` reference, sorted by name."""
    return dict(sorted((name, ep.value) for name, ep in _entry_points().items()))


def load_driver(name: str, kind: type) -> type:
    """The driver class registered as ``name``, which must subclass ``kind`` (ArmDriver or
    CameraDriver).

    Returns: the class (not an instance).
    Raises: DriverConfigError for an unknown name (listing the available ones), a reference that
    does not import, or a class of the wrong kind.
    """
    eps = _entry_points()
    if name not in eps:
        names = ", ".join(sorted(eps)) or f"none installed in the entry-point group {GROUP}"
        raise DriverConfigError(f"driver {name!r}", "unknown driver name",
                                f"allowed: {names}; for a new driver, {REINSTALL}")
    ref = eps[name].value
    try:
        obj = eps[name].load()
    except (ImportError, AttributeError) as e:
        extras = list(getattr(eps[name], "extras", []))  # the entry point's [extra]: what it needs
        dist = getattr(eps[name].dist, "name", None) or "amsipd"
        fix = (f"install its extra: pip install '{dist}[{','.join(extras)}]'" if extras
               else REINSTALL)
        raise DriverConfigError(f"driver {name!r}", f"{ref} does not load: {type(e).__name__}: {e}",
                                fix) from e
    if not (isinstance(obj, type) and issubclass(obj, kind)):
        raise DriverConfigError(f"driver {name!r}", f"{ref} is not a subclass of {kind.__name__}",
                                f"allowed: the name of a {kind.__name__} from {', '.join(sorted(eps))}")
    return obj
