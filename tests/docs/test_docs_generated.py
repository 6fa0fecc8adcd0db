"""The generated pages of the docs are what their generators give now: the configuration
reference (from the pydantic models), the exit-code table of docs/daemon.md (from
amsipd/runtime/exits.py) and the tables of docs/benchmarks.md (from the reports in docs/bench/).
Each test names the command that regenerates its page."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from pydantic import Field, create_model

from amsipd.runtime.exits import Exit
from amsipd.schema import reference
from amsipd.schema.daemon import LoopSection

# the repository: the folder above this file that holds pyproject.toml (tests/ may be grouped)
ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").exists())
DOCS = ROOT / "docs"


def test_configuration_page_is_current():
    assert (DOCS / "configuration.md").read_text() == reference.render(), (
        "docs/configuration.md is stale: python -m amsipd.schema.reference --write docs")


def test_exit_code_table_is_current():
    page = (DOCS / "daemon.md").read_text()
    assert reference.render_exit_table(reference.EXITS_PY.read_text()) in page, (
        "docs/daemon.md's exit-code table is stale: python -m amsipd.schema.reference --write docs")


def test_every_exit_code_has_its_row_and_meaning():
    rows = reference.exit_codes(reference.EXITS_PY.read_text())
    assert {(code, name) for code, name, _ in rows} == {(int(e), e.name) for e in Exit}
    assert all(meaning for _, _, meaning in rows)


def test_check_fails_on_a_stale_page_and_passes_on_a_fresh_one(tmp_path, capsys):
    shutil.copy(DOCS / "daemon.md", tmp_path / "daemon.md")
    (tmp_path / "configuration.md").write_text(reference.render())
    assert reference.main(["--check", str(tmp_path)]) == 0
    (tmp_path / "configuration.md").write_text(reference.render().replace("K_p", "K_q"))
    assert reference.main(["--check", str(tmp_path)]) == 1
    assert "configuration.md: stale" in capsys.readouterr().err


def test_a_changed_model_changes_the_page(monkeypatch):
    """A new key, its description and its bounds reach the page (so a model change without a
    regenerated page fails the first test)."""
    changed = create_model("LoopSection", __base__=LoopSection, spin_rate_hz=(
        float, Field(7.0, ge=1, le=9, description="a key only this test has")))
    monkeypatch.setattr(reference.DaemonConfig.model_fields["loop"], "annotation", changed)
    page = reference.render()
    assert ("| `loop.spin_rate_hz` | number | Hz | `7` | >= 1, <= 9 | a key only this test has |"
            in page)


def test_every_key_has_a_meaning():
    assert "(no description)" not in reference.render()


def test_units_come_from_the_key_names():
    assert [reference.unit_of(k) for k in ("kp_per_s", "vmax_rad_s", "corner_accel_m_s2",
                                           "dh_m", "hold_s", "frame_rate_hz", "x")] == [
        "1/s", "rad/s", "m/s²", "m", "s", "Hz", ""]


def test_splice_names_the_page_without_markers():
    with pytest.raises(ValueError, match="docs/x.md: no <!-- exit-codes:begin"):
        reference.splice("no markers", "table", "docs/x.md")


# ---------------------------------------------------------------- docs/benchmarks.md

def _bench_report_module():
    """bench/report.py, loaded from its file (bench/ is scripts, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "bench" / "report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmarks_page_and_readme_status_are_current():
    report = _bench_report_module()
    page, block = report.render()
    assert (DOCS / "benchmarks.md").read_text() == page, (
        "docs/benchmarks.md is stale: python bench/report.py --write")
    assert block in (ROOT / "README.md").read_text(), (
        "README.md's status table is stale: python bench/report.py --write")
    assert report.render_timings() in (ROOT / "README.md").read_text(), (
        "README.md's line of fresh-clone times is stale: python bench/report.py --write")


def _index_report(date: str, per_s: float) -> dict:
    arm = {"on_path_per_s": per_s, "random_per_s": per_s, "baseline_per_s": 1000.0,
           "per_s": per_s, "speedup": per_s / 1000.0}
    return {"header": {"bench": "bench_index", "command": "python bench/bench_index.py",
                       "commit": "abc", "date": date}, "detail": {"planar4": arm, "pa10": arm},
            "_path": "docs/bench/x.json"}


def test_the_newest_report_of_a_bench_is_the_one_shown():
    report = _bench_report_module()
    page, block = report.render([_index_report("2026-01-01T00:00:00Z", 2.0e6),
                                 _index_report("2026-02-01T00:00:00Z", 1.5e5)])
    assert "| planar4 | 150,000 |" in page and "2,000,000" not in page
    assert ("| [pa10 index evaluations](docs/benchmarks.md#index) | >= 200,000/s, >= 50 x the "
            "loop | 0.15 M/s, 150 x | **not met** |") in block
    page, _ = report.render([])
    assert 'No report of bench_index yet' in page


def _fresh_report(date: str, seconds: float, target: str = "run") -> dict:
    run = {"target": target, "exit_code": 0, "seconds": seconds, "cpu_s": 120.0, "commit": "abc",
           "parts_s": {"installed": 50.0, "warm-run": 40.0, "command": seconds - 90.0},
           "load_average": {"before": [1.5, 1.0, 1.0], "after": [2.0, 1.0, 1.0]}}
    return {"header": {"bench": "bench_fresh_clone", "command": "python bench/bench_fresh_clone.py",
                       "commit": "abc", "date": date}, "runs": [run], "_path": "docs/bench/x.json"}


def test_the_readme_times_are_the_newest_fresh_clone_runs():
    report = _bench_report_module()
    line = report.timings_line([_fresh_report("2026-01-01T00:00:00Z", 300.0),
                                _fresh_report("2026-02-01T00:00:00Z", 170.0),
                                _fresh_report("2026-01-15T00:00:00Z", 80.0, "test-fast")])
    assert "`make run` 2 min 50 s (CPU 2 min, load average 1.50, abc, 2026-02-01)" in line
    assert "`make test-fast` 1 min 20 s" in line and "5 min" not in line
    _, block = report.render([_fresh_report("2026-02-01T00:00:00Z", 181.0)])
    assert ("| [make run on a fresh clone](docs/benchmarks.md#fresh-clone) | <= 3 min | "
            "3 min 1 s (load average 1.50) | **not met** |") in block
    assert "No fresh-clone measurement yet" in report.timings_line([])


def test_a_report_without_the_common_header_is_refused(tmp_path):
    report = _bench_report_module()
    (tmp_path / "old.json").write_text('{"runs": []}')
    with pytest.raises(ValueError, match="old.json: no report header"):
        report.load_reports(tmp_path)


def _load_bench(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_report_gets_the_common_header(tmp_path):
    reportlib = _load_bench("reportlib")
    run = reportlib.start(argv=[str(ROOT / "bench" / "bench_x.py"), "--seconds", "2 5"])
    probe = {"cycles": 10, "lateness_p50_ms": 0.1, "lateness_p99_ms": 0.2,
             "lateness_max_ms": 9.0, "events": [[1.0, 2.5], [2.0, 1.5]], "scheduler": "normal"}
    report = run.finish({"value": 1, "header": "dropped"}, probe=probe)
    h = report["header"]
    assert list(report) == ["header", "value"]
    assert h["bench"] == "bench_x" and h["command"] == "python bench/bench_x.py --seconds '2 5'"
    assert h["commit"] and h["date"].endswith("Z") and h["machine"]["cpus"]
    assert len(h["load_average"]["before"]) == 3 and len(h["load_average"]["after"]) == 3
    assert h["probe"]["stalls_ge_2ms"] == 1 and h["probe"]["lateness_max_ms"] == 9.0
    reportlib.write(report, tmp_path / "sub" / "r.json")
    assert (tmp_path / "sub" / "r.json").read_text().startswith('{\n "header"')


def test_the_worst_probe_of_several_runs():
    reportlib = _load_bench("reportlib")
    assert reportlib.worst_probe([{"p99_ms": 0.2, "max_ms": 7.0},
                                  {"lateness_p99_ms": 0.3, "lateness_max_ms": 5.0}, None]) == {
        "lateness_p99_ms": 0.3, "lateness_max_ms": 7.0, "of": "the runs' worst"}
    assert reportlib.worst_probe([None, {}]) is None


def test_every_bench_writes_its_report_through_reportlib():
    """Each bench script (not the helpers the fault bench takes its kinds from) calls the
    common header and can write its report to a file."""
    benches = sorted(p for p in (ROOT / "bench").glob("*.py")
                     if p.stem.startswith("bench_") or p.stem == "probe")
    assert len(benches) >= 10
    for path in benches:
        text = path.read_text()
        assert "reportlib.start(" in text and ".finish(" in text and "reportlib.write(" in text, (
            f"{path.relative_to(ROOT)}: its report does not go through bench/reportlib.py")
