"""The optimizer side of the daemon: one GA generation (and the reachable-peak choice) per frame,
in a thread or in a separate process (``optimizer.isolation: process``) so that its Python work
does not hold the control thread's GIL.

Both kinds take a request (path time t, actual configuration q) and publish the newest
:class:`Result` through a latest-value slot; the control thread never waits for them.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from .config import GAConfig
from .errors import OptimizerError


@dataclass(frozen=True)
class Result:
    """The imaginary arm's configuration q_d(t*) (rad) the actual arm is pulled towards."""

    seq: int
    t_done_s: float  # monotonic time it was computed
    t_path_s: float  # path time of the request
    q_target: np.ndarray
    S: float  # GA best at t*
    S_reachable: float
    E: float
    U: float
    generation: int
    mean_S: float
    eval_time_s: float


class Planner:
    """GA + target choice for one scene: ``step(t_path, q_actual) -> Result`` (one frame)."""

    def __init__(self, scene_name: str, ga_cfg: GAConfig | None, seed: int = 0):
        from .ga import ImaginaryArm, OneStepGA, TargetSelector
        from .model import load_world
        from .planner import PlannedSelector
        from .scan import scan

        self.world = load_world(scene_name)
        sc = self.world.scene
        self.cfg = ga_cfg or self.world.config.scene.optimizer
        fit = ImaginaryArm(self.world.arm, sc, self.cfg.dls_iters)
        self.ga = OneStepGA(fit, self.cfg, seed=seed)
        try:
            self.ga.seed_with(scan(self.world, sc.path.position(sc.preview_s), seed=seed).q)
        except Exception:  # an unreachable first preview point: start from random individuals
            pass
        self.selector = (PlannedSelector(fit) if fit.planar and fit.n_genes == 3
                         else TargetSelector(fit, seed))
        self.seq = 0
        # warm up (kernels load from numba's cache on first call), then start from generation 0
        q0 = self.ga.fitness(self.ga.genes[:1], sc.path.position(0.0)).q[0]
        self.step(0.0, q0)
        self.seq = 0

    def retune(self, ga_cfg: GAConfig) -> None:
        """Apply new GA parameters live (SIGHUP); a new population size restarts the GA from
        its current best."""
        from .ga import OneStepGA

        if ga_cfg.population != self.ga.config.population:
            best = self.ga.last
            self.ga = OneStepGA(self.ga.fitness, ga_cfg, seed=self.ga.seed + 1)
            if best is not None:
                self.ga.seed_with(best.q)
        else:
            self.ga.config = ga_cfg
        self.cfg = ga_cfg

    def step(self, t_path_s: float, q_actual: np.ndarray) -> Result:
        t0 = time.perf_counter()
        path = self.world.scene.path
        target = path.position(t_path_s + self.world.scene.preview_s)
        best = self.ga.step(target, actual_q=q_actual)
        pick = self.selector.choose(self.ga.ranked, q_actual, target, path.position(t_path_s),
                                    path.position(t_path_s + 2.0))
        q_target = np.asarray(q_actual, float).copy() if pick is None else pick[0]
        self.seq += 1
        return Result(self.seq, time.monotonic(), t_path_s, q_target, best.S,
                      float("nan") if pick is None else pick[1], best.E, best.U, best.generation,
                      best.mean_S, time.perf_counter() - t0)


class ThreadWorker:
    """The planner in a thread of the daemon."""

    def __init__(self, scene_name: str, ga_cfg: GAConfig | None, seed: int = 0):
        self.planner = Planner(scene_name, ga_cfg, seed)
        self.latest: Result | None = None
        self.error: str | None = None
        self._request: tuple[float, np.ndarray] | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._pending_cfg: GAConfig | None = None
        self._thread = threading.Thread(target=self._loop, name="optimizer", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def request(self, t_path_s: float, q_actual: np.ndarray) -> None:
        self._request = (t_path_s, np.array(q_actual, float))
        self._wake.set()

    def retune(self, ga_cfg: GAConfig) -> None:
        self._pending_cfg = ga_cfg

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            cfg = self._pending_cfg
            if cfg is not None:
                self._pending_cfg = None
                self.planner.retune(cfg)
            req = self._request
            if req is None or self._stop.is_set():
                continue
            try:
                self.latest = self.planner.step(*req)
            except Exception as e:  # reported to the daemon, which stops the arm
                self.error = f"{type(e).__name__}: {e}"
                return

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)


def _layout(n: int) -> dict:
    # request: [seq, t_path, q(n)]; response: [seq, t_done, t_path, S, S_reach, E, U, gen, mean,
    # eval, err, q_target(n)]
    return {"req": 2 + n, "res": 11 + n}


def _process_main(scene_name, ga_json, seed, req_name, res_name, n, wake, stop, ready):
    req_shm = shared_memory.SharedMemory(name=req_name)
    res_shm = shared_memory.SharedMemory(name=res_name)
    req = np.ndarray((2 + n,), np.float64, buffer=req_shm.buf)
    res = np.ndarray((11 + n,), np.float64, buffer=res_shm.buf)
    try:
        planner = Planner(scene_name, GAConfig.model_validate_json(ga_json) if ga_json else None, seed)
        ready.set()
        last = 0.0
        while not stop.is_set():
            wake.wait(0.5)
            wake.clear()
            if req[0] == last:
                continue
            last = float(req[0])
            t_path, q = float(req[1]), req[2:].copy()
            r = planner.step(t_path, q)
            res[0] = -1.0  # writing (seqlock: readers skip a negative sequence)
            res[1:11] = (r.t_done_s, r.t_path_s, r.S, r.S_reachable, r.E, r.U, r.generation,
                         r.mean_S, r.eval_time_s, 0.0)
            res[11:] = r.q_target
            res[0] = r.seq
    except Exception:
        res[0] = -1.0
        res[10] = 1.0
        ready.set()
        traceback.print_exc()
    finally:
        del req, res
        req_shm.close()
        res_shm.close()


class ProcessWorker:
    """The planner in its own process; requests and results pass through shared memory."""

    def __init__(self, scene_name: str, ga_cfg: GAConfig | None, n: int, seed: int = 0):
        ctx = mp.get_context("spawn")
        self.n = n
        self._req_shm = shared_memory.SharedMemory(create=True, size=8 * (2 + n))
        self._res_shm = shared_memory.SharedMemory(create=True, size=8 * (11 + n))
        self._req = np.ndarray((2 + n,), np.float64, buffer=self._req_shm.buf)
        self._res = np.ndarray((11 + n,), np.float64, buffer=self._res_shm.buf)
        self._req[:] = 0.0
        self._res[:] = 0.0
        self._wake, self._stop, self._ready = ctx.Event(), ctx.Event(), ctx.Event()
        self._seq = 0
        self._proc = ctx.Process(
            target=_process_main, name="amsipd-optimizer", daemon=True,
            args=(scene_name, ga_cfg.model_dump_json() if ga_cfg else "", seed,
                  self._req_shm.name, self._res_shm.name, n, self._wake, self._stop, self._ready))
        self._last: Result | None = None
        self.error: str | None = None

    def start(self, timeout_s: float = 60.0) -> None:
        self._proc.start()
        if not self._ready.wait(timeout_s) or self._res[10] != 0.0:
            raise OptimizerError("the optimizer process did not start (see its traceback above; "
                                 "or use optimizer.isolation: thread)")

    def request(self, t_path_s: float, q_actual: np.ndarray) -> None:
        self._req[2:] = q_actual
        self._req[1] = t_path_s
        self._seq += 1
        self._req[0] = self._seq
        self._wake.set()

    def retune(self, ga_cfg: GAConfig) -> None:
        raise OptimizerError("GA parameters cannot change live with optimizer.isolation: process")

    @property
    def latest(self) -> Result | None:
        res = self._res
        if res[10] != 0.0 or not self._proc.is_alive():
            self.error = self.error or "the optimizer process died"
            return self._last
        seq = res[0]
        if seq <= 0 or (self._last is not None and seq == self._last.seq):
            return self._last
        vals = res.copy()
        if vals[0] != seq:  # overwritten while copying: keep the previous result
            return self._last
        self._last = Result(int(seq), vals[1], vals[2], vals[11:].copy(), vals[3], vals[4], vals[5],
                            vals[6], int(vals[7]), vals[8], vals[9])
        return self._last

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._proc.join(timeout=3.0)
        if self._proc.is_alive():
            self._proc.terminate()
        for shm in (self._req_shm, self._res_shm):
            shm.close()
            shm.unlink()


def make_worker(isolation: str, scene_name: str, ga_cfg: GAConfig | None, n: int, seed: int = 0):
    if isolation == "process":
        return ProcessWorker(scene_name, ga_cfg, n, seed)
    return ThreadWorker(scene_name, ga_cfg, seed)

