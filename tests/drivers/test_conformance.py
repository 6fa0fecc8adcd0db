"""The conformance suite (:mod:`hal.testing`) over every installed driver, one test per driver
and check (the drivers on a bus, a router or a real-time physics thread are integration tests:
their timing is not shared with another); and the suite itself held to failing: a driver that
breaks what a check guards (a stop that does not zero, a clock that does not stop, ...) fails
that check, naming what it saw."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

import hal
from hal import testing
from drivers.pa10_sim import SceneCamera, SimArm
from drivers.pa10_sim.arm import ALLOWED

TIMED = {"pa10_can", "ros2_control", "mujoco_sim"}  # a bus, a router, a physics thread


def _cases():
    for name in hal.available():
        try:
            cls = testing._load(name)
        except hal.HalError as e:
            yield pytest.param(name, "-", marks=pytest.mark.skip(reason=f"{name} does not load: {e}"),
                               id=f"{name}-unloadable")
            continue
        kind = "arm" if issubclass(cls, hal.ArmDriver) else "camera"
        marks = [pytest.mark.integration] if name in TIMED else []
        for check in testing.check_names(kind):
            yield pytest.param(name, check, marks=marks, id=f"{name}-{check}")


@pytest.mark.parametrize("name,check", list(_cases()))
def test_every_installed_driver_passes_the_conformance_suite(name, check):
    report = testing.check(name, only=[check])
    assert report.ok, report.line()


def test_every_shipped_driver_is_checked():
    """Every entry point has a rig (the suite would fail a driver without one)."""
    assert set(hal.available()) >= {"sim_arm", "pa10_sim", "scene_camera", "sim_camera", "opencv_camera",
                                    "pa10_can", "ros2_control", "mujoco_sim"}
    for name in hal.available():
        assert isinstance(getattr(testing._load(name), "conformance", None), str), name


# --------------------------------------------------------------------------- broken drivers


class BrokenStop(SimArm):
    """Zeros only on an explicit stop(): deactivate, shutdown and faults leave the command."""

    def _stop(self):
        if self.explicit_stop:
            super()._stop()


class FreshClock(SimArm):
    """Stamps every sample with the time of the read, not of the device's state."""

    def _read(self):
        return (time.monotonic(), *super()._read()[1:])


class Unclamped(SimArm):
    """Passes any command to the servos: no clamp, no over-speed fault."""

    def _write(self, qdot):
        self._cmd = qdot.copy()
        self.last_command = qdot.copy()


class AnyKey(SimArm):
    """Drops the keys it does not know instead of refusing them."""

    def __init__(self, arm, config, name=None):
        super().__init__(arm, {k: v for k, v in config.items() if k in ALLOWED}, name)


class WritesWhenInactive(SimArm):
    """Its write() skips the base class's state check."""

    def write(self, qdot):
        with self._lock:
            self._guarded("write", self._write, np.asarray(qdot, dtype=float))


class HandsOnNaN(SimArm):
    """Its read() hands a non-finite sample of the device on unchecked."""

    def read(self):
        if self.state is hal.Lifecycle.ACTIVE:
            t, q, qdot, status = self._read()
            if not np.isfinite(q).all():
                return hal.JointState(t, q.copy(), qdot.copy(), status, self.faults, self.state)
        return super().read()


class SeqRepeats(SceneCamera):
    """Every frame has seq 0."""

    def _grab(self, hint):
        f = super()._grab(hint)
        return hal.Frame(f.t_s, 0, f.image, f.outlines_m, f.pose)


@pytest.mark.parametrize("cls,fails,says", [
    # (the simulated servo brakes itself on its own fault: device_fault holds without _stop)
    (BrokenStop, {"zeros_at_deactivate", "zeros_at_shutdown", "velocity_limit", "non_finite_state"},
     "after deactivate() of a moving arm the device still holds [0.2, -0.3, 0.4, -0.5] rad/s"),
    (FreshClock, {"stale_state"}, "the device went silent, yet 1 s later read() gave a sample"),
    (Unclamped, {"velocity_limit"}, "need it clamped to the limit"),
    (AnyKey, {"unknown_key"},
     "construction with conformance_no_such_key: 1 in the config: no DriverConfigError"),
    (WritesWhenInactive, {"lifecycle", "velocity_limit", "non_finite_state", "device_fault"},
     "write() when unconfigured: no NotActiveError"),  # and after a fault
    (HandsOnNaN, {"non_finite_state"}, "read() handed on a non-finite sample"),
    (SeqRepeats, {"lifecycle"}, "(need seq increasing, t_s not going back)"),
])
def test_a_driver_that_breaks_what_a_check_guards_fails_that_check(cls, fails, says):
    report = testing.check(cls)
    failed = {o.check for o in report.failed}
    assert failed == fails, report.outcomes
    assert not report.ok and says in report.line(), report.line()
    # the unbroken base passes every check: test_every_installed_driver_passes_the_conformance_suite


def test_a_driver_without_a_rig_fails_naming_the_attribute():
    class Bare(SimArm):
        conformance = None

    report = testing.check(Bare)
    assert not report.ok and "conformance = 'package.module:function'" in report.line()


def test_the_command_line_one_line_per_driver_and_its_exit_codes():
    run = lambda *a: subprocess.run([sys.executable, "-m", "hal.testing", *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=120)
    p = run("sim_arm", "scene_camera")
    assert p.returncode == 0, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    assert [line.split()[:2] for line in lines] == [["sim_arm", "pass"], ["scene_camera", "pass"]]
    assert "arm 8/8 checks" in lines[0] and "camera 3/3 checks" in lines[1]
    p = run("no_such_driver")
    assert p.returncode == 2 and "no installed driver no_such_driver (installed: " in p.stderr


def test_the_guide_names_every_check_and_every_driver_readme_says_how_to_run_it():
    from helpers import ROOT

    guide = (ROOT / "docs" / "writing-a-driver.md").read_text()
    for kind in ("arm", "camera"):
        for name in testing.check_names(kind):
            assert f"`{name}`" in guide, name
    for name in hal.available():
        package = testing._load(name).__module__.split(".")[1]
        readme = (ROOT / "drivers" / package / "README.md").read_text()
        assert "python -m hal.testing" in readme and name in readme.partition("## Conformance")[2], name
