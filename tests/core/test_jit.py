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


LOCK_PROBE = """
import sys, time
from pathlib import Path
d = Path(sys.argv[1])
sys.path.insert(0, str(d))
from amsipd.core import jit
from numba.core.caching import IndexDataCacheFile
if sys.argv[3] == "unlocked":  # the test's own check that it can fail
    IndexDataCacheFile.save = IndexDataCacheFile.save.__wrapped__
read = IndexDataCacheFile._load_index
def slow_read(self):  # a save reads the index, then stalls: the other process saves meanwhile
    out = read(self)
    time.sleep(1.0)
    return out
IndexDataCacheFile._load_index = slow_read
import probe_kernel
(d / f"ready-{sys.argv[2]}").touch()
while not (d / "go").exists():
    time.sleep(0.01)
probe_kernel.plus_one(1 if sys.argv[2] == "int" else 1.0)
"""


def _saves_at_once(tmp_path, mode: str) -> dict:
    """Two processes compile one cached function for two signatures at once into one cache;
    the function's index as numba 0.68 writes it (a pickled version, then the pickled
    (source stamp, {key: data file}))."""
    import pickle
    import subprocess
    import sys
    import time

    (tmp_path / "probe_kernel.py").write_text(
        "from amsipd.core import jit\nfrom numba import njit\n\n\n"
        "@njit(cache=True)\ndef plus_one(x):\n    return x + 1\n")
    env = {**__import__("os").environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", LOCK_PROBE, str(tmp_path), kind, mode],
                              env=env) for kind in ("int", "float")]
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"ready-{k}").exists() for k in ("int", "float")):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.01)
    (tmp_path / "go").touch()
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    (index,) = (tmp_path / "cache").rglob("*plus_one*.nbi")
    with open(index, "rb") as f:
        assert pickle.load(f) == numba.__version__
        _stamp, overloads = pickle.loads(f.read())
    return overloads


def test_two_processes_saving_one_kernels_signatures_at_once_keep_both(tmp_path):
    """numba's save reads the index and takes the first free data file number: two processes
    at once (the warm-up's two parts, a cold daemon's children) could both take number 1, and
    one signature's entry then names the other's machine code. jit's lock orders them."""
    assert jit.SAVES_LOCKED
    overloads = _saves_at_once(tmp_path, "locked")
    assert sorted(str(k[0]) for k in overloads) == ["(float64,)", "(int64,)"]
    assert len(set(overloads.values())) == 2, overloads
