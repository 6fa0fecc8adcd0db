"""hal.config: the one unknown-key check of every driver and the driver start-up (look up,
construct, rate, place, configure, activate), each error located at its file and section."""

from __future__ import annotations

import numpy as np
import pytest

import hal
from hal import ArmInfo, DriverConfigError, DriverFault, Lifecycle, LimitFault
from drivers.pa10_sim import SceneCamera, SimArm

ARM = ArmInfo("two", ("a", "b"), np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.array([1.0, 1.0]))
SOURCE = "cfg.yaml: driver.config"


def test_check_keys_names_the_unknown_keys_sorted_and_the_allowed_in_their_order():
    hal.check_keys("dev", {"b": 1}, ("b", "a"))
    with pytest.raises(DriverConfigError) as e:
        hal.check_keys("dev", {"zz": 1, "b": 1, "aa": 2}, ("b", "a"))
    assert str(e.value) == ("dev: unknown config key(s) aa, zz (allowed: b, a) "
                            "(fix the driver configuration)")
    hal.check_keys("dev", {"scene": "x"}, ("a",), ignored=("scene",))


def test_check_keys_takes_any_key_a_file_can_hold_and_keeps_the_message_one_line():
    with pytest.raises(DriverConfigError) as e:
        hal.check_keys("dev", {1: 0, "evil\nline\x1b[2J": 0, None: 0}, ("a",))
    text = str(e.value)
    assert "\n" not in text and "\x1b" not in text
    assert "1, None, evil\\nline\\x1b[2J (allowed: a)" in text


def test_every_driver_uses_the_one_check():
    """The same message from every shipped driver that the suite can construct here."""
    with pytest.raises(DriverConfigError,
                       match=r"^SimArm\[two\]: unknown config key\(s\) zoom \(allowed: initial_q_rad, "):
        SimArm(ARM, {"zoom": 1})
    with pytest.raises(DriverConfigError, match=r"^SceneCamera: unknown config key\(s\) zoom \(allowed: scene, stall"):
        SceneCamera({"scene": "paper-planar4", "zoom": 1})


def test_a_located_error_keeps_its_class_and_fields_and_names_the_source():
    e = LimitFault("dev", "too fast", joint="a", status=4)
    out = hal.located(e, SOURCE)
    assert type(out) is LimitFault and out.joint == "a" and out.status == 4
    assert str(out) == f"{SOURCE}: {e}" and out.device == f"{SOURCE}: dev"
    assert str(e) == ("dev: too fast (keep commands inside the joint limits; restart the driver to "
                      "clear the alarm)")
    assert hal.located(e, None) is e


def test_arm_driver_constructs_places_and_locates_every_error():
    d = hal.arm_driver("sim_arm", ARM, {}, initial_q_rad=[0.5, -0.5], rate_hz=100.0, source=SOURCE)
    assert isinstance(d, SimArm) and d.state is Lifecycle.UNCONFIGURED
    d.configure()
    np.testing.assert_allclose(d.read().q_rad, [0.5, -0.5])
    d.shutdown()
    own = hal.arm_driver(SimArm, ARM, {"initial_q_rad": [0.1, 0.1]}, initial_q_rad=[0.5, -0.5])
    own.configure()
    np.testing.assert_allclose(own.read().q_rad, [0.1, 0.1])  # the config's own start wins
    own.shutdown()
    with pytest.raises(DriverConfigError, match=rf"^{SOURCE}: SimArm\[two\]: unknown config key\(s\) zoom"):
        hal.arm_driver("sim_arm", ARM, {"zoom": 1}, source=SOURCE)
    with pytest.raises(DriverConfigError, match=rf"^{SOURCE}: driver 'no_such': unknown driver name"):
        hal.arm_driver("no_such", ARM, {}, source=SOURCE)
    with pytest.raises(DriverConfigError, match=rf"^{SOURCE}: SimArm\[two\]: initial_q_rad: joint a"):
        hal.arm_driver("sim_arm", ARM, {}, initial_q_rad=[5.0, 0.0], source=SOURCE)


def test_a_constructor_bug_is_one_located_line():
    class Buggy(SimArm):
        def __init__(self, arm, config, name=None):
            raise KeyError("oops")

    with pytest.raises(DriverFault) as e:
        hal.arm_driver(Buggy, ARM, {}, source=SOURCE)
    assert str(e.value).startswith(f"{SOURCE}: arm driver Buggy: construction failed: KeyError: 'oops'")


def test_start_arm_activates_and_shuts_down_a_driver_that_does_not_come_up():
    d = hal.start_arm("sim_arm", ARM, {}, source=SOURCE)
    assert d.state is Lifecycle.ACTIVE
    d.shutdown()
    made = []

    class Recorded(SimArm):
        def __init__(self, arm, config, name=None):
            super().__init__(arm, config, name)
            made.append(self)

    with pytest.raises(DriverConfigError, match=rf"^{SOURCE}: Recorded\[two\]: simulated configuration failure"):
        hal.start_arm(Recorded, ARM, {"fail_configure": True}, source=SOURCE)
    assert made[0].state is Lifecycle.FINALIZED  # nothing left open


def test_camera_driver_constructs_and_locates():
    cam = hal.camera_driver("scene_camera", {"scene": "paper-planar4"}, source="cfg.yaml: camera.config")
    assert isinstance(cam, SceneCamera) and not cam.started
    with pytest.raises(DriverConfigError,
                       match=r"^cfg.yaml: camera.config: SceneCamera: unknown config key\(s\) fps"):
        hal.camera_driver("scene_camera", {"scene": "paper-planar4", "fps": 3},
                          source="cfg.yaml: camera.config")
