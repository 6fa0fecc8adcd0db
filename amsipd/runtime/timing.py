"""Cycle timing on absolute deadlines (monotonic clock) and its statistics.

A loop asks :class:`Metronome` for the next deadline, sleeps until it, and records how late it
woke and how long its work took. Nothing is allocated per cycle: samples go into preallocated
ring buffers.
"""

from __future__ import annotations

import os
import time

import numpy as np

from .realtime import sched_fifo, tight_timer_slack

# The bench's GIL probe (bench/bench_loop.py): with this set to a rate (Hz), a thread beside the
# control loop wakes at that rate (:func:`gil_probe`); how late it gets the interpreter lock is
# what the control thread held.
GIL_PROBE_ENV = "AMSIPD_GIL_PROBE"


class CycleStats:
    """Ring buffers of wake-up lateness, work time and the work's CPU time (s), and counters.

    Wake-ups later than ``event_s`` are also kept with their deadline (monotonic ns) in a small
    ring of stall events, so a stall can be lined up with other loops or a machine probe.

    ``buffer`` (a writable uint8 array of at least :meth:`nbytes`, e.g. a slice of a shared
    memory region) holds everything, counters included, so that another process can read the
    statistics of a loop it does not run (the control process's); the reader's copy
    may be a cycle behind, never wrong by more than that one cycle."""

    def __init__(self, capacity: int = 8192, event_s: float = 2e-3, event_capacity: int = 4096,
                 buffer: np.ndarray | None = None):
        self.event_s = event_s
        mem = np.zeros(self.nbytes(capacity, event_capacity), np.uint8) if buffer is None else buffer
        at, arrays = 0, {}
        for name, (dtype, count) in self._layout(capacity, event_capacity):
            nbytes = count * np.dtype(dtype).itemsize
            arrays[name] = mem[at: at + nbytes].view(dtype)
            at += nbytes
        self._h = arrays["counters"]  # n, overruns, n_events (int64)
        self._f = arrays["max_late"]  # (1,) float64
        self.late, self.work, self.cpu = arrays["late"], arrays["work"], arrays["cpu"]
        self.missed = arrays["missed"]  # deadlines skipped before this cycle
        self.event_deadline_ns, self.event_late = arrays["event_deadline_ns"], arrays["event_late"]

    @staticmethod
    def _layout(capacity: int, event_capacity: int) -> list:
        return [("counters", ("i8", 3)), ("max_late", ("f8", 1)), ("late", ("f8", capacity)),
                ("work", ("f8", capacity)), ("cpu", ("f8", capacity)),
                ("event_deadline_ns", ("i8", event_capacity)), ("event_late", ("f8", event_capacity)),
                ("missed", ("i4", capacity))]

    @classmethod
    def nbytes(cls, capacity: int = 8192, event_capacity: int = 4096) -> int:
        """The bytes a ``buffer`` must have."""
        return sum(count * np.dtype(dtype).itemsize for _, (dtype, count) in cls._layout(capacity, event_capacity))

    @property
    def n(self) -> int:
        return int(self._h[0])

    @property
    def overruns(self) -> int:
        return int(self._h[1])

    @property
    def n_events(self) -> int:
        return int(self._h[2])

    @property
    def max_late(self) -> float:
        return float(self._f[0])

    def add(self, late_s: float, work_s: float, missed: int = 0, deadline_ns: int = 0,
            cpu_s: float = 0.0) -> None:
        h = self._h
        n = int(h[0])
        i = n % self.late.shape[0]
        self.late[i] = late_s
        self.work[i] = work_s
        self.cpu[i] = cpu_s
        self.missed[i] = missed
        h[1] += missed
        if late_s > self._f[0]:
            self._f[0] = late_s
        if late_s >= self.event_s:
            ne = int(h[2])
            j = ne % self.event_late.shape[0]
            self.event_deadline_ns[j] = deadline_ns
            self.event_late[j] = late_s
            h[2] = ne + 1
        h[0] = n + 1  # last: a reader in another process sees a complete sample or none

    def events(self) -> tuple[np.ndarray, np.ndarray]:
        """(deadline monotonic ns, lateness s) of the kept stall events, oldest first."""
        cap = self.event_late.shape[0]
        k = min(self.n_events, cap)
        idx = (self.n_events - k + np.arange(k)) % cap
        return self.event_deadline_ns[idx], self.event_late[idx]

    def window(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lateness, work, missed) of the cycles kept, oldest first."""
        k = min(self.n, self.late.shape[0])
        start = self.n % self.late.shape[0] if self.n > k else 0
        order = (np.arange(k) + start) % self.late.shape[0]
        return self.late[order], self.work[order], self.missed[order]

    def recent(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The last ``count`` (lateness, work) samples, without sorting the whole buffer."""
        k = min(count, self.n, self.late.shape[0])
        idx = (self.n - k + np.arange(k)) % self.late.shape[0]
        return self.late[idx], self.work[idx]

    def summary(self, last: int | None = None) -> dict:
        """Percentiles over the last ``last`` cycles (all kept ones when None: that sorts the
        whole buffer, so the loops ask for a short recent window); max and overruns since start."""
        late, work = self.recent(last) if last is not None else self.window()[:2]
        if late.size == 0:
            return {"cycles": 0, "overruns": self.overruns}
        return {
            "cycles": self.n,
            "overruns": self.overruns,
            "lateness_p50_s": float(np.percentile(late, 50)),
            "lateness_p99_s": float(np.percentile(late, 99)),
            "lateness_max_s": float(self.max_late),
            "work_p50_s": float(np.percentile(work, 50)),
            "work_p99_s": float(np.percentile(work, 99)),
            "work_max_s": float(work.max()),
            **self._cpu_summary(last),
        }

    def _cpu_summary(self, last: int | None) -> dict:
        """CPU time of the work (thread time), where the loop measures it."""
        k = min(self.n, self.cpu.shape[0]) if last is None else min(last, self.n, self.cpu.shape[0])
        cpu = self.cpu[(self.n - k + np.arange(k)) % self.cpu.shape[0]]
        if not k or not cpu.any():
            return {}
        return {"cpu_p50_s": float(np.percentile(cpu, 50)), "cpu_p99_s": float(np.percentile(cpu, 99)),
                "cpu_mean_s": float(cpu.mean())}


class Metronome:
    """Absolute deadlines t0 + k / rate on the monotonic clock. ``wait()`` sleeps until the next
    one and returns the lateness (s) against it. A cycle never runs in a burst to make up for
    lost time:
    however late a wake-up is (a long cycle, or a stall while the loop slept), it serves the
    latest deadline already passed, the ones before it are skipped and counted as overruns, and
    the following deadline is one at least a quarter period away (a deadline closer than that
    is skipped too): two cycles never run closer than P / 4, three never within a period."""

    def __init__(self, rate_hz: float, stats: CycleStats, t0_ns: int | None = None,
                 cpu: bool = False):
        self.period_ns = int(round(1e9 / rate_hz))
        self.next_ns = (time.monotonic_ns() if t0_ns is None else t0_ns) + self.period_ns
        self.stats = stats
        self.work_start_ns = 0
        self.cpu = cpu  # also the calling thread's CPU time of each cycle's work
        self._cpu_start_ns = 0

    def wait(self, stop=None) -> float:
        """Sleep until the next deadline (``stop``: an Event that skips the sleep once set)."""
        now = time.monotonic_ns()
        work = (now - self.work_start_ns) / 1e9 if self.work_start_ns else 0.0
        cpu = (time.thread_time_ns() - self._cpu_start_ns) / 1e9 if self.cpu and self.work_start_ns else 0.0
        delay = self.next_ns - now
        if delay > 0 and not (stop is not None and stop.is_set()):
            time.sleep(delay / 1e9)  # clock_nanosleep: tighter wake-ups than Event.wait
        woke = time.monotonic_ns()
        period = self.period_ns
        missed = max(0, (woke - self.next_ns) // period)  # whole periods passed: skipped
        served = self.next_ns + missed * period  # the latest deadline at or before the wake-up
        following = served + period
        if following - woke < period // 4:  # too close to run after this cycle: skipped too
            following += period
            missed += 1
        # lateness against the deadline the loop slept for (a stall shows whole, however many
        # deadlines it skipped: the bench lines it up with the machine probe's stalls)
        late = max(0.0, (woke - self.next_ns) / 1e9)
        self.stats.add(late, work, int(missed), self.next_ns, cpu)
        self.next_ns = following
        self.work_start_ns = woke
        if self.cpu:
            self._cpu_start_ns = time.thread_time_ns()
        return late


def gil_probe(realtime, stats: CycleStats, stop) -> None:
    """The bench's GIL probe (a thread's body): wake at GIL_PROBE_ENV's rate at SCHED_FIFO one
    below the control thread until ``stop``; the wake-up's lateness in ``stats`` is the
    machine's plus the time the control thread held the interpreter lock."""
    sched_fifo(realtime, "GIL probe", below=1)
    tight_timer_slack()
    metro = Metronome(float(os.environ.get(GIL_PROBE_ENV) or 1000.0), stats)
    while not stop.is_set():
        metro.wait(stop)
