"""The path clock waits for the arm: real time below the soft error, slower above it, a fault at
the path tolerance or when held too long; a cap from another part slows it to a stop without a
fault. And in the daemon: an arm that does not follow ends in the path fault, the arm stopped."""

from __future__ import annotations

import pytest

from amsipd.runtime.exits import Exit
from amsipd.runtime.path_clock import RATE_SLEW_PER_S, PathClock
from amsipd.schema.daemon import TrackingSection

from helpers.daemon import assert_stopped_in_one_cycle, in_process

DT = 0.01
CFG = TrackingSection(slow_error_m=0.002, stop_error_m=0.02, held_limit_s=1.0)


def run(clock, errors):
    return [clock.step(DT, e, DT) for e in errors]


def test_real_time_below_the_soft_error():
    c = PathClock(CFG, 50.0)
    states = run(c, [0.001] * 100)
    assert all(s.rate == 1.0 and s.fault is None for s in states)
    assert c.t_s == pytest.approx(1.0)
    assert states[-1].t_next_s - states[-1].t_s == pytest.approx(DT)


def test_a_late_cycle_advances_the_path_by_the_time_that_passed():
    """A control loop that stalled 25 ms: the arm went on for 25 ms, so does the path."""
    c = PathClock(CFG, 50.0)
    run(c, [0.0] * 10)
    s = c.step(0.025, 0.0, DT)
    assert s.t_s == pytest.approx(0.125) and s.t_next_s == pytest.approx(0.135)


def test_slower_between_the_bounds_without_steps():
    c = PathClock(CFG, 50.0)
    run(c, [0.001] * 10)
    states = run(c, [0.011] * 100)  # halfway: the rate falls to 0.5 at the slew limit
    rates = [s.rate for s in states]
    assert rates[-1] == pytest.approx(0.5)
    assert max(abs(a - b) for a, b in zip(rates, rates[1:])) <= RATE_SLEW_PER_S * DT + 1e-12
    assert all(s.fault is None for s in states)


def test_the_path_tolerance_is_a_fault():
    c = PathClock(CFG, 50.0)
    s = c.step(DT, 0.025, DT)
    assert s.fault and "25.0 mm from the path" in s.fault and "tracking.stop_error_m = 20 mm" in s.fault
    assert c.step(DT, float("nan"), DT).fault  # NaN is not below any bound


def test_held_too_long_is_a_fault_but_a_cap_is_not():
    c = PathClock(CFG, 50.0)
    states = run(c, [0.0199] * 200)  # just under the tolerance: held, never past it
    assert any(s.fault and "waited" in s.fault for s in states)
    capped = PathClock(CFG, 50.0)
    capped.cap = 0.0  # perception asks the arm to stop: it stands still, no fault
    states = run(capped, [0.0] * 300)
    assert all(s.fault is None for s in states) and states[-1].rate == 0.0
    held = PathClock(CFG, 1.0)  # at the end of the path the clock may hold for good
    held.t_s = 1.0
    assert all(s.fault is None for s in run(held, [0.0199] * 300))


def test_the_orientation_error_slows_and_stops_the_clock_as_the_position_error_does():
    """An axis or a pose task: the TCP's orientation error has its own soft and hard bound (1 and
    10 degrees by default), the rate the lower of the two; a position task's (NaN) sets none."""
    cfg = TrackingSection(slow_error_m=0.002, stop_error_m=0.02, held_limit_s=1.0)
    assert (cfg.slow_error_deg, cfg.stop_error_deg) == (1.0, 10.0)
    c = PathClock(cfg, 50.0)
    states = [c.step(DT, 0.001, DT, 5.5) for _ in range(100)]  # halfway in degrees
    assert states[-1].rate == pytest.approx(0.5) and all(s.fault is None for s in states)
    c = PathClock(cfg, 50.0)
    states = [c.step(DT, 0.001, DT, 0.9) for _ in range(100)]  # below the soft bound
    assert all(s.rate == 1.0 for s in states)
    position_only = PathClock(cfg, 50.0)
    assert all(s.rate == 1.0 and s.fault is None
               for s in [position_only.step(DT, 0.001, DT) for _ in range(100)])
    s = PathClock(cfg, 50.0).step(DT, 0.001, DT, 12.0)
    assert s.fault and "12.00 deg from the path's" in s.fault and "tracking.stop_error_deg = 10 deg" in s.fault
    held = PathClock(cfg, 50.0)
    states = [held.step(DT, 0.0, DT, 9.99) for _ in range(200)]  # just under: held, then the fault
    assert any(s.fault and "waited" in s.fault and "orientation 9.99 deg" in s.fault for s in states)


def test_the_orientation_bounds_are_ordered():
    """A hard bound not above the soft one: one line naming the file, the field and what is
    allowed."""
    from amsipd.errors import ConfigError
    from amsipd.schema.loading import validate

    with pytest.raises(ConfigError) as e:
        validate(TrackingSection, {"slow_error_deg": 2.0, "stop_error_deg": 2.0}, "x.yaml")
    assert "x.yaml" in str(e.value) and "stop_error_deg" in str(e.value)
    assert "allowed: > slow_error_deg" in str(e.value)


@pytest.mark.integration
def test_an_arm_that_does_not_follow_ends_in_the_path_fault(caplog, monkeypatch):
    """Commands that never reach the arm (a servo that ignores them): the error grows, the clock
    slows, and at the path tolerance the arm is stopped with exit 8."""
    from drivers.pa10_sim.arm import SimArm

    real = SimArm._write
    n = {"k": 0}

    def ignore_later(self, qdot):
        n["k"] += 1
        real(self, qdot * (1.0 if n["k"] < 100 else 0.0))

    monkeypatch.setattr(SimArm, "_write", ignore_later)
    d = in_process(duration_s=10.0)
    assert d.run() == Exit.PATH
    assert "from the path at t =" in caplog.text or "waited" in caplog.text
    assert_stopped_in_one_cycle(list(d.driver.commands), d.fault_t, 100.0, caplog.text)


def test_corners_are_a_polygons_vertices_and_not_a_camera_surfaces_wiggles(planar):
    """The hand slows into real corners only: the paper path's four turns are found where they
    are; a camera-made surface (points every 2.5 mm, a fraction of a pixel of noise, corners
    rounded by the blur) gives the same four and no others."""
    import numpy as np

    from amsipd.core.model import HandPath
    from amsipd.runtime.path_clock import corner_arclengths

    p = planar.scene.path
    np.testing.assert_allclose(corner_arclengths(p), [0, 0.75, 1.5, 2.25, 3.0, 3.75], atol=1e-12)
    rng = np.random.default_rng(3)
    s = np.arange(0, p.length_m, 0.0025)
    pts = p.at_arclength(s) + rng.normal(0, 0.0003, (len(s), 2))
    for c in (0.75, 1.5, 2.25, 3.0):  # round each corner off over 3 mm
        near = np.abs(s - c) < 0.003
        pts[near] = (p.at_arclength(c - 0.003) + p.at_arclength(c + 0.003)) / 2 + rng.normal(0, 0.0003, (near.sum(), 2))
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    noisy = HandPath(pts, np.concatenate([[0], np.cumsum(seg)]), p.speed_m_s, p.duration_s)
    found = corner_arclengths(noisy)
    assert len(found) == 6, found
    # (the noisy surface is longer than the path: compare where the corners are, not their arclengths)
    where = noisy.at_arclength(found[1:-1])
    np.testing.assert_allclose(where, p.vertices_m[1:-1], atol=0.005)
