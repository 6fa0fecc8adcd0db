"""Every exit code of amsipd is one member of amsipd.runtime.exits.Exit with its meaning as the
member's comment (the docs' table is generated from those lines), and the CLI returns those
members, never a bare number."""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

import amsipd.cli as cli
import amsipd.cli.index
import amsipd.runtime.exits as exits
from amsipd.runtime.exits import Exit

CLI = sorted(Path(cli.__file__).parent.glob("*.py"))  # the package and one module per command


def test_every_code_has_a_meaning():
    comments = {}
    for tok in tokenize.generate_tokens(io.StringIO(Path(exits.__file__).read_text()).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string
    lines = Path(exits.__file__).read_text().splitlines()
    for e in Exit:
        (n,) = [i + 1 for i, line in enumerate(lines) if line.strip().startswith(f"{e.name} = ")]
        assert lines[n - 1].split("#")[0].strip() == f"{e.name} = {int(e)}", e
        assert len(comments.get(n, "#").lstrip("# ")) > 10, f"{e.name} has no meaning"
    assert (Exit.OK, Exit.OUTPUT, Exit.CONFIG, Exit.PROTECTIVE_STOP, Exit.INTERRUPTED) == (0, 1, 2, 9, 130)


def _int_literal(node) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is int


def test_the_cli_returns_no_bare_exit_numbers():
    """A ``return N``, ``exit(N)``, ``sys.exit(N)`` or ``os._exit(N)`` with an int literal in
    amsipd/cli/, or a conditional that yields one, is a code with no name and no meaning."""
    assert len(CLI) >= 15, CLI
    bare = []
    for path, node in ((p, n) for p in CLI for n in ast.walk(ast.parse(p.read_text()))):
        values = []
        if isinstance(node, ast.Return) and node.value is not None:
            values = [node.value]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "exit", "_exit"):
            values = node.args[:1]
        for v in values:
            parts = [v.body, v.orelse] if isinstance(v, ast.IfExp) else [v]
            bare += [f"{path.name}:{node.lineno}" for p in parts if _int_literal(p)]
    assert not bare, f"bare exit numbers in amsipd/cli/ at {bare}"


def test_ctrl_c_in_a_command_is_interrupted(monkeypatch):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(amsipd.cli.index, "run", interrupted)
    assert cli.main(["index", "--scene", "paper-planar4", "--q", "0,0,0,0"]) == Exit.INTERRUPTED
