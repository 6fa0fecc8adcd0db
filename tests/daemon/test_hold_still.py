"""The control loop while the frame loop holds the arm (no usable camera frame for
camera.hold_s, before the first usable frame, a point of the arm in never-seen space): the shape
is held, so nothing but the hand's own feedback goes out. Where that feedback would bring a body
point nearer the object, the safety layer's answer is an escape through the null space (a shape
motion at 0.25 x the velocity limits and more); a held arm stands still instead."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from amsipd.core.index import clearance
from amsipd.core.kinematics import hand
from amsipd.core.model import HandPath
from amsipd.preview.control import PreviewController
from amsipd.runtime.control_loop import ControlLoop
from amsipd.runtime.timing import CycleStats
from amsipd.schema.daemon import load_daemon_config
from drivers.pa10_sim import SimArm
from helpers import ROOT
from helpers.clock import FakeClock

CONFIG = ROOT / "config" / "planar4_camera.yaml"  # its control law, loop and servo lead


def escaping_state(world, ctl, dt_s: float):
    """A collision-free shape with the body inside the clearance the safety layer keeps, and a
    hand target 1 mm off the hand, from which the standing arm's command is the escape (the
    hand's feedback alone would bring the body nearer): (q rad, x_d m)."""
    arm, scene = world.arm, world.scene
    rng = np.random.default_rng(5)
    steps = 1e-3 * np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
    for _ in range(400):
        q = arm.random_q(rng, 1)[0]
        body, hand_link = (float(c) for c in clearance(arm, scene, q))
        if not (0.01 < body < ctl.min_clear_m and hand_link > 0.02):
            continue
        for step in steps:
            x_d = hand(arm, q) + step
            c = ctl.command(q, x_d, np.zeros(arm.task_m), q, dt_s)
            if c.safe and c.repulsing:
                return q, x_d
    raise AssertionError("no shape found from which the safety layer escapes")


@pytest.fixture
def held_loop(planar):
    """The control loop of the planar scene on the simulated arm, standing at a shape from which
    the safety layer escapes, its path starting at the hand target beside the hand."""
    cfg = load_daemon_config(CONFIG, [])
    ctl = PreviewController(planar.arm, planar.scene, cfg.control or planar.config.scene.control)
    dt = 1.0 / cfg.loop.control_rate_hz
    q, x_d = escaping_state(planar, ctl, max(dt, ctl.cfg.lookahead_s))
    clock = FakeClock()
    driver = SimArm(planar.arm, {**cfg.driver.config, "initial_q_rad": q.tolist()}, clock=clock)
    driver.configure()
    driver.activate()
    path = HandPath(np.stack([x_d, x_d + [0.1, 0.0]]), np.array([0.0, 0.1]), 0.075, 0.1 / 0.075)
    faults = []
    loop = ControlLoop(driver, "sim_arm", path, ctl, cfg.loop, cfg.realtime, cfg.tracking,
                       lambda: None, CycleStats(64), lambda code, msg: faults.append((code, msg)),
                       threading.Event())

    def cycles(n: int) -> None:  # n control cycles, one period apart on the arm's clock
        for _ in range(n):
            clock.step(dt)
            assert loop._cycle(clock(), dt)

    yield loop, driver, cycles, faults
    driver.shutdown()


def test_a_held_arm_stands_still_where_the_safety_layer_would_escape(held_loop):
    loop, driver, cycles, faults = held_loop
    loop.hold(True)
    cycles(5)
    held = [np.abs(qd).max() for _, kind, qd in driver.commands if kind == "write"]
    assert len(held) == 5 and max(held) == 0.0, held
    assert np.abs(loop.sample.command).max() == 0.0
    # let go: the same state's command is the escape, a real shape motion (the case above was one)
    loop.hold(False)
    cycles(1)
    _, kind, qd = list(driver.commands)[-1]
    assert kind == "write" and np.abs(qd).max() > 0.1, qd
    assert not faults, faults
