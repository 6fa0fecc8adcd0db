"""The driver conformance suite: one set of checks written against the HAL's contracts, run over
every installed driver (the ``amsipd.drivers`` entry points), as python-can's back-to-back tests
run one test body per interface. A new driver's author runs it before anything else::

    python -m hal.testing            # every installed driver, one line each; exit 0 when all pass
    python -m hal.testing my_arm -v  # one driver, one line per check

An arm driver is held to the arm contract (:mod:`hal.testing.arm`: the lifecycle order, zeros
at the device at deactivate, at shutdown and at every fault, a stale state, a command over the
velocity limit, a non-finite state, the device's own fault, an unknown config key); a camera driver to the camera
contract's subset (:mod:`hal.testing.camera`).

**What a driver supplies**: a way to run it without hardware, a *rig*. The driver class names
its rig factory in the class attribute ``conformance`` (``"package.module:function"``, imported
only when the suite runs, or the callable itself); the factory takes a scratch directory
(:class:`pathlib.Path`, removed afterwards) and returns the rig: a simulated device, a loopback
bus or a stand-in robot in this process. What an arm rig and a camera rig are is written in
:class:`hal.testing.arm.ArmRig` and :class:`hal.testing.camera.CameraRig`.

Standard library and numpy only, like the rest of the HAL (the import contract forbids pytest
here): the suite has its own small runner, so that it runs wherever a driver is installed, and
pytest calls it (``tests/drivers/test_conformance.py``) as any other function. Nothing of a
driver is imported before :func:`check` runs.
"""

from __future__ import annotations

import importlib
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..arm import ArmDriver
from ..camera import CameraDriver
from ..faults import HalError
from ..registry import available, load_driver
from ..text import one_line


class Failed(AssertionError):
    """A check's verdict: the driver does not do what the contract says (the message says what
    it did and what it should do)."""


@dataclass(frozen=True)
class Outcome:
    """One check on one driver: ``ok``, and what was seen (why it failed, or a note)."""

    check: str
    ok: bool
    text: str = ""
    seconds: float = 0.0


@dataclass
class Report:
    """Every check on one driver; ``skipped`` says why none ran (it does not load)."""

    driver: str
    kind: str = "?"
    outcomes: list[Outcome] = field(default_factory=list)
    skipped: str | None = None

    @property
    def ok(self) -> bool:
        """Every check passed (and at least one ran)."""
        return self.skipped is None and bool(self.outcomes) and all(o.ok for o in self.outcomes)

    @property
    def failed(self) -> list[Outcome]:
        return [o for o in self.outcomes if not o.ok]

    def line(self) -> str:
        """One line: the driver, pass/FAIL/skip, the checks passed, the first failure."""
        if self.skipped is not None:
            return f"{self.driver:<16} skip  {self.skipped}"
        n, bad = len(self.outcomes), self.failed
        took = sum(o.seconds for o in self.outcomes)
        head = (f"{self.driver:<16} {'pass' if self.ok else 'FAIL'}  {self.kind} {n - len(bad)}/{n} "
                f"checks {took:.1f} s")
        return head if not bad else f"{head}; {bad[0].check}: {bad[0].text}"


def check_names(kind: str) -> tuple[str, ...]:
    """The checks of ``kind`` ("arm" or "camera"), in the order they run."""
    return tuple(_checks(kind))


def check(driver: str | type, only: Sequence[str] | None = None, name: str | None = None,
          rig: Callable | None = None) -> Report:
    """Run the suite on ``driver``: an installed driver's name, or a driver class (one not
    registered, such as a subclass under test).

    ``only`` the checks to run (default every one of its kind); ``name`` the report's label;
    ``rig`` a rig factory instead of the class's ``conformance``. A driver that does not load
    (its extra is not installed) is reported skipped; a driver without a rig fails.
    """
    label = name or (driver if isinstance(driver, str) else driver.__name__)
    report = Report(label)
    try:
        cls = _load(driver)
    except HalError as e:
        report.skipped = f"does not load: {one_line(str(e), 300)}"
        return report
    report.kind = "arm" if issubclass(cls, ArmDriver) else "camera"
    checks = _checks(report.kind)
    unknown = [c for c in (only or ()) if c not in checks]
    if unknown:
        raise ValueError(f"no check {', '.join(unknown)} (the {report.kind} checks: {', '.join(checks)})")
    try:
        factory = rig or _rig_factory(cls)
    except Failed as e:
        report.outcomes.append(Outcome("rig", False, str(e)))
        return report
    for key in only or checks:
        report.outcomes.append(_run(key, checks[key], cls, factory))
    return report


def run(names: Sequence[str] | None = None, only: Sequence[str] | None = None) -> list[Report]:
    """:func:`check` of each installed driver named (default every one, by name)."""
    installed = available()
    missing = [n for n in names or () if n not in installed]
    if missing:
        raise ValueError(f"no installed driver {', '.join(missing)} (installed: "
                         f"{', '.join(installed) or 'none'})")
    return [check(n, only) for n in names or installed]


# --------------------------------------------------------------------------- the runner


def _run(key: str, fn: Callable, cls: type, factory: Callable) -> Outcome:
    """One check with a rig of its own in a scratch directory; every rig is closed."""
    t0 = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix=f"hal-testing-{key}-"))
    rig = None
    try:
        rig = factory(work)
        note = fn(cls, rig)
        return Outcome(key, True, note or "", time.monotonic() - t0)
    except Failed as e:
        return Outcome(key, False, one_line(str(e), 600), time.monotonic() - t0)
    except Exception as e:  # noqa: BLE001 - an unexpected exception is the driver's failure too
        where = traceback.extract_tb(e.__traceback__)[-1]
        return Outcome(key, False, one_line(f"raised {type(e).__name__}: {e} (at {Path(where.filename).name}:"
                                            f"{where.lineno})", 600), time.monotonic() - t0)
    finally:
        if rig is not None:
            try:
                rig.close()
            except Exception:  # noqa: BLE001 - a rig that fails to close does not hide the verdict
                pass
        shutil.rmtree(work, ignore_errors=True)


def _load(driver: str | type) -> type:
    if isinstance(driver, str):
        try:
            return load_driver(driver, ArmDriver)
        except HalError:
            return load_driver(driver, CameraDriver)
    if isinstance(driver, type) and issubclass(driver, (ArmDriver, CameraDriver)):
        return driver
    raise TypeError(f"{driver!r} is neither a driver name nor an ArmDriver or CameraDriver class")


def _rig_factory(cls: type) -> Callable:
    ref = getattr(cls, "conformance", None)
    if callable(ref):
        return ref
    if not isinstance(ref, str) or ":" not in ref:
        raise Failed(f"{cls.__name__} names no rig: give it a class attribute conformance = "
                     "'package.module:function' (a factory taking a scratch directory and "
                     "returning a rig, see hal.testing)")
    module, _, attr = ref.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise Failed(f"its rig {ref} does not load: {type(e).__name__}: {e}") from e


def _checks(kind: str) -> dict[str, Callable]:
    from . import arm, camera  # the checks themselves, loaded with the suite

    return dict(arm.CHECKS if kind == "arm" else camera.CHECKS)
