"""The JSON Schema files of schemas/ are what the declarations of amsipd.schema.job make now
(regenerate with ``python -m amsipd.schema.jobs_schemas --write schemas``), are valid draft
2020-12 schemas, and say of documents what the daemon's own parsing says of them."""

from __future__ import annotations

import json
import shutil

import jsonschema
import pytest

from amsipd.schema import jobs_schemas as W
from amsipd.schema import telemetry as T
from amsipd.schema.job import MAX_WAYPOINTS, idle_status, parse_job
from helpers import ROOT

SCHEMAS = ROOT / "schemas"
LINE = {"kind": "line", "start_m": [1.0, 0.5], "velocity_m_s": [0.0, 0.05], "duration_s": 4.0}


def valid(name: str, doc) -> bool:
    s = json.loads((SCHEMAS / f"{name}.schema.json").read_text())
    return jsonschema.Draft202012Validator(s).is_valid(doc)


def test_the_schema_files_are_current():
    assert W.stale(SCHEMAS) == [], (
        "schemas/ is stale: python -m amsipd.schema.jobs_schemas --write schemas")


def test_the_check_sees_a_stale_a_missing_and_a_foreign_file(tmp_path, capsys):
    W.write(tmp_path)
    assert W.main(["--check", str(tmp_path)]) == 0
    p = tmp_path / "job-status.schema.json"
    p.write_text(p.read_text().replace("cancel_requested", "cancel_wanted"))
    (tmp_path / "error-reply.schema.json").unlink()
    shutil.copy(p, tmp_path / "old.schema.json")
    assert W.main(["--check", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "job-status.schema.json: stale" in err and "error-reply.schema.json: stale" in err
    assert "old.schema.json: stale" in err


def test_every_file_is_a_valid_schema_with_no_unknown_field():
    files = sorted(SCHEMAS.glob("*.schema.json"))
    assert [p.name for p in files] == sorted(f"{n}.schema.json" for n in W.schemas())
    for p in files:
        s = json.loads(p.read_text())
        jsonschema.Draft202012Validator.check_schema(s)
        assert s["additionalProperties"] is False, p.name


def test_the_job_schema_agrees_with_parse_job_on_the_documents_shape():
    ok = {"name": "a", "path": LINE, "speed_scale": 1.5}
    assert valid("job", ok) and parse_job(json.dumps(ok).encode())[1] == []
    for bad in ({"name": "a", "path": LINE, "colour": "red"},  # an unknown key
                {"name": "", "path": LINE},  # too short a name
                {"name": "a", "path": LINE, "speed_scale": 2.5},  # above the bound
                {"name": "a", "path": {**LINE, "start_m": "x"}},
                {"path": LINE}):  # no name
        assert not valid("job", bad), bad
        assert parse_job(json.dumps(bad).encode())[1], bad


def test_the_job_schema_has_the_point_limit():
    pts = [[0.1 * i, 0.0] for i in range(MAX_WAYPOINTS + 1)]
    job = {"name": "a", "path": {"kind": "polyline", "points_m": pts, "speed_m_s": 0.1}}
    assert not valid("job", job)
    job["path"]["points_m"] = pts[:MAX_WAYPOINTS]
    assert valid("job", job)


def test_the_status_and_the_topic_schemas_take_what_the_daemon_sends():
    st = idle_status()
    assert valid("job-status", st) and valid("cancel-reply", st)
    stamped = {**st, "schema": T.SCHEMA, "robot_id": "r", "zid": "z", "seq": 0}
    assert valid("job-topic", stamped) and not valid("job-topic", st)  # the stamp is required
    assert not valid("job-status", {**st, "extra": 1})
    assert valid("submit-reply", {"accepted": False, "id": None, "errors": ["job: x: y"]})
    assert valid("error-reply", {"error": "unknown job id j9"})
    assert not valid("error-reply", {"error": "x", "code": 4})


@pytest.mark.parametrize("name", sorted(W.schemas()))
def test_the_telemetry_page_lists_every_file(name):
    assert f"`schemas/{name}.schema.json`" in (ROOT / "docs" / "telemetry.md").read_text()
