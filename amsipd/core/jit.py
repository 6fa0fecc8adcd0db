"""numba's on-disk cache, keyed by every compiled source together.

numba invalidates a cached function when its own file changes, not when a function it calls
from another file does: ``control_step`` (preview/control_kernel.py) compiles
``clearance_batch`` (core/clearance_kernels.py) into itself, so after a change to that file a
cache from before would go on running the old clearance in the safety layer, silently: a daemon
would run with a safety rule that its source no longer has.

Every module that compiles kernels imports this one before its first ``@njit``: it points
numba's cache at a directory named after a hash of all those sources (:data:`KERNEL_SOURCES`),
under ``NUMBA_CACHE_DIR`` where that is set (the systemd unit's cache directory), else under
``$XDG_CACHE_HOME/amsipd/numba`` (``~/.cache``). A changed source starts a new directory; old
ones can be deleted at will (``amsipd warm-up`` fills the new one). Where neither can be
written, numba's own choice stays (next to the sources).

It also makes numba's saves into a cache directory one after another across processes
(:func:`lock_index_saves`), so that processes compiling at once (the warm-up's two parts, a
cold daemon's children, pytest's workers) can share one cache.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

PACKAGE = Path(__file__).resolve().parent.parent
KERNEL_SOURCES = ("core/kernels.py", "core/chain_kernels.py", "core/task_kernels.py",
                  "core/linalg_kernels.py", "core/index_kernels.py", "core/clearance_kernels.py",
                  "core/bands.py", "core/jit.py",
                  "preview/control_kernel.py", "runtime/shm.py", "perception/extract.py",
                  "perception/geometry.py")

# The compile options of every kernel (here, below the kernel modules, so that every one of
# them takes them without importing another).
NJIT = dict(cache=True, nogil=True, fastmath=True, error_model="numpy")
# Helpers are inlined into the batch loops: a call that passes arrays costs reference-count
# updates per array argument, which at ~1 us per configuration budget is measurable.
NJIT_INLINE = dict(NJIT, inline="always")


def fingerprint(root: Path = PACKAGE, sources=KERNEL_SOURCES) -> str:
    """12 hex digits of a hash over the kernel sources' bytes (and numba's version)."""
    h = hashlib.sha256(numba.__version__.encode())
    for rel in sources:
        h.update(rel.encode())
        try:
            h.update((root / rel).read_bytes())
        except OSError:
            h.update(b"<missing>")
    return h.hexdigest()[:12]


def cache_dir(environ=os.environ) -> Path:
    """Where the compiled kernels of these sources live."""
    base = environ.get("NUMBA_CACHE_DIR")
    if not base:
        xdg = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "amsipd", "numba")
    return Path(base) / f"amsipd-{fingerprint()}"


def _use_cache_dir() -> str | None:
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        if not os.access(d, os.W_OK):
            return None
    except OSError:
        return None
    numba.config.CACHE_DIR = str(d)
    return str(d)


CACHE_DIR = _use_cache_dir()  # None: numba's default (next to the sources)

LOCK_NAME = ".save.lock"  # in each of the cache's folders (one per source folder)


def lock_index_saves() -> bool:
    """Take an exclusive lock (``flock`` on :data:`LOCK_NAME` in the folder) around each of
    numba's cache saves. A save reads the function's index, gives a new signature the first data
    file number the index does not list, and writes the data file and the index (numba 0.68:
    ``numba.core.caching.IndexDataCacheFile.save``): two processes saving signatures of one
    function at once can both take number 1, and one signature's index entry then names the
    other's machine code. Locked, the second save reads the first's index. Loads need no lock
    (each file is replaced whole). False where numba has no such class (another version: its
    saves are left as they are) or the system no ``flock``."""
    try:
        import fcntl

        from numba.core.caching import IndexDataCacheFile
    except ImportError:
        return False
    save = getattr(IndexDataCacheFile, "save", None)
    if save is None:
        return False
    if getattr(save, "_amsipd_locked", False):
        return True

    @functools.wraps(save)
    def locked_save(self, key, data):
        try:
            fd = os.open(os.path.join(self._cache_path, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o644)
        except OSError:  # a folder we cannot write: numba's own save (which fails as it does)
            return save(self, key, data)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            return save(self, key, data)
        finally:
            os.close(fd)  # and the lock with it

    locked_save._amsipd_locked = True
    IndexDataCacheFile.save = locked_save
    return True


SAVES_LOCKED = lock_index_saves()


def cache_is_cold() -> bool:
    """No compiled kernel in this sources' cache yet: the first start compiles them (tens of s)."""
    return CACHE_DIR is not None and not any(Path(CACHE_DIR).rglob("*.nbi"))


COLD_AT_IMPORT = cache_is_cold()  # before any kernel of ours was compiled in this process
