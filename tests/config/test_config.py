"""``amsipd check-config FILE...`` and the configuration loader.

Requirement: exit 0 when every file is valid; exit 2 and one line per problem,
``FILE: dotted.path: what is wrong (allowed: ...)``, for any invalid file; never a traceback for a
user error.

Bad files are built in ``tmp_path`` from the shipped YAML files: load, mutate, dump. Scenes go
to ``tmp/scenes/`` with the shipped robots copied to ``tmp/robots/``, so that ``robot: planar4``
resolves to ``../robots/planar4.yaml`` next to them.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest
import yaml

from amsipd.cli import main
from amsipd.schema.loading import LoadedScene, load_scene
from amsipd.errors import ConfigError, SceneNotFoundError
from helpers import ROOT as REPO

ROOT = REPO / "config"
ROBOT_FILES = sorted((ROOT / "robots").glob("*.yaml"))
SCENE_FILES = sorted((ROOT / "scenes").glob("*.yaml"))
SHIPPED = {p.stem: yaml.safe_load(p.read_text()) for p in ROBOT_FILES + SCENE_FILES}
ROBOTS = {p.stem for p in ROBOT_FILES}
RAW = object()  # base of a case whose file is raw text rather than a mutated shipped file
MISSING = object()  # base of a case whose file does not exist


# --------------------------------------------------------------------------- helpers


def _walk(data, dotted: str):
    keys = [int(k) if k.lstrip("-").isdigit() else k for k in dotted.split(".")]
    for k in keys[:-1]:
        data = data[k]
    return data, keys[-1]


def setv(dotted: str, value):
    """A mutation: set the value at a dotted path (creating the last key if needed)."""

    def mutate(data):
        parent, key = _walk(data, dotted)
        parent[key] = copy.deepcopy(value)

    return mutate


def delv(dotted: str):
    """A mutation: delete the value at a dotted path."""

    def mutate(data):
        parent, key = _walk(data, dotted)
        del parent[key]

    return mutate


def both(*mutations):
    def mutate(data):
        for m in mutations:
            m(data)

    return mutate


def workdir(tmp_path: Path) -> Path:
    """tmp/robots/ with the shipped robots, and an empty tmp/scenes/."""
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "scenes").mkdir(exist_ok=True)
    for p in ROBOT_FILES + sorted((ROOT / "robots").glob("*.urdf")):  # a urdf robot's URDF beside it
        shutil.copy(p, tmp_path / "robots" / p.name)
    return tmp_path


def write(tmp_path: Path, base: str, mutate=None, name: str = "bad.yaml") -> Path:
    """Dump a mutated copy of the shipped file ``base`` into tmp/robots/ or tmp/scenes/."""
    d = workdir(tmp_path)
    data = copy.deepcopy(SHIPPED[base])
    if mutate is not None:
        mutate(data)
    path = d / ("robots" if base in ROBOTS else "scenes") / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def check(capsys, *paths, json_out: bool = False):
    """Run ``amsipd check-config`` in-process: (exit code, stdout, stderr lines)."""
    argv = ["check-config", *(str(p) for p in paths)] + (["--json"] if json_out else [])
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, [line for line in err.splitlines() if line.strip()]


def dotted_of(line: str, path: Path) -> str:
    prefix = f"{path}: "
    assert line.startswith(prefix), (line, prefix)
    rest = line[len(prefix):]
    assert ": " in rest, line
    return rest.split(": ", 1)[0]


def assert_problem_lines(rc, out, lines, path: Path, dotted: str, contains=()):
    assert rc == 2, (rc, out, lines)
    assert lines, "no problem reported on stderr"
    for line in lines:
        assert "Traceback" not in line
        assert line.startswith(f"{path}: "), line
        assert "(allowed:" in line, line
    assert dotted in [dotted_of(line, path) for line in lines], lines
    hit = [line for line in lines if dotted_of(line, path) == dotted]
    for text in contains:
        assert any(text in line for line in hit), (text, hit)


# --------------------------------------------------------------------------- the kinds of bad file

_points3d = [p + [0.5] for p in SHIPPED["paper-planar4"]["path"]["points_m"]]

BAD = [
    # --- the document itself
    pytest.param(RAW, "name: [planar4, oops\nkind: planar\n", "<document>", ("bad YAML", "line 2"),
                 id="bad-yaml-syntax"),
    pytest.param(RAW, "name: planar4\n\tkind: planar\n", "<document>", ("bad YAML",), id="bad-yaml-tab"),
    pytest.param(RAW, "a: 1\n---\nb: 2\n", "<document>", ("bad YAML",), id="bad-yaml-two-documents"),
    pytest.param(RAW, "- planar4\n- 1.0\n", "<document>", ("top level is list",), id="top-level-list"),
    pytest.param(RAW, "just a string\n", "<document>", ("top level is str",), id="top-level-scalar"),
    pytest.param(RAW, "", "<document>", ("top level",), id="empty-file"),
    pytest.param(RAW, "foo: 1\nbar: 2\n", "<document>", ("not a robot, scene or daemon file",),
                 id="neither-robot-nor-scene"),
    pytest.param(MISSING, None, "<file>", ("cannot read",), id="nonexistent-file"),
    # --- missing fields
    pytest.param("planar4", delv("joints"), "joints", ("required field is missing",),
                 id="missing-robot-joints"),
    pytest.param("planar4", delv("kind"), "kind", ("required field is missing",),
                 id="missing-robot-kind"),
    pytest.param("pa10", delv("name"), "name", ("required field is missing",), id="missing-robot-name"),
    pytest.param("paper-planar4", delv("preview_s"), "preview_s", ("required field is missing",),
                 id="missing-scene-preview_s"),
    pytest.param("paper-planar4", delv("potential.v0"), "potential.v0", ("required field is missing",),
                 id="missing-nested-potential.v0"),
    pytest.param("paper-pa10", delv("path.duration_s"), "path.duration_s", ("kind line needs it",),
                 id="line-path-missing-duration_s"),
    # --- unknown fields, and the message lists the allowed ones
    pytest.param("planar4", setv("amsi_point", [1, 2, 3]), "amsi_point",
                 ("unknown field", "amsi_points", "links_m", "joints", "specified_points"),
                 id="unknown-top-level-field"),
    pytest.param("planar4", setv("joints.0.velocity_limit", 1.0), "joints.0.velocity_limit",
                 ("unknown field", "name", "position_limits_deg", "velocity_limit_rad_s"),
                 id="unknown-nested-field"),
    pytest.param("paper-planar4", setv("potential.dh", 0.1), "potential.dh",
                 ("unknown field", "dh_m", "v0"), id="unknown-scene-nested-field"),
    pytest.param("paper-planar4", setv("path.duration_s", 5.0), "path.duration_s",
                 ("does not belong to kind polyline", "points_m", "speed_m_s"),
                 id="field-of-the-other-path-kind"),
    # --- wrong types
    pytest.param("planar4", setv("links_m.1", "long"), "links_m.1", ("'long'", "a number"),
                 id="wrong-type-string-for-number"),
    pytest.param("paper-planar4", setv("potential.v0", "low"), "potential.v0", ("a number",),
                 id="wrong-type-scene-number"),
    pytest.param("planar4", setv("name", 5), "name", ("a string",), id="wrong-type-number-for-string"),
    pytest.param("planar4", setv("joints.0", "q1"), "joints.0", ("a mapping",),
                 id="wrong-type-string-for-mapping"),
    pytest.param("planar4", setv("joints.0.position_limits_deg", "wide"), "joints.0.position_limits_deg",
                 ("a list of 2 numbers",), id="wrong-type-string-for-pair"),
    pytest.param("planar4", setv("links_m.0", True), "links_m.0", ("a number",),
                 id="wrong-type-bool-for-number"),
    pytest.param("paper-planar4", setv("potential.v", [-10, float("nan"), -1]), "potential.v.1",
                 ("not finite",), id="nan-number"),
    pytest.param("paper-planar4", setv("preview_s", float("inf")), "preview_s", ("not finite",),
                 id="infinite-number"),
    # --- out of range
    pytest.param("planar4", setv("links_m.1", -1.0), "links_m.1", ("out of range", "> 0"),
                 id="negative-link-length"),
    pytest.param("planar4", setv("links_m.3", 0.0), "links_m.3", ("out of range",), id="zero-link-length"),
    pytest.param("planar4", setv("joints.2.velocity_limit_rad_s", 0), "joints.2.velocity_limit_rad_s",
                 ("out of range", "> 0"), id="zero-velocity-limit"),
    pytest.param("pa10", setv("joints.6.velocity_limit_rad_s", -2.0), "joints.6.velocity_limit_rad_s",
                 ("out of range",), id="negative-velocity-limit"),
    pytest.param("planar4", setv("joints.2.position_limits_deg", [90, -90]), "joints.2.position_limits_deg",
                 ("low", "high"), id="joint-limit-low-above-high"),
    pytest.param("planar4", setv("joints.0.position_limits_deg", [-90, 0, 90]),
                 "joints.0.position_limits_deg", ("items",), id="joint-limit-three-values"),
    pytest.param("paper-planar4", setv("potential.v", [-2, -10, -1]), "potential.v",
                 ("not increasing towards 0", "v0 < v1"), id="v-not-increasing"),
    pytest.param("paper-planar4", setv("potential.v", [-10, -2, 0]), "potential.v",
                 ("not increasing towards 0",), id="v-ending-at-zero"),
    pytest.param("paper-pa10", setv("potential.v", [-10, -2, 1]), "potential.v",
                 ("not increasing towards 0",), id="v-ending-positive"),
    pytest.param("paper-planar4", setv("potential.v0", -5), "potential.v", ("v0",), id="v0-not-below-v1"),
    pytest.param("paper-planar4", setv("potential.v", []), "potential.v", ("at least 1",), id="v-empty"),
    pytest.param("paper-planar4", setv("potential.dh_m", 0), "potential.dh_m", ("out of range", "> 0"),
                 id="dh_m-zero"),
    pytest.param("paper-pa10", setv("potential.dh_m", -0.1), "potential.dh_m", ("out of range",),
                 id="dh_m-negative"),
    pytest.param("paper-planar4", setv("preview_s", -1.0), "preview_s", ("out of range", ">= 0"),
                 id="negative-preview_s"),
    pytest.param("planar4", setv("specified_points.per_link", 0), "specified_points.per_link",
                 ("out of range",), id="per_link-zero"),
    pytest.param("planar4", setv("specified_points.links.0.from_frame", -1),
                 "specified_points.links.0.from_frame", ("out of range", ">= 0"), id="negative-from_frame"),
    # --- wrong literals
    pytest.param("planar4", setv("kind", "spherical"), "kind", ("'spherical'", "planar", "dh"),
                 id="robot-kind-spherical"),
    pytest.param("paper-planar4", setv("path.kind", "spline"), "path.kind", ("'spline'", "polyline", "line"),
                 id="path-kind-spline"),
    # --- model-level checks
    pytest.param("paper-pa10", setv("object.boxes.0.max_m", [-0.95, 0.70, 0.30]), "object.boxes.0",
                 ("min_m", "max_m", "min < max"), id="box-min-not-below-max"),
    pytest.param("paper-planar4", setv("object.boxes", SHIPPED["paper-pa10"]["object"]["boxes"]), "object",
                 ("exactly one of polygon_m, boxes",), id="object-polygon-and-boxes"),
    pytest.param("paper-planar4", setv("object.polygon_m", [[0.0, 0.0], [1.0, 1.0]]), "object.polygon_m",
                 ("2 items", "at least 3"), id="polygon-two-points"),
    pytest.param("paper-planar4", lambda d: d["path"]["points_m"].insert(1, [0.10, 1.40]), "path.points_m",
                 ("repeated point",), id="path-repeated-point"),
    pytest.param("planar4", setv("dh", SHIPPED["pa10"]["dh"][:4]), "links_m", ("no dh",),
                 id="planar-robot-with-dh"),
    pytest.param("pa10", setv("links_m", [0.3] * 7), "dh", ("no links_m",), id="dh-robot-with-links_m"),
    pytest.param("planar4", lambda d: d["joints"].pop(), "joints", ("3 joints for 4 links",),
                 id="joints-not-links"),
    pytest.param("planar4", setv("amsi_points", [1, 2, 4]), "amsi_points.2", ("hand", "1..3"),
                 id="amsi_points-hand-frame"),
    pytest.param("planar4", setv("specified_points.links.1.from_frame", 2), "specified_points.links.1",
                 ("2->2", "from_frame < to_frame"), id="segment-from-not-below-to"),
    # --- cross-file checks (scene against its robot)
    pytest.param("paper-planar4", setv("path.points_m", _points3d), "path", ("3D", "2D robot planar4"),
                 id="3d-path-for-planar-robot"),
    pytest.param("paper-planar4", setv("object", SHIPPED["paper-pa10"]["object"]), "object",
                 ("3D object", "planar4"), id="3d-object-for-planar-robot"),
    pytest.param("paper-planar4", setv("robot", "nosuchrobot"), "robot", ("no robot file", "nosuchrobot.yaml"),
                 id="scene-robot-file-missing"),
    pytest.param("paper-pa10", setv("robot", "../robots/gone.yaml"), "robot", ("no robot file",),
                 id="scene-robot-path-missing"),
]


@pytest.mark.parametrize("base, mutate, dotted, contains", BAD)
def test_bad_file(tmp_path, capsys, base, mutate, dotted, contains):
    if base is RAW:
        path = workdir(tmp_path) / "robots" / "bad.yaml"
        path.write_text(mutate)
    elif base is MISSING:
        path = tmp_path / "robots" / "nosuch.yaml"
    else:
        path = write(tmp_path, base, mutate)
    rc, out, lines = check(capsys, path)
    assert_problem_lines(rc, out, lines, path, dotted, contains)
    assert "valid" not in out


def test_at_least_ten_kinds_of_bad_file():
    assert len({p.id for p in BAD}) == len(BAD) >= 10


def test_not_utf8_is_a_problem_line_not_a_traceback(tmp_path, capsys):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"name: \xff\xfe planar4\nkind: planar\n")
    rc, out, lines = check(capsys, path)
    assert rc == 2
    assert lines and all(line.startswith(f"{path}: ") and "(allowed:" in line for line in lines)


def test_numeric_string_is_a_wrong_type(tmp_path, capsys):
    """A string where a number is, even if it looks like one ('1.0'), is a wrong type."""
    path = write(tmp_path, "planar4", setv("links_m.0", "1.0"))
    rc, out, lines = check(capsys, path)
    assert_problem_lines(rc, out, lines, path, "links_m.0", ("a number",))


@pytest.mark.parametrize("base, dotted, value", [
    ("paper-planar4", "potential.v", "abc"),
    ("planar4", "joints", 5),
])
def test_list_description_reads_well(tmp_path, capsys, base, dotted, value):
    path = write(tmp_path, base, setv(dotted, value))
    rc, out, lines = check(capsys, path)
    assert rc == 2 and len(lines) == 1
    assert "a list of a " not in lines[0]
    assert "_ss" not in lines[0] and "numberss" not in lines[0]


# --------------------------------------------------------------------------- several problems / files


def test_two_problems_give_two_lines(tmp_path, capsys):
    path = write(tmp_path, "planar4", both(setv("links_m.0", -1.0),
                                           setv("joints.1.velocity_limit_rad_s", 0)))
    rc, out, lines = check(capsys, path)
    assert rc == 2
    assert len(lines) == 2, lines
    assert sorted(dotted_of(line, path) for line in lines) == ["joints.1.velocity_limit_rad_s", "links_m.0"]
    assert all("(allowed:" in line for line in lines)


def test_two_problems_in_a_scene_give_two_lines(tmp_path, capsys):
    path = write(tmp_path, "paper-planar4", both(setv("preview_s", -1.0), setv("potential.dh_m", 0)))
    rc, out, lines = check(capsys, path)
    assert rc == 2
    assert sorted(dotted_of(line, path) for line in lines) == ["potential.dh_m", "preview_s"]


def test_one_good_one_bad_reports_only_the_bad(tmp_path, capsys):
    good = ROBOT_FILES[0]
    bad = write(tmp_path, "planar4", setv("links_m.1", -1.0))
    rc, out, lines = check(capsys, good, bad)
    assert rc == 2
    assert len(lines) == 1
    assert lines[0].startswith(f"{bad}: links_m.1: ")
    assert not any(str(good) in line for line in lines)


def test_every_bad_file_of_several_is_reported(tmp_path, capsys):
    bad_robot = write(tmp_path, "planar4", setv("kind", "spherical"))
    bad_scene = write(tmp_path, "paper-planar4", setv("preview_s", -1.0))
    rc, out, lines = check(capsys, bad_robot, *SCENE_FILES, bad_scene)
    assert rc == 2
    assert [line.split(": ", 1)[0] for line in lines] == [str(bad_robot), str(bad_scene)]


def test_problem_in_the_robot_of_a_scene_names_the_robot_file(tmp_path, capsys):
    scene = write(tmp_path, "paper-planar4")
    robot = tmp_path / "robots" / "planar4.yaml"
    data = copy.deepcopy(SHIPPED["planar4"])
    data["links_m"][2] = -0.5
    robot.write_text(yaml.safe_dump(data))
    rc, out, lines = check(capsys, scene)
    assert rc == 2
    assert lines and all(line.startswith(f"{robot}: links_m.2: ") for line in lines), lines


# --------------------------------------------------------------------------- good files


@pytest.mark.parametrize("path", ROBOT_FILES + SCENE_FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_file_is_valid(capsys, path):
    rc, out, lines = check(capsys, path)
    assert (rc, lines) == (0, [])
    assert "1 file(s) valid" in out


def test_all_shipped_files_at_once_are_valid(capsys):
    files = ROBOT_FILES + SCENE_FILES
    assert len(ROBOT_FILES) >= 2 and len(SCENE_FILES) >= 2
    rc, out, lines = check(capsys, *files)
    assert (rc, lines) == (0, [])
    assert f"{len(files)} file(s) valid" in out


def test_round_tripped_shipped_files_are_valid(tmp_path, capsys):
    """The unmutated dump is valid, so every failure above comes from its one mutation."""
    paths = [write(tmp_path, base, name=f"{base}.yaml") for base in SHIPPED]
    rc, out, lines = check(capsys, *paths)
    assert (rc, lines) == (0, [])


def test_scene_robot_as_relative_path(tmp_path, capsys):
    path = write(tmp_path, "paper-planar4", setv("robot", "../robots/planar4.yaml"))
    rc, out, lines = check(capsys, path)
    assert (rc, lines) == (0, [])


# --------------------------------------------------------------------------- --json


def test_json_bad(tmp_path, capsys):
    bad = write(tmp_path, "planar4", both(setv("links_m.0", -1.0), setv("joints.0.velocity_limit", 1)))
    rc, out, lines = check(capsys, ROBOT_FILES[0], bad, json_out=True)
    assert rc == 2
    assert lines == []  # everything goes to stdout as JSON
    doc = json.loads(out)
    assert doc["ok"] is False
    assert len(doc["problems"]) == 2
    assert all(p.startswith(f"{bad}: ") and "(allowed:" in p for p in doc["problems"])
    rc2, _, text_lines = check(capsys, ROBOT_FILES[0], bad)
    assert text_lines == doc["problems"]


def test_json_good(capsys):
    rc, out, lines = check(capsys, *ROBOT_FILES, *SCENE_FILES, json_out=True)
    assert rc == 0
    assert json.loads(out) == {"ok": True, "problems": []}


# --------------------------------------------------------------------------- load_scene


def test_load_scene_by_name():
    ls = load_scene("paper-planar4")
    assert isinstance(ls, LoadedScene)
    assert ls.scene.name == "paper-planar4"
    assert ls.robot.name == "planar4" and ls.robot.n == 4 and ls.robot.m == 2
    assert ls.scene_file.name == "paper-planar4.yaml" and ls.scene_file.is_file()
    assert ls.robot_file.resolve() == (ROOT / "robots" / "planar4.yaml").resolve()


def test_load_scene_by_path():
    ls = load_scene(str(ROOT / "scenes" / "paper-pa10.yaml"))
    assert ls.scene.name == "paper-pa10"
    assert ls.robot.name == "pa10" and ls.robot.n == 7 and ls.robot.m == 3
    assert ls.robot_file.resolve() == (ROOT / "robots" / "pa10.yaml").resolve()


def test_load_scene_by_tmp_path_with_relative_robot(tmp_path):
    path = write(tmp_path, "paper-planar4", both(setv("name", "mine"), setv("robot", "../robots/planar4.yaml")),
                 name="mine.yaml")
    ls = load_scene(str(path))
    assert ls.scene.name == "mine"
    assert ls.robot_file.resolve() == (tmp_path / "robots" / "planar4.yaml").resolve()


def test_no_such_scene_lists_what_it_tried():
    with pytest.raises(SceneNotFoundError) as ei:
        load_scene("no-such-scene")
    err = ei.value
    assert isinstance(err, ConfigError)
    assert len(err.problems) == 1
    line = err.problems[0]
    assert line.startswith("no-such-scene: no such scene")
    assert str(ROOT / "scenes" / "no-such-scene.yaml") in line
    assert str(Path.cwd() / "config" / "scenes" / "no-such-scene.yaml") in line


def test_no_such_scene_path_lists_the_path(tmp_path):
    missing = tmp_path / "gone.yaml"
    with pytest.raises(SceneNotFoundError) as ei:
        load_scene(str(missing))
    assert str(missing) in ei.value.problems[0]


def test_load_scene_of_bad_file_raises_config_error(tmp_path):
    path = write(tmp_path, "paper-planar4", setv("potential.v", [-2, -10, -1]))
    with pytest.raises(ConfigError) as ei:
        load_scene(str(path))
    assert not isinstance(ei.value, SceneNotFoundError)
    assert [dotted_of(p, path) for p in ei.value.problems] == ["potential.v"]


def test_scene_name_resolves_against_the_current_cwd(tmp_path, monkeypatch):
    (tmp_path / "config").mkdir()
    write(tmp_path / "config", "paper-planar4", setv("name", "cwd-scene"), name="cwd-scene.yaml")
    monkeypatch.chdir(tmp_path)
    assert load_scene("cwd-scene").scene.name == "cwd-scene"
