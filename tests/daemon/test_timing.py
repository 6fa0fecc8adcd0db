"""Cycle timing: absolute deadlines, skipped deadlines, statistics and the stall-event ring.
A fake monotonic clock makes every case exact (no timing assertion depends on this machine)."""

import numpy as np
import pytest

from amsipd.runtime import timing
from amsipd.runtime.timing import CycleStats, Metronome

MS = 1_000_000  # ns


class FakeClock:
    """time.monotonic_ns and time.sleep over a counter; ``work(ms)`` advances it as a cycle's
    work would, ``oversleep_ns`` adds to every sleep (a late wake-up)."""

    def __init__(self):
        self.now = 1_000 * MS
        self.oversleep_ns = 0

    def monotonic_ns(self):
        return self.now

    def sleep(self, s):
        self.now += int(round(s * 1e9)) + self.oversleep_ns

    def work(self, ms):
        self.now += int(ms * MS)


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock()
    monkeypatch.setattr(timing.time, "monotonic_ns", c.monotonic_ns)
    monkeypatch.setattr(timing.time, "sleep", c.sleep)
    return c


def test_deadlines_are_absolute_and_lateness_does_not_accumulate(clock):
    st = CycleStats(64)
    m = Metronome(100.0, st)  # 10 ms period
    t0 = clock.now
    clock.oversleep_ns = MS // 2  # every wake-up 0.5 ms late
    for k in range(1, 21):
        late = m.wait()
        assert late == pytest.approx(0.5e-3)
        clock.work(3)
    # the 20th wake-up is 0.5 ms after t0 + 20 periods: nothing drifted
    assert m.work_start_ns == t0 + 20 * 10 * MS + MS // 2
    assert st.n == 20 and st.overruns == 0
    assert np.allclose(st.window()[1][1:], 3e-3)  # work of each cycle after the first


def test_a_long_cycle_skips_deadlines_and_never_bursts(clock):
    st = CycleStats(64)
    m = Metronome(100.0, st)
    m.wait()  # deadline D1
    clock.work(35)  # 35 ms of work: deadlines D2, D3, D4 pass
    late = m.wait()
    # skipped D2 and D3 (two whole periods) and runs at once for D4: 25 ms after the deadline
    # it waited for (D2), the stall's whole length
    assert st.overruns == 2 and st.missed[1] == 2
    assert late == pytest.approx(25e-3)
    before = clock.now
    m.wait()  # the next one is D5 = D4 + 10 ms: a real sleep, not a burst of catch-up cycles
    assert clock.now - before == 5 * MS


@pytest.mark.parametrize("late_ms", [10.5, 15.0, 19.9, 25.0, 34.0])
def test_a_late_wake_up_never_runs_the_missed_cycle_back_to_back(clock, late_ms):
    """A sleep that wakes one to several periods late (a machine stall while the loop slept):
    the cycles that follow keep at least a quarter period apart and stay on the grid t0 + k P; the
    deadlines passed are skipped and counted, never run in a burst (a burst would put several
    CAN syncs within a few milliseconds on the bus)."""
    st = CycleStats(64)
    t0 = clock.now
    m = Metronome(100.0, st)  # 10 ms period, first deadline t0 + 10 ms
    m.wait()
    clock.work(1)
    clock.oversleep_ns = int(late_ms * MS)  # this one sleep wakes late_ms late
    m.wait()
    clock.oversleep_ns = 0
    starts = [m.work_start_ns]
    for _ in range(4):
        clock.work(1)
        m.wait()
        starts.append(m.work_start_ns)
    gaps = np.diff(starts)
    assert gaps.min() >= 2.5 * MS, gaps / MS  # never closer than a quarter period
    assert all((s - t0) % (10 * MS) == 0 for s in starts[1:]), [(s - t0) / MS for s in starts]
    assert st.overruns >= int(late_ms // 10)  # the passed deadlines were counted as missed


def test_stall_events_keep_their_deadlines_in_a_ring():
    st = CycleStats(16, event_s=2e-3, event_capacity=4)
    for i in range(10):
        st.add(3e-3 if i % 2 else 1e-3, 0.0, 0, deadline_ns=(i + 1) * MS)
    dl, late = st.events()
    assert st.n_events == 5
    assert dl.tolist() == [4 * MS, 6 * MS, 8 * MS, 10 * MS]  # the last four, oldest first
    assert np.allclose(late, 3e-3)
    assert st.max_late == pytest.approx(3e-3)


def test_summary_of_a_recent_window():
    st = CycleStats(100)
    for i in range(250):
        st.add(1e-3 * (i % 10), 2e-3, 0)
    s = st.summary(last=10)
    assert s["cycles"] == 250
    assert s["lateness_max_s"] == pytest.approx(9e-3)
    assert s["lateness_p50_s"] == pytest.approx(4.5e-3)
    assert s["work_p99_s"] == pytest.approx(2e-3)


def _bench_loop():
    import bench_loop  # bench/ is on the tests' path (pyproject's pytest pythonpath)

    return bench_loop


def test_a_daemon_stall_is_attributed_to_the_machine_only_when_the_probe_stalled_too():
    bench = _bench_loop()
    coincides = bench.coincides
    probe = np.array([[100.000, 6.0], [200.000, 2.5], [300.000, 55.0]])  # deadline s, late ms
    assert coincides(100.004, 5e-3, probe)  # the probe was still stalled at this deadline
    assert coincides(199.999, 3e-3, probe)  # the probe stalled while this thread waited
    assert coincides(300.036, 21e-3, probe)  # inside a long machine stall that began earlier
    assert not coincides(150.0, 8e-3, probe)  # nothing on the machine: the daemon's own stall
    assert not coincides(100.020, 3e-3, probe)  # after the probe's stall had ended
    assert not coincides(1.0, 1e-2, np.zeros((0, 2)))
    run = {"stall_events": {"probe": probe.tolist(),
                            "frame": [[100.004, 5.0], [150.0, 8.0], [160.0, 3.0]],
                            "control": []},
           "frame": {}, "control": {}}
    bench.score(run)
    assert run["frame"] == {"stalls_over_2ms": 3, "stalls_with_machine_stall": 1,
                            "own_stall_max_ms": 8.0}
    assert run["control"]["stalls_over_2ms"] == 0 and run["control"]["own_stall_max_ms"] == 0.0
