"""The telemetry's one declaration (amsipd.schema.telemetry): every field with its unit and
meaning, the JSON schemas made from it admit no unknown field and miss none the daemon sends,
and docs/telemetry.md is what the declaration prints. The samples of a running daemon are held
to the same schemas in tests/daemon/test_daemon.py (test_rates_notify_and_sigterm)."""

from __future__ import annotations

import json
import subprocess
import sys
import typing

import numpy as np
import pytest

jsonschema = pytest.importorskip("jsonschema")

from amsipd.core.index import evaluate  # noqa: E402
from amsipd.runtime.control_loop import ArmSample  # noqa: E402
from amsipd.runtime.payloads import FrameView, frame_payloads  # noqa: E402
from amsipd.runtime.telemetry import NullTelemetry  # noqa: E402
from amsipd.runtime.timing import CycleStats  # noqa: E402
from amsipd.runtime.worker import OptimizerResult  # noqa: E402
from amsipd.schema import telemetry as T  # noqa: E402
from amsipd.schema import viz as V  # noqa: E402
from helpers import ROOT

PAGE = ROOT / "docs" / "telemetry.md"


def validator(topic: str):
    return jsonschema.Draft202012Validator(T.json_schema(topic))


def problems(topic: str, sample: dict) -> list[str]:
    return [f"{topic}: {'.'.join(map(str, e.absolute_path))}: {e.message}"
            for e in validator(topic).iter_errors(sample)]


def test_the_docs_page_is_what_the_declaration_prints():
    """Regenerate with ``python -m amsipd.schema.telemetry --markdown > docs/telemetry.md``."""
    out = subprocess.run([sys.executable, "-m", "amsipd.schema.telemetry", "--markdown"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout == T.markdown()
    assert PAGE.read_text() == out.stdout, (
        "docs/telemetry.md is stale: python -m amsipd.schema.telemetry --markdown > docs/telemetry.md")


def test_every_field_has_a_unit_and_a_meaning_and_a_row():
    page = T.markdown()
    for topic, td in [("stamp", T.Stamp), *T.PAYLOADS.items()]:
        for name, kind, unit, meaning, _ in T.fields(td):
            assert meaning and "\n" not in meaning, (topic, name)
            assert f"| `{name}` | {kind} |" in page, (topic, name)
        for name, hint in typing.get_type_hints(td, include_extras=True).items():
            assert "Annotated" in repr(hint), f"{topic}.{name} has no F(unit, meaning)"
    assert T.TOPICS == {t: tuple(typing.get_type_hints(td)) for t, td in T.PAYLOADS.items()}


def test_the_schemas_are_valid_and_the_foxglove_channels_use_them():
    for topic in T.PAYLOADS:
        jsonschema.Draft202012Validator.check_schema(T.json_schema(topic))
        assert V.JSON_SCHEMAS[V.JSON_TOPIC_OF[topic]] == T.json_schema(topic)


def _frames(planar, with_result: bool, with_stats: bool) -> dict[str, dict]:
    """A frame's payloads as a subscriber gets them, from the daemon's own builder."""
    arm, scene = planar.arm, planar.scene
    q = np.array([0.3, 0.4, -0.2, 0.1])
    s = ArmSample(1.0, 0.5, q, np.zeros(4), np.full(4, 0.01), held=not with_result, rate=1.0,
                  error_m=1e-4)
    res = None
    if with_result:
        res = OptimizerResult(3, 1.0, 0.5, q + 0.01, 0.8, float("nan"), 0.9, -0.1, 12, 0.5, 0.004,
                              1, 0)
    fs, cs = CycleStats(64), CycleStats(64)
    if with_stats:
        for k in range(10):
            fs.add(1e-4 * k, 2e-3)
            cs.add(1e-5 * k, 3e-4)
    view = FrameView(s, res, evaluate(arm, scene, q), "active", None if with_result else "a fault",
                     {"kp_per_s": 30.0, "kv_per_s": 2.0}, 0)
    tel = NullTelemetry(robot_id="test-arm")
    for topic, payload in frame_payloads(view, arm, scene.path, fs, cs, 33.0, 100.0).items():
        tel.publish(topic, payload)
    assert tel.errors == 0
    return tel.last


@pytest.mark.parametrize("with_result,with_stats", [(False, False), (True, True)])
def test_the_daemons_payloads_fit_their_schemas(planar, with_result, with_stats):
    frames = _frames(planar, with_result, with_stats)
    assert set(frames) == set(T.PAYLOADS) - (set() if with_result else {"optimizer"})
    bad = [p for topic, sample in frames.items() for p in problems(topic, sample)]
    assert not bad, bad


def test_a_field_the_schema_does_not_name_or_a_missing_one_fails(planar):
    frames = _frames(planar, True, True)
    for topic, sample in frames.items():
        assert not problems(topic, sample)
        extra = dict(sample, surprise=1)
        assert any("surprise" in p for p in problems(topic, extra)), topic
        for name in T.json_schema(topic)["required"]:
            short = {k: v for k, v in sample.items() if k != name}
            assert problems(topic, short), (topic, name)
    nested = json.loads(json.dumps(frames["timing"]))
    nested["control"]["surprise_s"] = 0.0
    assert any("surprise_s" in p for p in problems("timing", nested))
    wrong = dict(frames["state"], q="not a list")
    assert problems("state", wrong)


def test_the_state_carries_the_tcps_orientation_and_the_desired_one(planar):
    """state.hand_orientation is the TCP's unit quaternion [x, y, z, w] (a planar hand turns
    about z by the sum of its joint angles); hand_orientation_desired is sent only for a path
    with an orientation, R_d(t)'s quaternion; both fit the schema."""
    import dataclasses

    from amsipd.core.model import HandPath
    from amsipd.schema.robot_scene import PathConfig

    frames = _frames(planar, True, True)
    state = frames["state"]
    assert frames["status"]["tracking_error_deg"] is None  # a position task
    q_sum = 0.3 + 0.4 - 0.2 + 0.1
    np.testing.assert_allclose(state["hand_orientation"], [0, 0, np.sin(q_sum / 2), np.cos(q_sum / 2)],
                               atol=1e-12)
    assert "hand_orientation_desired" not in state and not problems("state", state)
    p = planar.scene.path
    held = HandPath.from_config(PathConfig.model_validate(
        {"kind": "polyline", "points_m": p.vertices_m.tolist(), "speed_m_s": p.speed_m_s,
         "orientation": {"angle_deg": 120.0}}))
    world = dataclasses.replace(planar, scene=dataclasses.replace(planar.scene, path=held))
    state = _frames(world, True, True)["state"]
    np.testing.assert_allclose(state["hand_orientation_desired"],
                               [0, 0, np.sin(np.radians(60)), np.cos(np.radians(60))], atol=1e-12)
    assert not problems("state", state)
    assert problems("state", dict(state, hand_orientation_desired="up"))


def test_the_status_carries_the_orientation_error_of_a_pose_task(tmp_path):
    """status.tracking_error_deg of a planar pose task: |phi_d - phi|, the hand's angle the sum
    of the joint angles (0.6 rad at the sample's q), phi_d the path's 120 deg."""
    import yaml

    from amsipd.core.world import load_world

    data = yaml.safe_load((ROOT / "config" / "scenes" / "paper-planar4.yaml").read_text())
    data.update(task="pose", robot=str(ROOT / "config" / "robots" / "planar4.yaml"))
    data["path"]["orientation"] = {"angle_deg": 120.0}
    f = tmp_path / "planar4-pose.yaml"
    f.write_text(yaml.safe_dump(data))
    frames = _frames(load_world(str(f)), True, True)
    assert frames["status"]["tracking_error_deg"] == pytest.approx(120.0 - np.degrees(0.6), abs=1e-9)
    assert not problems("status", frames["status"]) and not problems("state", frames["state"])
