"""numba's cache is keyed by all the kernel sources together: a change to a kernel that another
file's kernel compiles into itself (clearance_batch inside control_step) starts a new cache, so
that no stale safety rule survives an upgrade."""

from __future__ import annotations

import shutil

import numba

from amsipd.core import jit


def test_a_change_to_any_kernel_source_changes_the_cache(tmp_path):
    for rel in jit.KERNEL_SOURCES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(jit.PACKAGE / rel, tmp_path / rel)
    base = jit.fingerprint(tmp_path)
    assert base == jit.fingerprint()
    for rel in jit.KERNEL_SOURCES:
        keep = (tmp_path / rel).read_bytes()
        (tmp_path / rel).write_bytes(keep + b"\n# changed\n")
        assert jit.fingerprint(tmp_path) != base, rel
        (tmp_path / rel).write_bytes(keep)
    assert jit.fingerprint(tmp_path) == base


def test_the_cache_lives_under_numba_cache_dir_named_by_the_sources(tmp_path):
    d = jit.cache_dir({"NUMBA_CACHE_DIR": str(tmp_path)})
    assert d == tmp_path / f"amsipd-{jit.fingerprint()}"
    home = jit.cache_dir({"XDG_CACHE_HOME": str(tmp_path)})
    assert home == tmp_path / "amsipd" / "numba" / f"amsipd-{jit.fingerprint()}"
    assert jit.CACHE_DIR is None or numba.config.CACHE_DIR == jit.CACHE_DIR


def test_every_module_that_compiles_kernels_is_in_the_fingerprint():
    compiling = {p.relative_to(jit.PACKAGE).as_posix() for p in jit.PACKAGE.rglob("*.py")
                 if "@njit" in p.read_text() or "njit(" in p.read_text()}
    assert compiling - {"core/jit.py"} <= set(jit.KERNEL_SOURCES), compiling


def test_the_set_up_warms_again_when_a_kernel_source_changes():
    text = (jit.PACKAGE.parent / "Makefile").read_text()
    block = text.split("KERNELS :=", 1)[1].split("\n$(VENV)/.warm", 1)[0]
    listed = {w.removeprefix("amsipd/") for w in block.replace("\\", " ").split()}
    assert listed == set(jit.KERNEL_SOURCES)


def test_a_cold_cache_is_told_apart_from_a_warm_one(tmp_path, monkeypatch):
    """The daemon says 'compiling the kernels before READY' only when nothing is cached yet."""
    monkeypatch.setattr(jit, "CACHE_DIR", str(tmp_path))
    assert jit.cache_is_cold()
    (tmp_path / "core_x").mkdir()
    (tmp_path / "core_x" / "kernels.band-12.py311.nbi").write_bytes(b"")
    assert not jit.cache_is_cold()
