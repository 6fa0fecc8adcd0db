"""The shipped kinematic URDFs against the manufacturers' URDFs that pip packages ship (issue 18,
acceptance 1): the hand point within 1e-6 m over random shapes and the same joint limits.

- Panda: Franka's franka_description numbers as example-robot-data ships them (and pybullet's
  franka_panda, the same numbers), panda_link8 against panda_link8.
- LBR iiwa 14 R820: pybullet's kuka_iiwa/model.urdf has KUKA's data-sheet lengths and limits; its
  last link is link 7 (81 mm above A6) without the flange, so the hand is the point 45 mm further
  along link 7's z (126 - 81 mm, the data sheet's). ROS-Industrial's lbr_iiwa_14_r820 (rtb-data)
  has the tool flange (tool0) and KUKA's velocity limits (to 4 decimals), but +-0.43624 mm in x
  on A2 and A4 that the data sheet does not have: with those two numbers set to 0 it is ours.
"""

from __future__ import annotations

import numpy as np
import pytest

from amsipd.core.kinematics import frames
from amsipd.core.world import build_arm
from amsipd.schema.loading import load_robot
from helpers.urdf import ROBOTS, PinArm, erd_panda, pybullet_data, rtb_iiwa14

HAND_TOL_M = 1e-6
RTB_OFFSET = "0.00043624"


@pytest.fixture(scope="module")
def panda():
    return build_arm(load_robot(ROBOTS / "panda.yaml"))


@pytest.fixture(scope="module")
def iiwa():
    return build_arm(load_robot(ROBOTS / "iiwa14.yaml"))


def _hand_diff(arm, ref: PinArm, frame: str, point=(0.0, 0.0, 0.0), seed=7, count=500):
    q = arm.random_q(np.random.default_rng(seed), count)
    return np.abs(frames(arm, q)[:, -1] - ref.position(frame, q, point)).max()


@pytest.mark.parametrize("source", ["example-robot-data", "pybullet"])
def test_panda_hand_and_limits_are_frankas(panda, source):
    urdf = erd_panda() if source == "example-robot-data" else pybullet_data("franka_panda/panda.urdf")
    ref = PinArm(urdf)
    diff = _hand_diff(panda, ref, "panda_link8")
    print(f"panda vs {source}: hand max |diff| {diff:.2e} m")
    assert diff <= HAND_TOL_M
    if source == "example-robot-data":  # pybullet's Panda has its own limits (below)
        m = ref.model
        np.testing.assert_array_equal(panda.lower_rad, m.lowerPositionLimit[:7])
        np.testing.assert_array_equal(panda.upper_rad, m.upperPositionLimit[:7])
        np.testing.assert_array_equal(panda.vmax_rad_s, m.velocityLimit[:7])


def test_iiwa_hand_and_position_limits_are_kukas_in_pybullet(iiwa):
    ref = PinArm(pybullet_data("kuka_iiwa/model.urdf"))
    diff = _hand_diff(iiwa, ref, "lbr_iiwa_link_7", point=(0.0, 0.0, 0.045))
    print(f"iiwa14 vs pybullet: hand max |diff| {diff:.2e} m")
    assert diff <= HAND_TOL_M
    # the elbow (A4) and the wrist (A6): pybullet's links 4 and 6 are there too
    q = iiwa.random_q(np.random.default_rng(8), 200)
    o = frames(iiwa, q)
    for ours, theirs in (("link_4", "lbr_iiwa_link_4"), ("link_6", "lbr_iiwa_link_6")):
        k = dict(iiwa.named_frames)[ours]
        assert np.abs(o[:, k] - ref.position(theirs, q)).max() <= HAND_TOL_M
    np.testing.assert_allclose(iiwa.lower_rad, ref.model.lowerPositionLimit, rtol=0, atol=1e-10)
    np.testing.assert_allclose(iiwa.upper_rad, ref.model.upperPositionLimit, rtol=0, atol=1e-10)


def test_iiwa_is_ros_industrials_but_for_its_two_offsets(iiwa, tmp_path):
    text = rtb_iiwa14().read_text()
    assert text.count(RTB_OFFSET) == 2, "the rtb-data file changed: look at its A2/A4 origins again"
    as_is = _hand_diff(iiwa, PinArm(rtb_iiwa14()), "tool0")
    zeroed = tmp_path / "lbr_iiwa_14_r820_no_offsets.urdf"
    zeroed.write_text(text.replace(f"-{RTB_OFFSET}", "0").replace(RTB_OFFSET, "0"))
    ref = PinArm(zeroed)
    without = _hand_diff(iiwa, ref, "tool0")
    print(f"iiwa14 vs rtb-data: hand max |diff| {as_is:.2e} m as shipped, {without:.2e} m "
          "without its two offsets")
    assert without <= HAND_TOL_M
    assert as_is <= 2 * float(RTB_OFFSET) + 1e-9  # the offsets are all that differs
    # limits: KUKA's, which that file rounds to 4 decimals (2.9668 for 170 deg = 2.96706)
    np.testing.assert_allclose(iiwa.lower_rad, ref.model.lowerPositionLimit, rtol=0, atol=3e-4)
    np.testing.assert_allclose(iiwa.upper_rad, ref.model.upperPositionLimit, rtol=0, atol=3e-4)
    np.testing.assert_allclose(iiwa.vmax_rad_s, ref.model.velocityLimit, rtol=0, atol=2e-4)
