"""The generated references of the docs: ``docs/configuration.md`` and the exit-code table of
``docs/daemon.md``.

Every key of the daemon's file, the scene files and the robot files, with its type, unit (from
the key's suffix), default, bounds and one-line meaning (the field's ``description``), is read
from the pydantic models themselves, so the page cannot drift from them. The exit codes are read
from ``amsipd/runtime/exits.py``, each member's value and its comment: the file is read as text
(``tokenize``), not imported, so this module stays in the schema layer.
``tests/docs/test_docs_generated.py`` fails when either is stale.

    python -m amsipd.schema.reference --write docs    # both, in place
    python -m amsipd.schema.reference --check docs    # exit 1, naming the command, when stale
    python -m amsipd.schema.reference                 # the configuration page on stdout
"""

from __future__ import annotations

import argparse
import ast
import io
import sys
import tokenize
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import annotated_types as at
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from .daemon import LIVE_FIELDS, MIN_CONTROL_RATE_HZ, DaemonConfig
from .job import MAX_JOB_BYTES, MAX_WAYPOINTS, Job
from .robot_scene import Robot, Scene

# the unit a key's suffix states (the longest suffix first)
UNITS = (("_rad_s", "rad/s"), ("_m_s2", "m/s²"), ("_m_s", "m/s"), ("_per_s", "1/s"),
         ("_hz", "Hz"), ("_deg", "deg"), ("_rad", "rad"), ("_px", "px"), ("_m", "m"), ("_s", "s"))

FILES = (
    ("The daemon's file", "daemon", DaemonConfig,
     "`amsipd run --config FILE` and `amsipd check-config FILE` (the shipped ones: "
     "`config/*.yaml`); `--set dotted.key=value` overrides one key (the value parsed as YAML)."),
    ("Scene files", "scene", Scene,
     "`config/scenes/NAME.yaml`, named by a daemon file's `scene` or by `--scene NAME`."),
    ("Robot files", "robot", Robot,
     "`config/robots/NAME.yaml`, named by a scene's `robot` (resolved in `../robots/` beside "
     "the scene, or a path)."),
    ("Jobs", "job", Job,
     "A job submitted to a running daemon (`amsipd job submit FILE`, or a query on "
     f"`amsip/<robot_id>/jobs` with the job as JSON; how a lab uses them: docs/jobs.md, the wire: docs/telemetry.md): at most {MAX_JOB_BYTES} "
     f"bytes and {MAX_WAYPOINTS} path points."),
)


def unit_of(key: str) -> str:
    """The unit a key's name states (``_m``, ``_s``, ``_deg``, ...), or ''."""
    for suffix, unit in UNITS:
        if key.endswith(suffix):
            return unit
    return ""


def _strip(ann: Any) -> tuple[Any, list]:
    """An annotation without its Annotated layers, and the constraints they carried."""
    meta: list = []
    while typing.get_origin(ann) is Annotated:
        args = typing.get_args(ann)
        ann = args[0]
        for m in args[1:]:
            meta.extend(getattr(m, "metadata", None) or [m])
    return ann, meta


def _is_model(ann: Any) -> bool:
    return isinstance(ann, type) and issubclass(ann, BaseModel)


def _union_args(ann: Any) -> tuple | None:
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        return typing.get_args(ann)
    return None


def bounds_of(meta: list) -> list[str]:
    """The constraints of one value as short phrases (``>= 0``, ``length <= 100``, ...)."""
    out = []
    for m in meta:
        if isinstance(m, at.Gt):
            out.append(f"> {m.gt:g}")
        elif isinstance(m, at.Ge):
            out.append(f">= {m.ge:g}")
        elif isinstance(m, at.Lt):
            out.append(f"< {m.lt:g}")
        elif isinstance(m, at.Le):
            out.append(f"<= {m.le:g}")
        elif isinstance(m, at.MinLen):
            out.append(f"length >= {m.min_length}")
        elif isinstance(m, at.MaxLen):
            out.append(f"length <= {m.max_length}")
        elif getattr(m, "pattern", None):
            out.append(f"pattern `{m.pattern}`")
    return out


def type_of(ann: Any) -> str:
    """A YAML reader's name for an annotation: number, integer, list of ..., a | b, section."""
    ann, meta = _strip(ann)
    inner = bounds_of(meta)
    if ann is type(None):
        return "null"
    union = _union_args(ann)
    if union is not None:
        return " or ".join(type_of(a) for a in union)
    origin = typing.get_origin(ann)
    if origin is Literal:
        return " or ".join(f"`{a}`" for a in typing.get_args(ann))
    if origin is list:
        text = f"list of {type_of(typing.get_args(ann)[0])}"
    elif origin is tuple:
        text = "[" + ", ".join(type_of(a) for a in typing.get_args(ann)) + "]"
    elif origin is dict:
        text = "mapping"
    elif _is_model(ann):
        text = "section"
    else:
        text = {float: "number", int: "integer", bool: "true or false", str: "string"}.get(
            ann, getattr(ann, "__name__", str(ann)))
    return f"{text} ({', '.join(inner)})" if inner else text


def _yaml(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return f"{value:g}"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_yaml(v)}" for k, v in value.items()) + "}"
    return str(value)


def default_of(field) -> str:
    if field.default is PydanticUndefined and field.default_factory is None:
        return "required"
    value = field.default_factory() if field.default_factory is not None else field.default
    if isinstance(value, BaseModel):
        return "its defaults"
    return f"`{_yaml(value)}`"


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _slug(title: str) -> str:
    """Python-Markdown's (and GitHub's) anchor of a heading made of a dotted key."""
    return "".join(c for c in title.lower() if c.isalnum() or c in "_- ").replace(" ", "-")


def _model_of(ann: Any) -> tuple[type[BaseModel] | None, str]:
    """The section model a field holds (directly, optionally, or as list items) and the key
    suffix for list items (``[]``)."""
    ann, _ = _strip(ann)
    for a in (_union_args(ann) or (ann,)):
        a, _ = _strip(a)
        if _is_model(a):
            return a, ""
        if typing.get_origin(a) is list:
            item, _ = _strip(typing.get_args(a)[0])
            if _is_model(item):
                return item, "[]"
    return None, ""


def _first_paragraph(doc: str | None) -> str:
    if not doc:
        return ""
    return " ".join(doc.strip().split("\n\n")[0].split())


def sections(model: type[BaseModel], prefix: str, seen: dict[type, str], out: list[str],
             level: int) -> None:
    """One table per model, the nested sections after it; a model met again links back."""
    title = prefix or model.__name__
    out += [f"{'#' * level} {title}", ""]
    intro = _first_paragraph(model.__doc__)
    if intro and model.__doc__ != BaseModel.__doc__ and "Base of every" not in intro:
        out += [intro, ""]
    out += ["| key | type | unit | default | bounds | meaning |", "|---|---|---|---|---|---|"]
    nested = []
    for key, field in model.model_fields.items():
        full = f"{prefix}.{key}" if prefix else key
        sub, suffix = _model_of(field.annotation)
        meaning = field.description or "(no description)"
        if sub is not None:
            if sub in seen:
                meaning += f"; its keys: as [{seen[sub]}](#{_slug(seen[sub])})"
            else:
                meaning += f"; its keys: [{full}{suffix}](#{_slug(full + suffix)})"
                nested.append((sub, full + suffix))
                seen[sub] = full + suffix
        out.append("| " + " | ".join(_cell(c) for c in (
            f"`{full}`", type_of(field.annotation), unit_of(key), default_of(field),
            ", ".join(bounds_of(field.metadata)), meaning)) + " |")
    out.append("")
    for sub, path in nested:
        sections(sub, path, seen, out, level + 1)


def render() -> str:
    """The whole page, as ``docs/configuration.md`` holds it."""
    out = [
        "# Configuration reference",
        "",
        "<!-- Generated from amsipd/schema/daemon.py and amsipd/schema/robot_scene.py by "
        "`python -m amsipd.schema.reference --write docs`: do not edit by hand; "
        "tests/docs/test_docs_generated.py fails when it is stale. -->",
        "",
        "Every key of the three kinds of YAML file, read from the pydantic models that "
        "validate them. The rules that hold for all of them:",
        "",
        "- Unknown keys are errors, and every problem is one line "
        "`FILE: dotted.path: what is wrong (allowed: ...)`; exit 2.",
        "- Types are strict: YAML's `true` or a quoted `\"3\"` is not a number, `1` is not a "
        "flag (an integer is still a number). Every number is finite.",
        "- Units are in the key's name (`_m`, `_s`, `_deg`, `_rad_s`, `_hz`, `_px`); the unit "
        "column reads them from there.",
        "- A file over 1 MiB or with more than 100 YAML aliases is refused before it is parsed.",
        f"- A reload (SIGHUP, `systemctl reload`) applies these keys live: "
        f"{', '.join(f'`{k}`' for k in LIVE_FIELDS)}; any other change is refused with its "
        "reason in the log and needs a restart ([the daemon](daemon.md#reload)).",
        f"- The control rate is at least {MIN_CONTROL_RATE_HZ:g} Hz: the safety layer checks "
        "each command one control period ahead, and at least `control.lookahead_s`.",
        "- `driver.config` and `camera.config` are the driver's own mapping: each driver's "
        "README lists its keys ([writing a driver](writing-a-driver.md)).",
        "",
        "Checks across keys (a rule that ties two keys, such as `loop.control_rate_hz` >= "
        "`loop.frame_rate_hz`) are the models' validators: `amsipd check-config FILE` runs "
        "them all, with the drivers' own checks.",
        "",
    ]
    seen: dict[type, str] = {}  # a model met again (control, the GA) links to its first table
    for title, _name, model, where in FILES:
        out += [f"## {title}", "", where, ""]
        body: list[str] = []
        sections(model, "", seen, body, 3)
        # the file's top-level table has the model's name as its title: make it the file's
        body[0] = f"### {title}: top level"
        out += body
    return "\n".join(out).rstrip() + "\n"


EXITS_PY = Path(__file__).resolve().parents[1] / "runtime" / "exits.py"
BEGIN, END = "<!-- exit-codes:begin", "<!-- exit-codes:end -->"


def exit_codes(source: str, enum_name: str = "Exit") -> list[tuple[int, str, str]]:
    """``(code, NAME, meaning)`` of each ``NAME = CODE  # meaning`` in the body of the class
    ``enum_name`` in the source of exits.py; comment-only lines right below a member continue
    its meaning."""
    cls = next(n for n in ast.walk(ast.parse(source))
               if isinstance(n, ast.ClassDef) and n.name == enum_name)
    rows: list[tuple[int, str, str]] = []
    open_row = False  # the last line was a member or its continuation
    line: list[tokenize.TokenInfo] = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in (tokenize.NEWLINE, tokenize.NL):
            if tok.type not in (tokenize.INDENT, tokenize.DEDENT):
                line.append(tok)
            continue
        code = [t for t in line if t.type != tokenize.COMMENT]
        comment = " ".join(t.string.lstrip("#").strip() for t in line
                           if t.type == tokenize.COMMENT)
        inside = bool(line) and cls.lineno < line[0].start[0] <= cls.end_lineno
        if (inside and len(code) == 3 and code[0].type == tokenize.NAME and code[0].string.isupper()
                and code[1].string == "=" and code[2].type == tokenize.NUMBER):
            rows.append((int(code[2].string, 0), code[0].string, comment))
            open_row = True
        elif inside and not code and comment and open_row:
            c, name, meaning = rows[-1]
            rows[-1] = (c, name, f"{meaning} {comment}".strip())
        else:
            open_row = False
        line = []
    return rows


def render_exit_table(source: str) -> str:
    """The exit-code table, with the markers that delimit it in docs/daemon.md."""
    lines = [f"{BEGIN}: generated from amsipd/runtime/exits.py by `python -m "
             "amsipd.schema.reference --write docs`; do not edit by hand -->", "",
             "| code | name | meaning |", "|---|---|---|"]
    lines += [f"| {code} | `{name}` | {_cell(meaning)} |"
              for code, name, meaning in sorted(exit_codes(source))]
    return "\n".join(lines + ["", END])


def splice(page: str, block: str, where: str) -> str:
    """The page with the text between the markers replaced by ``block``."""
    start, end = page.find(BEGIN), page.find(END)
    if start < 0 or end < start:
        raise ValueError(f"{where}: no {BEGIN} ... {END} block (allowed: a page with both)")
    return page[:start] + block + page[end + len(END):]


def pages(docs: Path) -> dict[Path, str]:
    """Each generated file under ``docs`` with the text it should hold now."""
    daemon = docs / "daemon.md"
    return {docs / "configuration.md": render(),
            daemon: splice(daemon.read_text(), render_exit_table(EXITS_PY.read_text()),
                           str(daemon))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="DOCS", type=Path, help="regenerate both in DOCS")
    group.add_argument("--check", metavar="DOCS", type=Path,
                       help="exit 1 (naming the command to run) when one in DOCS is stale")
    args = ap.parse_args(argv)
    if args.write is None and args.check is None:
        sys.stdout.write(render())
        return 0
    stale = []
    for path, text in pages(args.write or args.check).items():
        if args.write is not None:
            path.write_text(text)
        elif path.read_text() != text:
            stale.append(path)
    for path in stale:
        print(f"{path}: stale (regenerate: python -m amsipd.schema.reference --write "
              f"{args.check})", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
