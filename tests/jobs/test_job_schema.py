"""A submitted job's document: parse_job's size limits, formats and one line per problem."""

from __future__ import annotations

import json

import jsonschema

from amsipd.schema import telemetry as T
from amsipd.schema.job import (MAX_JOB_BYTES, MAX_WAYPOINTS, Job, JobStatus, idle_status,
                               parse_job)

LINE = {"kind": "line", "start_m": [1.0, 0.5], "velocity_m_s": [0.0, 0.05], "duration_s": 4.0}


def _job(**kw) -> bytes:
    return json.dumps({"name": "a", "path": LINE, **kw}).encode()


def test_json_and_yaml_both_give_the_job():
    j, errors = parse_job(_job(speed_scale=2.0))
    assert errors == [] and isinstance(j, Job)
    y, errors = parse_job(b"name: a\npath: {kind: line, start_m: [1, 0.5], velocity_m_s: [0, "
                          b"0.05], duration_s: 4}\nspeed_scale: 2\n")
    assert errors == [] and y == j
    p = j.scaled_path()  # twice the speed, half the time: the same segment
    assert p.velocity_m_s == [0.0, 0.1] and p.duration_s == 2.0


def test_each_problem_names_its_field():
    bad = {"name": "", "path": {**LINE, "duration_s": -1}, "speed_scale": 3, "colour": "red"}
    j, errors = parse_job(json.dumps(bad).encode())
    assert j is None
    fields = sorted(e.split(": ")[1] for e in errors)
    assert fields == ["colour", "name", "path.duration_s", "speed_scale"], errors
    assert all(e.startswith("job: ") and "allowed" in e for e in errors)


def test_non_finite_numbers_are_refused_where_they_are():
    for word in ("NaN", "Infinity", "-Infinity"):
        text = f'{{"name": "a", "path": {{"kind": "polyline", "speed_m_s": 0.1, ' \
               f'"points_m": [[1, 0], [1, {word}]]}}}}'
        j, errors = parse_job(text.encode())
        assert j is None and errors == [f"job: path.points_m.1.1: {float(word)!r} is not finite "
                                        "(allowed: a finite number)"], errors
    j, errors = parse_job(b"name: a\npath: {kind: line, start_m: [.nan, 0], velocity_m_s: [0, 1],"
                          b" duration_s: 1}")
    assert j is None and errors[0].startswith("job: path.start_m.0: nan is not finite")


def test_malformed_and_not_a_mapping():
    assert parse_job(b'{"name": "a",')[1][0].startswith("job: <document>: bad JSON at line 1")
    assert parse_job(b"[1, 2]")[1] == ["job: <document>: top level is list (allowed: a mapping "
                                       "with name, path, speed_scale, object)"]
    assert parse_job(b"\xff\xfe")[1][0].startswith("job: <payload>: not UTF-8 text at byte 0")
    assert parse_job(b"{" * 100000)[0] is None  # deep nesting: a reply, not a crash


def test_size_limits_are_checked_before_validation():
    big = _job(name="x" * (MAX_JOB_BYTES + 1))
    assert parse_job(big)[1] == [f"job: <payload>: {len(big)} bytes (allowed: at most "
                                 f"{MAX_JOB_BYTES} bytes)"]
    pts = [[1.0, 0.001 * i] for i in range(MAX_WAYPOINTS + 1)]
    doc = {"name": "a", "path": {"kind": "polyline", "speed_m_s": 0.1, "points_m": pts}}
    assert parse_job(json.dumps(doc).encode())[1] == [
        f"job: path.points_m: {MAX_WAYPOINTS + 1} items (allowed: at most {MAX_WAYPOINTS} items)"]
    doc["path"]["points_m"] = pts[:MAX_WAYPOINTS]
    assert parse_job(json.dumps(doc).encode())[1] == []


def test_status_schema_admits_the_idle_status_and_nothing_unknown():
    schema = T.json_schema("job")
    stamp = {"schema": T.SCHEMA, "robot_id": "r", "zid": "z", "seq": 0}
    jsonschema.validate({**idle_status(), **stamp}, schema)
    assert set(schema["properties"]) - set(stamp) == set(JobStatus.__annotations__)
    try:
        jsonschema.validate({**idle_status(), **stamp, "extra": 1}, schema)
    except jsonschema.ValidationError:
        return
    raise AssertionError("an unknown field passed the job topic's schema")
