"""The HAL contracts: the arm description, the ArmDriver lifecycle and checks, JointState,
faults, CameraDriver and the driver registry (entry points only); and that hal stands alone."""

import importlib.metadata
import json
import subprocess
import sys
import threading

import numpy as np
import pytest

import hal
from hal import (
    STATUS_SERVO_OFF,
    ArmDescription,
    ArmDriver,
    ArmInfo,
    CameraDriver,
    CommunicationTimeout,
    DriverConfigError,
    DriverFault,
    Frame,
    HalError,
    Lifecycle,
    LimitFault,
    NotActiveError,
    Placeable,
)
from hal import registry
from helpers import ROOT



class RecordingArm(ArmDriver):
    """A minimal driver recording its hook calls; ``fail`` names a hook that raises."""

    def __init__(self, arm, config=None, fail=None):
        super().__init__(arm, config or {}, name="rec")
        self.calls = []
        self.fail = fail
        self.cmd = np.zeros(arm.n)

    def _hook(self, what):
        self.calls.append(what)
        if self.fail == what:
            raise RuntimeError(f"{what} broke")

    def _on_configure(self):
        self._hook("configure")

    def _on_activate(self):
        self._hook("activate")

    def _on_deactivate(self):
        self._hook("deactivate")

    def _on_shutdown(self):
        self._hook("shutdown")

    def _read(self):
        self._hook("read")
        return 1.5, np.arange(self.arm.n, dtype=float), self.cmd, 0

    def _write(self, qdot):
        self._hook("write")
        self.cmd = qdot.copy()

    def _stop(self):
        self._hook("stop")
        self.cmd = np.zeros(self.arm.n)


@pytest.fixture
def arm(planar):
    return planar.arm


def test_legal_lifecycle_runs_the_hooks_in_order(arm):
    d = RecordingArm(arm)
    assert d.state is Lifecycle.UNCONFIGURED
    d.configure()
    assert d.state is Lifecycle.INACTIVE
    d.activate()
    assert d.state is Lifecycle.ACTIVE
    d.deactivate()
    assert d.state is Lifecycle.INACTIVE
    d.activate()
    d.shutdown()
    assert d.state is Lifecycle.FINALIZED
    assert d.calls == ["configure", "activate", "stop", "deactivate", "activate",
                       "stop", "deactivate", "shutdown"]
    d.shutdown()  # idempotent
    assert d.calls[-1] == "shutdown" and d.calls.count("shutdown") == 1


@pytest.mark.parametrize("steps, verb, state", [
    ([], "activate", "unconfigured"),
    ([], "deactivate", "unconfigured"),
    (["configure"], "configure", "inactive"),
    (["configure"], "deactivate", "inactive"),
    (["configure", "activate"], "activate", "active"),
    (["configure", "activate"], "configure", "active"),
    (["shutdown"], "configure", "finalized"),
    (["shutdown"], "activate", "finalized"),
])
def test_illegal_transition_names_the_state_and_changes_nothing(arm, steps, verb, state):
    d = RecordingArm(arm)
    for s in steps:
        getattr(d, s)()
    before = d.state
    with pytest.raises(DriverFault, match=rf"rec: cannot {verb}\(\) in state {state}"):
        getattr(d, verb)()
    assert d.state is before


def test_write_only_when_active(arm):
    d = RecordingArm(arm)
    with pytest.raises(NotActiveError, match="configure"):
        d.write(np.zeros(arm.n))
    d.configure()
    with pytest.raises(NotActiveError, match=r"write\(\) needs state active, the driver is inactive"):
        d.write(np.zeros(arm.n))
    assert "write" not in d.calls
    d.activate()
    d.write(np.full(arm.n, 0.1))
    assert d.calls[-1] == "write"


def test_read_when_inactive_active_and_error_not_before_or_after(arm):
    d = RecordingArm(arm)
    with pytest.raises(NotActiveError):
        d.read()
    d.configure()
    s = d.read()
    assert s.state is Lifecycle.INACTIVE and s.status & STATUS_SERVO_OFF
    assert s.t_s == 1.5 and s.faults == ()
    np.testing.assert_array_equal(s.q_rad, np.arange(arm.n))
    with pytest.raises(ValueError):
        s.q_rad[0] = 1.0  # the snapshot is read-only
    d.activate()
    assert d.read().status & STATUS_SERVO_OFF == 0
    d._fault("something broke")
    s = d.read()
    assert s.state is Lifecycle.ERROR and s.faults == ("something broke",) and s.status & STATUS_SERVO_OFF
    d.shutdown()
    with pytest.raises(NotActiveError, match="finalized"):
        d.read()


def test_failing_hook_ends_in_error_and_raises_driver_fault(arm):
    d = RecordingArm(arm, fail="configure")
    with pytest.raises(DriverFault, match=r"rec: configure\(\) failed: RuntimeError: configure broke") as e:
        d.configure()
    assert isinstance(e.value.__cause__, RuntimeError)
    assert d.state is Lifecycle.ERROR and len(d.faults) == 1
    assert d.calls[-1] == "stop"  # a fault stops the arm
    with pytest.raises(DriverFault, match="state error"):
        d.activate()
    d.stop()  # allowed in ERROR
    d.shutdown()
    assert d.state is Lifecycle.FINALIZED


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0], "fast", [[0, 0, 0, 0]]])
def test_bad_command_faults_and_stops(arm, bad):
    d = RecordingArm(arm)
    d.configure()
    d.activate()
    d.write(np.full(arm.n, 0.2))
    with pytest.raises(DriverFault, match="rejected the command") as e:
        d.write(bad)
    assert e.value.device == "rec"
    assert d.state is Lifecycle.ERROR and d.calls[-1] == "stop"
    np.testing.assert_array_equal(d.cmd, 0)
    with pytest.raises(NotActiveError):
        d.write(np.zeros(arm.n))


def test_stop_never_raises_for_the_state(arm):
    d = RecordingArm(arm)
    d.stop()  # unconfigured: nothing to stop
    assert d.calls == []
    d.configure()
    d.stop()
    d.activate()
    d.stop()
    assert d.state is Lifecycle.ACTIVE  # stop() commands zero, it does not deactivate
    d.shutdown()
    d.stop()
    assert d.calls.count("stop") == 3


def test_failing_shutdown_is_error_and_can_be_retried(arm):
    d = RecordingArm(arm, fail="shutdown")
    d.configure()
    with pytest.raises(DriverFault):
        d.shutdown()
    assert d.state is Lifecycle.ERROR
    d.fail = None
    d.shutdown()
    assert d.state is Lifecycle.FINALIZED


def test_one_hierarchy_and_messages_name_device_and_advice():
    for cls in (DriverFault, DriverConfigError, NotActiveError, LimitFault, CommunicationTimeout):
        assert issubclass(cls, DriverFault) and issubclass(cls, HalError)
        e = cls("arm0", "something is wrong")
        assert e.device == "arm0"
        assert str(e).startswith("arm0: something is wrong (") and str(e).endswith(")")
        assert len(e.advice) > 10
    e = LimitFault("arm0", "S2 at limit", joint="S2", status=hal.STATUS_LIMIT_POS)
    assert e.joint == "S2" and e.status == 1
    assert (hal.STATUS_LIMIT_POS, hal.STATUS_LIMIT_NEG, hal.STATUS_VELOCITY_LIMIT,
            hal.STATUS_COMM_TIMEOUT, hal.STATUS_SERVO_OFF) == (0x1, 0x2, 0x4, 0x0FF0, 0x8000)
    assert [s.value for s in Lifecycle] == ["unconfigured", "inactive", "active", "finalized", "error"]


def test_config_must_be_a_mapping(arm):
    with pytest.raises(DriverConfigError, match="allowed: a mapping"):
        RecordingArm(arm, config=[("a", 1)])


# --------------------------------------------------------------------------- camera


class CountingCamera(CameraDriver):
    def __init__(self, fail=False):
        super().__init__({}, name="cam")
        self.fail = fail
        self.n = 0

    def _grab(self, hint=None):
        if self.fail:
            raise OSError("unplugged")
        self.n += 1
        return Frame(float(self.n), self.n)


def test_camera_grab_needs_start():
    c = CountingCamera()
    with pytest.raises(NotActiveError, match=r"cam: grab\(\) before start\(\)"):
        c.grab()
    c.start()
    c.start()
    assert c.started and c.grab().seq == 1
    c.stop()
    with pytest.raises(NotActiveError):
        c.grab()


def test_camera_hook_error_is_a_driver_fault():
    c = CountingCamera(fail=True)
    c.start()
    with pytest.raises(DriverFault, match=r"cam: grab\(\) failed: OSError: unplugged"):
        c.grab()


class BlockingCamera(CameraDriver):
    """A device whose read blocks until told (a huge frame being decoded); it records which
    thread released it and whether a read was under way then."""

    def __init__(self):
        super().__init__({}, name="cam")
        self.go, self.inside = threading.Event(), threading.Event()
        self.released_by, self.released_during_read = None, None
        self._reading = False

    def _grab(self, hint=None):
        self._reading = True
        self.inside.set()
        self.go.wait(5.0)
        self._reading = False
        return Frame(1.0, 1)

    def _release(self):
        self.released_by = threading.current_thread().name
        self.released_during_read = self._reading


def test_a_camera_is_never_released_under_a_read_in_flight():
    """stop() from another thread while grab() is inside the device: the device is released by
    the grabbing thread when its read returns, not by stop() (issue 22, item 2: OpenCV's
    release() under a read() in another thread is a segfault)."""
    c = BlockingCamera()
    c.start()
    t = threading.Thread(target=c.grab, name="grabber")
    t.start()
    assert c.inside.wait(5.0)
    c.stop()  # returns at once, the read still blocked
    assert c.released_by is None and c.grabbing
    c.go.set()
    t.join(5.0)
    assert c.released_by == "grabber" and c.released_during_read is False
    idle = BlockingCamera()
    idle.start()
    idle.stop()  # no grab under way: released by stop() itself
    assert idle.released_by == threading.current_thread().name


# --------------------------------------------------------------------------- registry


def _only_entry_points(monkeypatch, *eps):
    monkeypatch.setattr(importlib.metadata, "entry_points",
                        lambda group=None: [e for e in eps if e.group == group])


def _ep(name, ref):
    return importlib.metadata.EntryPoint(name, ref, registry.GROUP)


def test_registry_uses_the_installed_entry_points_only(monkeypatch):
    from drivers.pa10_sim import SimArm

    unrelated = importlib.metadata.EntryPoint("x", "os:path", "console_scripts")
    _only_entry_points(monkeypatch, _ep("other_sim", "drivers.pa10_sim:SimArm"), unrelated)
    assert registry.load_driver("other_sim", ArmDriver) is SimArm
    assert list(registry.available()) == ["other_sim"]
    with pytest.raises(DriverConfigError, match=r"'pa10_sim'.*unknown driver name.*allowed: other_sim"):
        registry.load_driver("pa10_sim", ArmDriver)  # not declared: the HAL knows no driver itself
    _only_entry_points(monkeypatch)
    with pytest.raises(DriverConfigError, match="none installed in the entry-point group amsipd.drivers"):
        registry.load_driver("pa10_sim", ArmDriver)


def test_registry_finds_the_shipped_drivers_by_their_entry_points():
    from drivers.pa10_sim import SceneCamera, SimArm

    assert hal.load_driver("sim_arm", ArmDriver) is SimArm
    assert hal.load_driver("scene_camera", CameraDriver) is SceneCamera
    assert {"sim_arm", "pa10_sim", "scene_camera"} <= set(hal.available())


def test_the_old_name_of_the_simulated_arm_still_works_and_says_so_once(caplog, planar):
    from drivers.pa10_sim import LegacyNameSimArm, SimArm

    cls = hal.load_driver("pa10_sim", ArmDriver)
    assert cls is LegacyNameSimArm and issubclass(cls, SimArm)
    LegacyNameSimArm._told = False
    with caplog.at_level("WARNING", logger="amsipd.drivers.pa10_sim"):
        for _ in range(2):
            cls(planar.arm, {}).shutdown()
    lines = [r.getMessage() for r in caplog.records if "old name of sim_arm" in r.getMessage()]
    assert len(lines) == 1 and "driver: {name: sim_arm}" in lines[0]


def test_registry_rejects_the_wrong_kind_and_broken_references(monkeypatch):
    _only_entry_points(monkeypatch, _ep("broken", "drivers.no_such_module:Arm"),
                       _ep("pa10_sim", "drivers.pa10_sim:SimArm"),
                       _ep("scene_camera", "drivers.pa10_sim:SceneCamera"))
    with pytest.raises(DriverConfigError, match="is not a subclass of ArmDriver"):
        registry.load_driver("scene_camera", ArmDriver)
    with pytest.raises(DriverConfigError, match="is not a subclass of CameraDriver"):
        registry.load_driver("pa10_sim", CameraDriver)
    with pytest.raises(DriverConfigError, match="does not load"):
        registry.load_driver("broken", ArmDriver)


def test_a_driver_that_needs_an_extra_names_it(monkeypatch):
    """A driver's entry point names its extra (pa10_can: ``[can]``, pyproject.toml); a driver
    that does not load says to install it."""
    _only_entry_points(monkeypatch, _ep("needs_can", "drivers.no_such_module:Arm [can]"))
    with pytest.raises(DriverConfigError, match=r"does not load.*pip install 'amsipd\[can\]'"):
        registry.load_driver("needs_can", ArmDriver)
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'pa10_can = "drivers.pa10_can:Pa10CanDriver [can]"' in pyproject


# --------------------------------------------------------------------------- standing alone


def test_import_hal_loads_nothing_of_amsipd_numba_pydantic_or_yaml():
    """In a fresh interpreter: the HAL is the standard library and numpy."""
    code = ("import sys, json; import hal; print(json.dumps(sorted({m.split('.')[0] "
            "for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         check=True)
    loaded = set(json.loads(out.stdout))
    assert "hal" in loaded and "numpy" in loaded
    assert not loaded & {"amsipd", "drivers", "numba", "pydantic", "yaml", "scipy", "zenoh"}, loaded


def test_the_core_arm_model_is_an_arm_description(planar):
    assert isinstance(planar.arm, ArmDescription)
    info = ArmInfo.of(planar.arm)
    assert info.n == 4 and info.joint_names == ("q1", "q2", "q3", "q4")
    assert not info.lower_rad.flags.writeable
    with pytest.raises(DriverConfigError, match="vmax_rad_s: need 2 finite numbers"):
        ArmInfo("two", ("a", "b"), [0, 0], [1, 1], [1.0, np.nan])
    with pytest.raises(DriverConfigError, match="lower_rad <= upper_rad"):
        ArmInfo("two", ("a", "b"), [0, 2], [1, 1], [1.0, 1.0])
    with pytest.raises(DriverConfigError, match="allowed: an ArmDescription"):
        RecordingArm(object())


def test_placeable_is_an_explicit_capability(planar):
    from drivers.pa10_sim import SimArm

    assert isinstance(SimArm(planar.arm, {}), Placeable)
    assert not isinstance(RecordingArm(planar.arm), Placeable)


@pytest.mark.parametrize("bad", [{"q": [np.nan, 0, 0, 0]}, {"qdot": [0, np.inf, 0, 0]},
                                 {"q": [0, 0, 0]}, {"t": float("nan")}])
def test_a_non_finite_sample_from_the_device_is_a_fault_and_stops(arm, bad):
    d = RecordingArm(arm)
    d.configure()
    d.activate()
    real = d._read

    def broken():
        t, q, qdot, st = real()
        return bad.get("t", t), bad.get("q", q), bad.get("qdot", qdot), st

    d._read = broken
    with pytest.raises(DriverFault, match="need a finite time and 4 finite numbers"):
        d.read()
    assert d.state is Lifecycle.ERROR and d.calls[-1] == "stop"
