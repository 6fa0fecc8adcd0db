"""Where a study's runs go: this process, a process pool on this machine, or a Dask cluster.

Every engine takes jobs ``(function, args)`` and returns their results in the jobs' order,
calling ``done`` as each one finishes (the progress bar). A job carries everything it needs (the
validated scene, the GA block, the references), so a worker needs no file of the study's.

Dask distributed rather than Ray (docs/tune.md, "On a cluster"): the study itself stays in this
process (Optuna's ask and tell, the journal file), so the engine has only to run plain
functions on other processes. Dask's scheduler and workers are pure-Python pip packages that a
lab starts with two commands (``dask scheduler``, ``dask worker ADDRESS``); Ray brings a much
larger install with its own object store and dashboard processes, and its Tune would take over
the study loop that ``amsipd tune`` keeps (and with it the journal file that makes a study
resumable without a cluster).
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterable

from ...errors import ConfigError

Job = tuple[Callable, tuple]
CONNECT_TIMEOUT_S = 10.0


class InProcess:
    """The jobs one after the other in this process (``--workers 1``)."""

    workers = 1
    where = "this process"

    def map(self, jobs: Iterable[Job], done: Callable[[], None] = lambda: None) -> list:
        out = []
        for fn, args in jobs:
            out.append(fn(*args))
            done()
        return out

    def close(self) -> None:
        pass


class ProcessPool:
    """A pool of ``workers`` processes on this machine (spawned: a fork would copy the
    parent's threads' state)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.where = f"a pool of {workers} processes"
        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))

    def map(self, jobs: Iterable[Job], done: Callable[[], None] = lambda: None) -> list:
        futures = {self.pool.submit(fn, *args): k for k, (fn, args) in enumerate(jobs)}
        out = [None] * len(futures)
        for fut in as_completed(futures):
            out[futures[fut]] = fut.result()
            done()
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster:
    """The jobs on an existing Dask distributed cluster (``--cluster ADDRESS``)."""

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S):
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError([f"--cluster {address}: <argument>: Dask distributed is not "
                               "installed (allowed: pip install 'amsipd[cluster]', or no "
                               "--cluster to run on this machine)"]) from None
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            why = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ConfigError([f"--cluster {address}: <argument>: no Dask scheduler answered "
                               f"within {timeout_s:g} s ({why}) (allowed: the address of a running "
                               "scheduler, e.g. tcp://127.0.0.1:8786; without --cluster the "
                               "trials run on this machine)"]) from None
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        self.where = f"the Dask cluster at {address} ({self.workers} workers)"

    def map(self, jobs: Iterable[Job], done: Callable[[], None] = lambda: None) -> list:
        from distributed import as_completed as dask_completed

        futures = [self.client.submit(fn, *args, pure=False) for fn, args in jobs]
        index = {f.key: k for k, f in enumerate(futures)}
        out = [None] * len(futures)
        for fut in dask_completed(futures, loop=self.client.loop):
            out[index[fut.key]] = fut.result()
            done()
        return out

    def close(self) -> None:
        self.client.close()


def open_engine(workers: int, cluster: str | None, timeout_s: float = CONNECT_TIMEOUT_S):
    """The engine for ``--workers K`` / ``--cluster ADDRESS`` (the cluster, when given)."""
    if cluster:
        return DaskCluster(cluster, timeout_s)
    return InProcess() if workers <= 1 else ProcessPool(workers)
