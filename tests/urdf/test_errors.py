"""The errors a lab meets with its own URDF (issue 18, item 6): one line each, naming the file,
the element and the allowed values. Each case is a small URDF in tmp_path, read through
``amsipd check-config`` (what a user runs) and load_robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from amsipd.cli import main
from amsipd.core.world import build_arm
from amsipd.errors import ConfigError
from amsipd.schema.loading import load_robot
from helpers.urdf import robot_yaml

LIMIT = '<limit lower="-2.5" upper="2.5" velocity="1.5" effort="10"/>'


def chain_urdf(joints=5, types=None, limit=LIMIT, extra="", mimic_at=None) -> str:
    """A serial chain base -> l1 -> ... -> l{joints} -> tip (fixed), 0.2 m between joints,
    axes alternating z and y."""
    types = types or {}
    links = ["base"] + [f"l{k}" for k in range(1, joints + 1)] + ["tip"]
    out = ['<?xml version="1.0"?>', '<robot name="t">'] + [f'  <link name="{lk}"/>' for lk in links]
    for k in range(1, joints + 1):
        t = types.get(k, "revolute")
        mimic = f'<mimic joint="j{k - 1}"/>' if mimic_at == k else ""
        lim = "" if limit is None and t != "continuous" else (limit or "")
        out.append(f'  <joint name="j{k}" type="{t}"><parent link="{links[k - 1]}"/>'
                   f'<child link="{links[k]}"/><origin xyz="0 0 {0.2 if k > 1 else 0.1}"/>'
                   f'<axis xyz="{"0 0 1" if k % 2 else "0 1 0"}"/>{lim}{mimic}</joint>')
    out.append(f'  <joint name="jtip" type="fixed"><parent link="l{joints}"/><child link="tip"/>'
               '<origin xyz="0 0 0.1"/></joint>')
    out += [extra, "</robot>", ""]
    return "\n".join(out)


def write(tmp_path, urdf_text, base="base", tip="tip", amsi=("l3", "l4"), segments=None, extra=""):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(urdf_text)
    segments = segments or [("l1", "l3", False), ("l3", "l5", True)]
    return robot_yaml(tmp_path, urdf, base, tip, list(amsi), segments, name="arm", extra=extra), urdf


def lines_of(capsys, path) -> list[str]:
    rc = main(["check-config", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "(allowed:" in err[0], err
    with pytest.raises(ConfigError) as e:  # the loader says the same line
        load_robot(path)
    assert e.value.problems == err
    return err


def test_a_good_small_chain_loads(tmp_path, capsys):
    yaml_path, _ = write(tmp_path, chain_urdf())
    assert main(["check-config", str(yaml_path)]) == 0, capsys.readouterr().err
    arm = build_arm(load_robot(yaml_path))
    assert arm.n == 5 and list(arm.amsi_frames) == [2, 3] and all(arm.ranks >= 1)


def test_no_chain_between_base_and_tip(tmp_path, capsys):
    extra = '  <link name="other"/><joint name="jo" type="fixed"><parent link="base"/><child link="other"/></joint>'
    yaml_path, _ = write(tmp_path, chain_urdf(extra=extra), base="l3", tip="other")
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{yaml_path}: tip_link: no chain of joints from base_link 'l3' to "
                           "tip_link 'other'"), line
    assert "l4, l5, tip" in line


@pytest.mark.parametrize("field,base,tip", [("base_link", "bse", "tip"), ("tip_link", "base", "hand")])
def test_a_missing_link(tmp_path, capsys, field, base, tip):
    yaml_path, _ = write(tmp_path, chain_urdf(), base=base, tip=tip)
    (line,) = lines_of(capsys, yaml_path)
    missing = base if field == "base_link" else tip
    assert line.startswith(f"{yaml_path}: {field}: {missing!r} is not a link of arm.urdf "
                           "(allowed: base, l1, l2,"), line


@pytest.mark.parametrize("kind", ["floating", "planar", "prismatic"])
def test_a_joint_type_the_chain_cannot_have(tmp_path, capsys, kind):
    yaml_path, urdf = write(tmp_path, chain_urdf(types={3: kind}))
    (line,) = lines_of(capsys, yaml_path)
    assert line == (f"{urdf}: joint j3: type {kind} in the chain base -> tip (allowed: revolute, "
                    "continuous, fixed)")


def test_a_mimic_joint_in_the_chain(tmp_path, capsys):
    yaml_path, urdf = write(tmp_path, chain_urdf(mimic_at=4))
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{urdf}: joint j4: a mimic joint in the chain base -> tip (allowed:"), line


def test_a_joint_without_limits(tmp_path, capsys):
    text = chain_urdf().replace(f"{LIMIT}</joint>", "</joint>", 1)  # j1 loses its <limit>
    yaml_path, urdf = write(tmp_path, text)
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{urdf}: joint j1: no lower, upper, velocity limit (allowed: <limit "), line
    assert "limits.j1 in arm.yaml" in line


def test_a_limit_without_velocity_is_fixed_in_the_yaml(tmp_path, capsys):
    text = chain_urdf().replace('velocity="1.5" ', "", 1)
    yaml_path, urdf = write(tmp_path, text)
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{urdf}: joint j1: no velocity limit (allowed:"), line
    yaml_path, _ = write(tmp_path, text, extra="limits: {j1: {velocity_limit_rad_s: 0.5}}\n")
    arm = build_arm(load_robot(yaml_path))
    assert arm.vmax_rad_s[0] == 0.5 and arm.vmax_rad_s[1] == 1.5


def test_the_yaml_overrides_a_joints_limits(tmp_path):
    extra = "limits: {j2: {position_limits_deg: [-30, 45], velocity_limit_rad_s: 0.25}}\n"
    yaml_path, _ = write(tmp_path, chain_urdf(), extra=extra)
    arm = build_arm(load_robot(yaml_path))
    np.testing.assert_allclose([arm.lower_rad[1], arm.upper_rad[1]], np.radians([-30, 45]))
    assert arm.vmax_rad_s[1] == 0.25 and arm.upper_rad[0] == 2.5


def test_an_override_for_a_joint_not_in_the_chain(tmp_path, capsys):
    yaml_path, _ = write(tmp_path, chain_urdf(), extra="limits: {j9: {velocity_limit_rad_s: 1.0}}\n")
    (line,) = lines_of(capsys, yaml_path)
    assert line == (f"{yaml_path}: limits.j9: not a moving joint of the chain (allowed: j1, j2, "
                    "j3, j4, j5)")


def test_a_continuous_joint_turns_round(tmp_path):
    yaml_path, _ = write(tmp_path, chain_urdf(types={5: "continuous"}))
    arm = build_arm(load_robot(yaml_path))
    assert (arm.lower_rad[4], arm.upper_rad[4]) == (-math.pi, math.pi) and arm.continuous[4]


@pytest.mark.parametrize("where,amsi,segments", [
    ("amsi_points.1", ("l3", "nowhere"), None),
    ("specified_points.links.1.to_link", ("l3", "l4"), [("l1", "l3", False), ("l3", "nowhere", True)]),
])
def test_a_named_point_that_is_not_a_link_of_the_chain(tmp_path, capsys, where, amsi, segments):
    extra_link = '  <link name="aside"/><joint name="ja" type="fixed"><parent link="base"/><child link="aside"/></joint>'
    yaml_path, _ = write(tmp_path, chain_urdf(extra=extra_link), amsi=amsi, segments=segments)
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{yaml_path}: {where}: 'nowhere' is not a link of the chain base -> "
                           "tip in arm.urdf (allowed: l1, l2,"), line


def test_a_link_of_the_urdf_off_the_chain_is_not_a_point(tmp_path, capsys):
    extra_link = '  <link name="aside"/><joint name="ja" type="fixed"><parent link="base"/><child link="aside"/></joint>'
    yaml_path, _ = write(tmp_path, chain_urdf(extra=extra_link), amsi=("l3", "aside"))
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{yaml_path}: amsi_points.1: 'aside' is not a link of the chain"), line


def test_the_hand_is_not_an_amsi_point(tmp_path, capsys):
    yaml_path, _ = write(tmp_path, chain_urdf(), amsi=("l3", "tip"))
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{yaml_path}: amsi_points.1: 'tip' is the hand (tip_link)"), line


def test_too_few_joints_for_a_3d_hand(tmp_path, capsys):
    yaml_path, _ = write(tmp_path, chain_urdf(joints=3), amsi=("l2",), segments=[("l1", "l3", True)])
    (line,) = lines_of(capsys, yaml_path)
    assert line == (f"{yaml_path}: tip_link: 3 moving joints from base to tip: not redundant for "
                    "a 3D hand position (allowed: at least 4 joints)")


def test_not_a_urdf(tmp_path, capsys):
    yaml_path, urdf = write(tmp_path, "<robot name='x'><link name='a'></robot>")
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{urdf}: <document>: "), line


def test_a_urdf_that_is_not_there(tmp_path, capsys):
    yaml_path, urdf = write(tmp_path, chain_urdf())
    urdf.unlink()
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{urdf}: <file>: no such URDF file"), line


def test_frame_indices_are_for_dh_robots(tmp_path, capsys):
    yaml_path, _ = write(tmp_path, chain_urdf(), amsi=("l3", "3"))
    (line,) = lines_of(capsys, yaml_path)
    assert line.startswith(f"{yaml_path}: amsi_points.1: 3 is a frame index (allowed: link names"), line
