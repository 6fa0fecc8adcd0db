"""Every exit code of amsipd is one member of amsipd.runtime.exits.Exit with a one-line meaning,
and the CLI returns those members, never a bare number."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import amsipd.cli as cli
from amsipd.runtime.exits import MEANING, Exit, markdown_table

CLI = Path(cli.__file__)


def test_every_code_has_a_one_line_meaning():
    assert set(MEANING) == set(Exit)
    for e in Exit:
        assert e.meaning and "\n" not in e.meaning, e
    assert (Exit.OK, Exit.OUTPUT, Exit.CONFIG, Exit.PROTECTIVE_STOP, Exit.INTERRUPTED) == (0, 1, 2, 9, 130)
    table = markdown_table().splitlines()
    assert len(table) == 2 + len(Exit) and all(f"`{e.name}`" in markdown_table() for e in Exit)


def test_the_markdown_table_is_what_the_module_prints():
    out = subprocess.run([sys.executable, "-m", "amsipd.runtime.exits", "--markdown"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout == markdown_table()


def _int_literal(node) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is int


def test_the_cli_returns_no_bare_exit_numbers():
    """A ``return N``, ``exit(N)``, ``sys.exit(N)`` or ``os._exit(N)`` with an int literal in
    cli.py, or a conditional that yields one, is a code with no name and no meaning."""
    bare = []
    for node in ast.walk(ast.parse(CLI.read_text())):
        values = []
        if isinstance(node, ast.Return) and node.value is not None:
            values = [node.value]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "exit", "_exit"):
            values = node.args[:1]
        for v in values:
            parts = [v.body, v.orelse] if isinstance(v, ast.IfExp) else [v]
            bare += [node.lineno for p in parts if _int_literal(p)]
    assert not bare, f"bare exit numbers in cli.py at lines {bare}"


def test_ctrl_c_in_a_command_is_interrupted(monkeypatch):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_index", interrupted)
    assert cli.main(["index", "--scene", "paper-planar4", "--q", "0,0,0,0"]) == Exit.INTERRUPTED
