"""The docs hold together: every relative link in the README, the docs and the READMEs beside
the code resolves (the file, and the heading an anchor names); the README stays short and names
only make targets and amsipd commands that exist; what code, configs and tests cite of the docs
exists, and none of them cites a README section; the site builds with ``mkdocs build
--strict``."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

# the repository: the folder above this file that holds pyproject.toml (tests/ may be grouped)
ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").exists())
README = ROOT / "README.md"
PAGES = sorted({README, ROOT / "CHANGELOG.md", *ROOT.glob("docs/**/*.md"),
                *ROOT.glob("drivers/*/*.md"), *ROOT.glob("config/*/README.md"),
                ROOT / "bench" / "README.md"})
# where code, configurations and tests live (what may cite the docs)
CODE = sorted(p for pattern in ("amsipd/**/*.py", "hal/**/*.py", "drivers/**/*.py",
                                "ros2_zenoh/**/*.py", "bench/*.py", "tests/**/*.py",
                                "config/**/*.yaml", "config/*.service", ".ci/*")
              for p in ROOT.glob(pattern) if p.is_file()) + [ROOT / "pyproject.toml",
                                                            ROOT / "Makefile"]

LINK = re.compile(r"(?<!\\)\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
CODE_SPAN = re.compile(r"`[^`\n]*`")


def text_of(page: Path) -> str:
    """A page's Markdown without its code blocks and code spans (no links live there)."""
    return CODE_SPAN.sub("", FENCE.sub("", page.read_text()))


def slug(heading: str) -> str:
    """The anchor of a heading, as Python-Markdown's toc (mkdocs) and GitHub make it."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text
    text = text.replace("`", "").replace("*", "")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def headings(page: Path) -> list[str]:
    return [m.group(2).strip() for m in re.finditer(r"^(#{1,6})\s+(.+?)\s*#*$",
                                                    FENCE.sub("", page.read_text()), re.M)]


def anchors(page: Path) -> set[str]:
    return {slug(h) for h in headings(page)}


def links(page: Path) -> list[str]:
    return [m.group(1) for m in LINK.finditer(text_of(page))]


def broken(page: Path, target: str) -> str | None:
    if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, mailto:, ...: not ours to check
        return None
    path, _, anchor = target.partition("#")
    dest = (page.parent / path).resolve() if path else page
    name = page.relative_to(ROOT) if page.is_relative_to(ROOT) else page
    if not dest.exists():
        return f"{name}: link {target}: no file {path}"
    if path and page.is_relative_to(ROOT) and not dest.is_relative_to(ROOT):
        return f"{name}: link {target}: outside the repository"
    if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
        return f"{name}: link {target}: {dest.name} has no heading #{anchor}"
    return None


def test_the_pages_are_found():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    for page in ("README.md", "CHANGELOG.md", "docs/index.md", "docs/architecture.md",
                 "docs/method.md", "docs/spec.md", "docs/daemon.md", "docs/configuration.md",
                 "docs/camera.md", "docs/viewing.md", "docs/telemetry.md", "docs/install.md",
                 "docs/benchmarks.md", "docs/notes.md", "docs/writing-a-driver.md",
                 "drivers/pa10_sim/README.md", "drivers/pa10_can/README.md",
                 "drivers/opencv_camera/README.md", "bench/README.md"):
        assert page in names


def test_every_relative_link_resolves():
    problems = [b for page in PAGES for t in links(page) if (b := broken(page, t))]
    assert not problems, "\n".join(problems)


def test_the_link_check_sees_a_broken_link(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Top\n\n## A section\n\n[ok](#a-section) [bad](#no-such) [gone](missing.md)"
                    " `[not a link](nowhere.md)`\n")
    assert [t for t in links(page) if broken(page, t) is not None] == ["#no-such", "missing.md"]
    assert slug("The CAN bus's round trip") == "the-can-buss-round-trip"
    assert slug("`telemetry.foxglove`") == "telemetryfoxglove"
    assert slug("2. Preview control (section 3, eqs. 11-12)") == "2-preview-control-section-3-eqs-11-12"


def test_readme_is_short():
    lines = README.read_text().count("\n")
    assert lines <= 300, f"README.md has {lines} lines (allowed: at most 300; the rest: docs/)"


def make_targets() -> set[str]:
    return set(re.findall(r"^([A-Za-z][\w.-]*):", (ROOT / "Makefile").read_text(), re.M))


def test_every_make_target_the_readme_names_exists():
    named = set(re.findall(r"\bmake ([a-z][\w-]*)", README.read_text()))
    assert named, "the README names no make target"
    assert named <= make_targets(), f"not in the Makefile: {sorted(named - make_targets())}"


def test_every_amsipd_command_the_readme_names_exists():
    from amsipd.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    commands = set(sub.choices)
    code = "\n".join(m.group(0) for m in (*FENCE.finditer(README.read_text()),
                                         *CODE_SPAN.finditer(FENCE.sub("", README.read_text()))))
    named = set(re.findall(r"\bamsipd ([a-z][a-z-]*)", code))
    assert named <= commands, f"not amsipd commands: {sorted(named - commands)}"
    assert commands <= named, f"commands the README's table leaves out: {sorted(commands - named)}"


# ---------------------------------------------------------------- what the code cites

DOC = r"\b((?:docs/[\w/-]+|drivers/\w+/[\w-]+)\.md)"
CITE_PAGE = re.compile(DOC + r"(#[\w-]+)?")
CITE_QUOTED = re.compile(DOC + r",?\s*\(?\"([^\"]+)\"")
CITE_NUMBERED = re.compile(DOC + r",?\s*sections?\s+(\d+)")
# a README named as a document (a driver's own, a file name) is fine; a README section is not
README_OK = re.compile(r"README\.md|its README|driver's README|README's status|README lists|"
                       r"README's test command")
# docs pages of other projects that the code cites (rmw_zenoh's design document)
EXTERNAL = {"design.md"}
# the files that name the README as the file they write, or cite pages as examples
OWN = {"test_docs_links.py", "test_docs_generated.py", "report.py"}


def cited() -> list[tuple[Path, int, str]]:
    out = []
    for path in CODE:
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            out.append((path, n, line))
    return out


def test_every_docs_page_and_section_the_code_cites_exists():
    problems = []
    for path, n, line in cited():
        if path.name in OWN - {"report.py"}:
            continue
        where = f"{path.relative_to(ROOT)}:{n}"
        for m in CITE_PAGE.finditer(line):
            if Path(m.group(1)).name in EXTERNAL:
                continue
            page = ROOT / m.group(1)
            if not page.exists():
                problems.append(f"{where}: {m.group(1)} does not exist")
            elif m.group(2) and m.group(2)[1:] not in anchors(page):
                problems.append(f"{where}: {m.group(1)} has no heading {m.group(2)}")
        for m in CITE_QUOTED.finditer(line):
            page = ROOT / m.group(1)
            # a citation names a heading, or the start of one ("Start it by hand")
            if page.exists() and not any(a.startswith(slug(m.group(2))) for a in anchors(page)):
                problems.append(f"{where}: {m.group(1)} has no section \"{m.group(2)}\"")
        for m in CITE_NUMBERED.finditer(line):
            page = ROOT / m.group(1)
            if page.exists() and not any(h.startswith(f"{m.group(2)}.") for h in headings(page)):
                problems.append(f"{where}: {m.group(1)} has no section {m.group(2)}")
    assert not problems, "\n".join(problems)


def test_no_code_cites_a_readme_section():
    """Code comments, configurations and tests cite the docs pages, never README sections
    (the README is a short front page whose sections come and go)."""
    problems = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}" for p, n, line in cited()
                if "README" in README_OK.sub("", line) and p.name not in OWN]
    assert not problems, ("cite a docs page instead (docs/PAGE.md, \"Section\"):\n"
                          + "\n".join(problems))


SHARED = re.compile(r"\.\./shared|\bshared/|\bSPEC\b")


def test_no_page_or_code_points_at_shared():
    """The project's own reading of the paper is docs/spec.md (its sections numbered as the
    citations were): nothing points outside the repository at ../shared or its SPEC.md."""
    problems = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}" for p in PAGES
                for n, line in enumerate(p.read_text().splitlines(), 1) if SHARED.search(line)]
    problems += [f"{p.relative_to(ROOT)}:{n}: {line.strip()}" for p, n, line in cited()
                 if SHARED.search(line) and p.name not in OWN]
    assert not problems, ("cite docs/spec.md instead (docs/spec.md, section N):\n"
                          + "\n".join(problems))


# ---------------------------------------------------------------- the site

def test_the_site_builds_strict(tmp_path):
    """mkdocs with the material theme (the docs and test extras); --strict fails on a broken
    link or anchor and on a page left out of the navigation (mkdocs.yml's validation)."""
    try:
        import material  # noqa: F401
        import mkdocs  # noqa: F401
    except ImportError as e:
        pytest.fail(f"{e.name} is not installed: the test extra has it (pip install -e '.[test]')")
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                          str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert out.returncode == 0, out.stderr[-4000:]
    assert (tmp_path / "site" / "docs" / "configuration.html").exists()
    assert (tmp_path / "site" / "drivers" / "pa10_can" / "index.html").exists()


# ---------------------------------------------------------------- the command lines shown

AMSIPD_LINE = re.compile(r"^(?:\$ )?(?:[\w./-]*/)?amsipd ([a-z].*)$")


def shown_command_lines() -> list[tuple[Path, str]]:
    """Every ``amsipd ...`` line in a fenced block of the README, the docs and the READMEs
    beside the code (continuation lines joined, comments dropped)."""
    out = []
    for page in PAGES:
        for block in FENCE.finditer(page.read_text()):
            text = re.sub(r"\\\n\s*", " ", block.group(0))
            for line in text.splitlines():
                line = re.sub(r"\s+#\s.*$", "", line.strip())
                m = AMSIPD_LINE.match(line)
                if m and "$(" not in line:
                    out.append((page, m.group(1)))
    return out


def test_every_amsipd_command_line_shown_parses(tmp_path, monkeypatch):
    """The command lines the docs show are ones the CLI takes: the command, its options and
    their values (parsed, not run; --out directories land in a scratch directory)."""
    import shlex

    from amsipd.cli import build_parser

    monkeypatch.chdir(tmp_path)
    shown = shown_command_lines()
    assert len(shown) >= 10
    problems = []
    for page, line in shown:
        try:
            build_parser().parse_args(shlex.split(line))
        except SystemExit as e:
            problems.append(f"{page.relative_to(ROOT)}: amsipd {line} (exit {e.code})")
    assert not problems, "\n".join(problems)


# ---------------------------------------------------------------- what drifts: every driver,
# extra, page, package and --json command named where a reader looks for it

def pyproject() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def drivers() -> dict[str, str]:
    """The entry points of the group amsipd.drivers: name -> its package under drivers/."""
    group = pyproject()["project"]["entry-points"]["amsipd.drivers"]
    return {name: target.split(":")[0].split(".")[1] for name, target in group.items()}


def driver_packages() -> set[str]:
    return {p.parent.name for p in (ROOT / "drivers").glob("*/__init__.py")}


def readme_section(title: str) -> str:
    text = README.read_text()
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"README.md has no section \"{title}\""
    return m.group(1)


def first_column(section: str) -> set[str]:
    """The first cells of a Markdown table's rows, their backticks dropped."""
    return {m.group(1) for m in re.finditer(r"^\| `([^`|]+)`[^|]*\|", section, re.M)}


def layout_line(block: str, prefix: str) -> set[str]:
    """The names listed on the layout's line for ``prefix`` (``drivers/``, ``amsipd/``)."""
    (line,) = [ln for ln in block.splitlines() if ln.startswith(prefix)]
    return set(re.findall(r"\w+", line[len(prefix):].split(":")[0]))


def test_every_driver_is_in_the_readme_and_its_page():
    found = drivers()
    assert {"sim_arm", "pa10_sim", "pa10_can", "opencv_camera", "ros2_control", "mujoco_sim"} <= set(found)
    table = first_column(readme_section("Drivers"))
    assert table == set(found), (f"the README's driver table: missing {sorted(set(found) - table)}, "
                                 f"no such driver {sorted(table - set(found))}")
    nav = (ROOT / "mkdocs.yml").read_text()
    for name, package in found.items():
        page = ROOT / "drivers" / package / "README.md"
        assert page.exists() and f"`{name}`" in page.read_text(), f"{page} does not name {name}"
        assert f"drivers/{package}/README.md" in nav, f"{page} is not in mkdocs.yml's nav"


def test_every_driver_package_is_in_the_layouts():
    packages = driver_packages()
    assert packages == set(drivers().values())
    layout = readme_section("Layout")
    assert layout_line(layout, "drivers/") == packages, "the README's layout: drivers/"
    arch = (ROOT / "docs" / "architecture.md").read_text()
    missing = [p for p in packages if f"\ndrivers/{p}/" not in arch]
    assert not missing, f"docs/architecture.md's layers leave out drivers/{missing}"


def test_every_amsipd_layer_is_in_the_readme_layout():
    (layers,) = [c["layers"] for c in pyproject()["tool"]["importlinter"]["contracts"]
                 if c["type"] == "layers"]
    names = {n.strip() for layer in layers for n in layer.split("|")}
    assert layout_line(readme_section("Layout"), "amsipd/") == names


def test_every_driver_package_has_its_import_contract():
    """Each driver package is the source of a forbidden contract that keeps every other driver
    out of it (what else it may import: docs/architecture.md, "Layers")."""
    contracts = [c for c in pyproject()["tool"]["importlinter"]["contracts"]
                 if c["type"] == "forbidden"]
    packages = driver_packages()
    for p in sorted(packages):
        mine = [c for c in contracts if f"drivers.{p}" in c["source_modules"]]
        assert mine, f"no import contract has drivers.{p} as its source"
        forbidden = {m for c in mine for m in c["forbidden_modules"]}
        others = {f"drivers.{o}" for o in packages - {p}}
        assert others <= forbidden, f"drivers.{p} may import {sorted(others - forbidden)}"


def test_every_extra_is_in_the_readme():
    extras = set(pyproject()["project"]["optional-dependencies"])
    assert {"can", "viz", "ros2", "mujoco", "lab", "tune", "cluster", "docs", "test"} <= extras
    table = first_column(readme_section("Install"))
    assert table == extras, (f"the README's extras: missing {sorted(extras - table)}, no such "
                             f"extra {sorted(table - extras)}")


def test_every_docs_page_is_in_the_readme_table():
    linked = {t.partition("#")[0] for t in links_in(readme_section("Documentation"))}
    pages = {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")}
    assert pages <= linked, f"the README's docs table leaves out {sorted(pages - linked)}"


def links_in(markdown: str) -> list[str]:
    return [m.group(1) for m in LINK.finditer(CODE_SPAN.sub("", FENCE.sub("", markdown)))]


def test_the_readme_names_the_commands_that_take_json():
    from amsipd.cli import build_parser
    from amsipd.cli.common import takes_json

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    json_ones = {name for name, p in sub.choices.items() if takes_json(p)}
    assert json_ones and json_ones != set(sub.choices)  # some do, not all
    m = re.search(r"take `--json` \(([^)]*)\)", readme_section("Commands"))
    assert m, "the README's Commands section does not list the commands that take --json"
    named = set(re.findall(r"`([a-z-]+)`", m.group(1)))
    assert named == json_ones, (f"take --json but not listed: {sorted(json_ones - named)}; "
                                f"listed but do not: {sorted(named - json_ones)}")


# ---------------------------------------------------------------- every path cited exists

# a repository path as the docs, docstrings and comments cite it: from a top-level folder of
# the repository to a file or folder name (a glob, a template such as config/scenes/NAME.yaml,
# or a placeholder in capitals is not a path)
PATH = re.compile(r"(?<![\w./@$-])((?:amsipd|hal|drivers|ros2_zenoh|config|docs|bench|tests|\.ci)"
                  r"/[\w./@-]*[\w/])(?![\w*{<])")
PLACEHOLDER = re.compile(r"/[A-Z]+(?:\.|/|$)")
# pages whose paths are history, not citations (the changelog names files that went)
HISTORY = {"CHANGELOG.md"}


def cited_text(path: Path) -> list[tuple[int, str]]:
    """The lines of ``path`` that cite: a Python file's comments and docstrings, a page's text
    outside its links' targets (the link test checks those), every line of the other files."""
    text = path.read_text(errors="replace")
    if path.suffix == ".py":
        import ast
        import io
        import tokenize

        out = [(t.start[0], t.string) for t in tokenize.generate_tokens(io.StringIO(text).readline)
               if t.type == tokenize.COMMENT]
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = node.body[0] if node.body else None
                if (isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant)
                        and isinstance(doc.value.value, str)):
                    out += [(doc.lineno + i, line)
                            for i, line in enumerate(doc.value.value.splitlines())]
        return sorted(out)
    if path.suffix == ".md":
        text = re.sub(r"\]\([^)\s]*\)", "]()", text)
    return list(enumerate(text.splitlines(), 1))


def missing_paths(path: Path, root: Path = ROOT) -> list[str]:
    out = []
    for n, line in cited_text(path):
        for m in PATH.finditer(line):
            cited = m.group(1).rstrip(".")
            if PLACEHOLDER.search(cited) or Path(cited).name in EXTERNAL:
                continue
            if not (root / cited).exists():
                where = path.relative_to(root) if path.is_relative_to(root) else path
                out.append(f"{where}:{n}: {cited} does not exist")
    return out


def test_every_path_cited_in_docs_docstrings_and_comments_exists():
    files = [p for p in PAGES if p.name not in HISTORY or p.parent != ROOT]
    files += [p for p in CODE if p.suffix in (".py", ".yaml", ".service", "") or p.name in (
        "pyproject.toml", "Makefile")] + [ROOT / "mkdocs.yml"]
    assert len(files) > 100
    problems = [m for f in files for m in missing_paths(f)]
    assert not problems, "\n".join(problems)


def test_the_path_check_sees_a_missing_path(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "here.md").write_text("x\n")
    code = tmp_path / "m.py"
    code.write_text('"""See docs/here.md and docs/gone.md."""\n'
                    'X = "docs/not-a-citation.md"  # but tests/gone_too.py is\n'
                    'Y = "config/scenes/NAME.yaml"  # a template: config/scenes/NAME.yaml\n')
    page = tmp_path / "p.md"
    page.write_text("[a link](docs/linked-gone.md) and `config/scenes/no-such.yaml`, "
                    "rmw_zenoh's docs/design.md\n")
    assert missing_paths(code, tmp_path) == ["m.py:1: docs/gone.md does not exist",
                                             "m.py:2: tests/gone_too.py does not exist"]
    assert missing_paths(page, tmp_path) == ["p.md:1: config/scenes/no-such.yaml does not exist"]
