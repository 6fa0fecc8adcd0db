"""The ``amsipd`` command line, driven in-process through ``amsipd.cli.main`` (plus one
subprocess run of ``python -m amsipd.cli`` to show the real exit code and no traceback)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from amsipd.cli import main
from helpers import ROOT as REPO

ROOT = REPO / "config"
Q4 = "0.3,0.5,-0.4,0.2"


def run(capsys, *argv):
    """(exit code, stdout, stderr) of ``amsipd ARGV...``."""
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def run_json(capsys, *argv):
    rc, out, err = run(capsys, *argv, "--json")
    assert rc == 0, err
    assert "Traceback" not in err
    return json.loads(out)


def assert_user_error(rc, out, err, *contains):
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    for text in contains:
        assert text in lines[0], (text, lines[0])
    assert "(allowed:" in lines[0] or "no such" in lines[0], lines[0]
    return lines[0]




# --------------------------------------------------------------------------- index


def test_index_json(capsys):
    r = run_json(capsys, "index", "--scene", "paper-planar4", "--q", Q4)
    assert isinstance(r, dict)
    assert set(r) == {"E", "U", "S", "V"}
    assert len(r["V"]) == 3  # AMSI points 1, 2, 3 of the planar 4-link arm
    assert all(isinstance(r[k], float) for k in "EUS")
    assert r["S"] == pytest.approx(r["E"] + r["U"], rel=1e-12, abs=1e-12)
    assert r["E"] >= 0 and r["U"] <= 0


def test_index_repeated_q_gives_a_list(capsys):
    rows = run_json(capsys, "index", "--scene", "paper-planar4", "--q", Q4, "--q", "0,0,0,0",
                    "--q", "1,-1,1,-1")
    assert isinstance(rows, list) and len(rows) == 3
    single = run_json(capsys, "index", "--scene", "paper-planar4", "--q", Q4)
    for key in "EUS":
        assert rows[0][key] == pytest.approx(single[key])
    assert rows[0]["V"] == pytest.approx(single["V"])
    for r in rows:
        assert set(r) == {"E", "U", "S", "V"} and len(r["V"]) == 3
        assert r["S"] == pytest.approx(r["E"] + r["U"])


@pytest.mark.parametrize("argv", [["--q", "-1,2,-1,0.5"], ["--q=-1,2,-1,0.5"]], ids=["space", "equals"])
def test_index_negative_first_value(capsys, argv):
    r = run_json(capsys, "index", "--scene", "paper-planar4", *argv)
    assert set(r) == {"E", "U", "S", "V"}
    assert r["S"] == pytest.approx(r["E"] + r["U"])


def test_index_negative_values_equal_positive_spelling(capsys):
    a = run_json(capsys, "index", "--scene", "paper-planar4", "--q", "-1,2,-1,0.5")
    b = run_json(capsys, "index", "--scene", "paper-planar4", "--q", "-1.0, 2.0, -1.0, 0.5")
    assert a == b


def test_index_table(capsys):
    rc, out, err = run(capsys, "index", "--scene", "paper-planar4", "--q", Q4)
    assert rc == 0 and err == ""
    header = out.splitlines()[0].split()
    assert header[-4:] == ["E", "U", "S", "V"]
    assert "0.3,0.5,-0.4,0.2" in out


@pytest.mark.parametrize("q", ["1,2", "0.1,0.2,0.3,0.4,0.5"], ids=["too-few", "too-many"])
def test_index_wrong_number_of_joints(capsys, q):
    rc, out, err = run(capsys, "index", "--scene", "paper-planar4", "--q", q)
    line = assert_user_error(rc, out, err, "--q", "4 joints")
    assert line.startswith("--q ")
    assert out == ""


def test_index_wrong_number_among_several_q(capsys):
    rc, out, err = run(capsys, "index", "--scene", "paper-planar4", "--q", Q4, "--q", "1,2,3")
    assert_user_error(rc, out, err, "--q", "3 values")
    assert out == ""


def test_index_not_a_number(capsys):
    """argparse rejects it: exit 2 with a usage line naming --q, no traceback."""
    with pytest.raises(SystemExit) as ei:
        main(["index", "--scene", "paper-planar4", "--q", "1,x,2,3"])
    assert ei.value.code == 2
    err = capsys.readouterr().err
    assert "--q" in err and "Traceback" not in err


def test_index_unknown_scene(capsys):
    rc, out, err = run(capsys, "index", "--scene", "no-such-scene", "--q", Q4)
    assert_user_error(rc, out, err, "no-such-scene", "no such scene")


def test_index_unknown_scene_path(capsys, tmp_path):
    rc, out, err = run(capsys, "index", "--scene", str(tmp_path / "gone.yaml"), "--q", Q4)
    assert_user_error(rc, out, err, "gone.yaml", "no such scene")


def test_index_invalid_scene_file(capsys, tmp_path):
    (tmp_path / "robots").mkdir()
    (tmp_path / "scenes").mkdir()
    (tmp_path / "robots" / "planar4.yaml").write_text((ROOT / "robots" / "planar4.yaml").read_text())
    data = yaml.safe_load((ROOT / "scenes" / "paper-planar4.yaml").read_text())
    data["preview_s"] = -1
    scene = tmp_path / "scenes" / "bad.yaml"
    scene.write_text(yaml.safe_dump(data))
    rc, out, err = run(capsys, "index", "--scene", str(scene), "--q", Q4)
    line = assert_user_error(rc, out, err, "preview_s")
    assert line.startswith(f"{scene}: preview_s: ")


def test_index_pa10(capsys):
    r = run_json(capsys, "index", "--scene", "paper-pa10", "--q", "0,0.3,0,0.5,0,0.2,0")
    assert set(r) == {"E", "U", "S", "V"}
    assert len(r["V"]) == 2  # elbow and wrist
    assert r["S"] == pytest.approx(r["E"] + r["U"])


def test_index_pa10_wrong_number_of_joints(capsys):
    rc, out, err = run(capsys, "index", "--scene", "paper-pa10", "--q", Q4)
    assert_user_error(rc, out, err, "--q", "7 joints")


# --------------------------------------------------------------------------- scan


def test_scan_planar_point_c(capsys):
    r = run_json(capsys, "scan", "--scene", "paper-planar4", "--s", "1.5", "--grid", "361")
    assert 2.7 < r["S_max"] < 5.3
    assert r["target"] == pytest.approx([0.85, 0.65], abs=1e-12)  # point C
    assert len(r["q"]) == 4
    assert r["E"] + r["U"] == pytest.approx(r["S_max"], rel=1e-12)
    assert r["s"] == 1.5


def test_scan_t0_equals_s0(capsys):
    a = run_json(capsys, "scan", "--scene", "paper-planar4", "--t", "0", "--grid", "91")
    b = run_json(capsys, "scan", "--scene", "paper-planar4", "--s", "0", "--grid", "91")
    for key in ("target", "S_max", "E", "U", "q", "s"):
        assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-12), key
    assert a["target"] == pytest.approx([0.10, 1.40])  # point A


def test_scan_vertices_table(capsys):
    rc, out, err = run(capsys, "scan", "--scene", "paper-planar4", "--vertices", "--grid", "91")
    assert rc == 0 and "Traceback" not in err
    labels = [line.split()[0] for line in out.splitlines()[3:] if line.strip()]
    assert labels == list("ABCDEF")
    assert "S_max" in out and "paper-planar4" in out


def test_scan_vertices_json(capsys):
    rows = run_json(capsys, "scan", "--scene", "paper-planar4", "--vertices", "--grid", "61")
    assert [r["s"] for r in rows] == pytest.approx([0, 0.75, 1.5, 2.25, 3.0, 3.75])
    assert rows[2]["target"] == pytest.approx([0.85, 0.65])


@pytest.mark.parametrize("where", [["--s", "99"], ["--s", "-1"], ["--t", "51"], ["--t", "-0.5"]],
                         ids=["s-beyond-end", "s-negative", "t-beyond-end", "t-negative"])
def test_scan_off_path(capsys, where):
    rc, out, err = run(capsys, "scan", "--scene", "paper-planar4", *where, "--grid", "11")
    assert_user_error(rc, out, err, "off the path", "--s/--t")
    assert out == ""


def test_scan_unknown_scene(capsys):
    rc, out, err = run(capsys, "scan", "--scene", "no-such-scene", "--s", "0")
    assert_user_error(rc, out, err, "no such scene")


def test_scan_pa10(capsys):
    r = run_json(capsys, "scan", "--scene", "paper-pa10", "--t", "10", "--grid", "3000")
    assert r["S_max"] > 0
    assert r["target"] == pytest.approx([-0.7, 0.0, 0.7], abs=1e-12)
    assert len(r["q"]) == 7
    assert r["E"] + r["U"] == pytest.approx(r["S_max"])
    assert r["s"] == pytest.approx(0.5)  # 10 s at 0.05 m/s


def test_table_output_follows_sys_stdout(capsys):
    rc, out, err = run(capsys, "index", "--scene", "paper-planar4", "--q", Q4)
    assert rc == 0
    assert "0.3,0.5,-0.4,0.2" in out


# --------------------------------------------------------------------------- the real process


def test_module_entry_point_check_config_exit_code(tmp_path):
    """``python -m amsipd.cli check-config BAD`` exits 2 with one line per problem, no traceback."""
    data = yaml.safe_load((ROOT / "robots" / "planar4.yaml").read_text())
    data["links_m"][1] = -1.0
    data["joints"][0]["velocity_limit"] = 1.0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    p = subprocess.run([sys.executable, "-m", "amsipd.cli", "check-config", str(bad)],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 2, lines
    assert all(line.startswith(f"{bad}: ") and "(allowed:" in line for line in lines)
    assert {line.split(": ")[1] for line in lines} == {"links_m.1", "joints.0.velocity_limit"}


@pytest.mark.parametrize("section,key,value,expect", [
    ("camera", "view_w_m", -1.6, "camera.config: SimCamera: view_w_m: -1.6 is not valid (allowed:"),
    ("camera", "zoom", 2, "camera.config: SimCamera: unknown config key(s) zoom (allowed:"),
    ("driver", "time_constant_s", "fast", "driver.config: "),
])
def test_check_config_runs_the_drivers_own_checks(tmp_path, capsys, section, key, value, expect):
    """A bad driver or camera section fails check-config (not only the start): the drivers are
    looked up and constructed, nothing is opened."""
    data = yaml.safe_load((ROOT / "planar4_camera.yaml").read_text())
    data["camera"]["calibration"] = str(ROOT / "cameras" / "sim_camera.yaml")
    data[section]["config"][key] = value
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    rc, out, err = run(capsys, "check-config", str(bad))
    assert_user_error(rc, out, err, f"{bad}: {expect}")
    good = tmp_path / "good.yaml"
    data = yaml.safe_load((ROOT / "planar4_camera.yaml").read_text())
    data["camera"]["calibration"] = "nowhere.yaml"
    good.write_text(yaml.safe_dump(data))
    rc, out, err = run(capsys, "check-config", str(good))
    assert_user_error(rc, out, err, f"{good}: camera.calibration: ", "nowhere.yaml")
