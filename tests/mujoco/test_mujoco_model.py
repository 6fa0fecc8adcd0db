"""The MuJoCo model the driver builds (drivers/mujoco_sim/model.py): the arm where amsipd's
kinematics puts it (URDF arms read by MuJoCo itself), the workpiece's polygon cut into convex
pieces that tile it, contacts possible between a link and the scene only, the servos' gains,
and a model that does not load named with its file."""

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the mujoco extra is not installed "
                             "(pip install -e '.[mujoco]'): the MuJoCo driver cannot run")

from amsipd.core.kinematics import frames, hand  # noqa: E402
from amsipd.core.world import load_world  # noqa: E402
from drivers.mujoco_sim import MujocoArm  # noqa: E402
from drivers.mujoco_sim.model import (  # noqa: E402
    ARM_BITS,
    SCENE_BITS,
    build,
    convex_pieces,
    Servo,
)
from hal import DriverConfigError  # noqa: E402
from helpers import ROOT  # noqa: E402


@pytest.fixture(scope="module")
def worlds():
    return {name: load_world(name) for name in ("paper-planar4", "paper-pa10", "panda-box",
                                                "iiwa-shelf", "paper-planar4-obstacle")}


@pytest.mark.parametrize("scene", ["paper-planar4", "paper-pa10", "panda-box", "iiwa-shelf"])
def test_the_hand_is_where_amsipd_puts_it(worlds, scene):
    """MuJoCo's hand site against amsipd's forward kinematics at random shapes: the generated
    DH and planar chains, and the URDFs as MuJoCo's own reader reads them."""
    w = worlds[scene]
    b = build(w, radius_m=0.05)
    m, d = b.model, mujoco.MjData(b.model)
    rng = np.random.default_rng(19)
    lo, hi = np.maximum(w.arm.lower_rad, -math.pi), np.minimum(w.arm.upper_rad, math.pi)
    for q in rng.uniform(lo, hi, size=(25, w.arm.n)):
        d.qpos[b.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.site_xpos[b.hand_site][: w.arm.m], hand(w.arm, q), atol=1e-12)
        # and each link's capsule runs from its joint to the next: its centre on the segment
        o = frames(w.arm, q)
        for k, (g, _) in enumerate(b.arm_geoms):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE and k + 1 < w.arm.n:
                mid = (o[k] + o[k + 1]) / 2 if w.arm.kind != "urdf" else None
                if mid is not None:
                    np.testing.assert_allclose(d.geom_xpos[g][: w.arm.m], mid, atol=1e-12)
    assert (m.body_mass[1:][m.body_mocapid[1:] < 0] > 0).all()  # every moving body has a mass
    if w.arm.kind == "urdf":
        assert b.source.endswith(".urdf")


def test_the_tool_is_left_out_of_the_hand_link():
    w = load_world("paper-planar4")
    b = build(w, radius_m=0.05, tool_length_m=0.2)
    g, _ = b.arm_geoms[-1]
    # the hand link is 1 m: its capsule is 0.8 m long (half length 0.4)
    assert b.model.geom_size[g][1] == pytest.approx(0.4)


def _area(p) -> float:
    p = np.asarray(p, float)
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def _convex(p) -> bool:
    p = np.asarray(p, float)
    a, b = np.roll(p, -1, axis=0) - p, np.roll(p, -2, axis=0) - np.roll(p, -1, axis=0)
    return bool((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] >= -1e-12).all())


@pytest.mark.parametrize("poly", [
    [[-0.5, 1.4], [0.85, 1.4], [0.85, 0.65], [1.6, 0.65], [1.6, 1.4], [2.6, 1.4], [2.6, 3.0], [-0.5, 3.0]],
    [[0, 0], [2, 0], [2, 2], [1, 1], [0, 2]],  # a notch: two pieces
    [[0, 0], [1, 0], [1, 1], [0, 1]],  # convex: itself
    [[0, 0], [0, 1], [1, 1], [1, 0]],  # clockwise
    [[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [3, 2], [3, 3], [0, 3]],  # a C
])
def test_convex_pieces_tile_the_polygon(poly):
    pieces = convex_pieces(poly)
    assert all(_convex(p) for p in pieces)
    assert sum(_area(p) for p in pieces) == pytest.approx(_area(poly), rel=1e-12)
    rng = np.random.default_rng(3)
    pts = rng.uniform(np.min(poly, axis=0), np.max(poly, axis=0), size=(400, 2))
    inside = [_in(poly, x) for x in pts]
    covered = [any(_in(p, x) for p in pieces) for x in pts]
    assert inside == covered
    if len(poly) == 4:
        assert len(pieces) == 1


def _in(poly, x) -> bool:
    """Point in polygon (even-odd)."""
    poly = np.asarray(poly, float)
    c = False
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0)):
        if (y1 > x[1]) != (y2 > x[1]) and x[0] < (x2 - x1) * (x[1] - y1) / (y2 - y1) + x1:
            c = not c
    return c


def test_only_a_link_and_the_scene_can_touch(worlds):
    """contype/conaffinity: arm geoms collide with scene geoms only, never with each other."""
    for name in ("paper-planar4", "panda-box", "paper-planar4-obstacle"):
        b = build(worlds[name], radius_m=0.05)
        m = b.model

        def collides(g1, g2):
            return bool(m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1])

        arm = [g for g, _ in b.arm_geoms]
        scene = [g for g, _ in b.scene_geoms]
        assert sorted(arm + scene) == list(range(m.ngeom))
        assert all(collides(a, s) for a in arm for s in scene)
        assert not any(collides(a, a2) for a in arm for a2 in arm)
        assert not any(collides(s, s2) for s in scene for s2 in scene)
        assert set(m.geom_contype[arm]) == {ARM_BITS} and set(m.geom_contype[scene]) == {SCENE_BITS}
    obstacle = build(worlds["paper-planar4-obstacle"], radius_m=0.05)
    assert len(obstacle.obstacles) == 1 and obstacle.obstacles[0].appear_at_s == 45.0


@pytest.mark.parametrize("scene", ["paper-planar4", "paper-pa10"])
def test_the_servo_is_a_first_order_lag_on_each_joint_alone(worlds, scene):
    """M(q) (qdot_cmd - qdot) / tau: one joint commanded from rest follows the discrete
    first-order lag c (1 - (1 - dt/tau)^k), and the others stay still (the coupled inertia is
    the servo's own), in gravity (compensated)."""
    w = worlds[scene]
    b = build(w, radius_m=0.05, physics_rate_hz=1000.0)
    m, d = b.model, mujoco.MjData(b.model)
    q0 = [0.3, -0.5, 0.2, 1.2, 0.1, 0.6, 0.0][: w.arm.n]
    d.qpos[b.qpos_adr] = q0
    mujoco.mj_forward(m, d)
    tau, j, c = 0.02, 2, 0.5
    servo = Servo(b, tau)
    cmd = np.zeros(w.arm.n)
    cmd[j] = c
    servo.set(cmd)
    steps = int(round(tau / m.opt.timestep))
    for _ in range(steps):
        servo.apply(d)
        mujoco.mj_step(m, d)
    v = d.qvel[b.dof_adr]
    assert v[j] == pytest.approx(c * (1 - (1 - m.opt.timestep / tau) ** steps), rel=0.01)
    assert np.abs(np.delete(v, j)).max() < 5e-3 * c  # the step-old M, Coriolis


def test_a_model_that_does_not_load_is_named_with_its_file(tmp_path):
    """A URDF whose collision mesh is missing: amsipd reads it (no meshes), MuJoCo does not."""
    robots = ROOT / "config" / "robots"
    urdf = (robots / "panda.urdf").read_text().replace(
        '<link name="panda_link3"/>', '<link name="panda_link3"><collision><geometry>'
        '<mesh filename="meshes/link3_missing.stl"/></geometry></collision></link>')
    (tmp_path / "panda_bad.urdf").write_text(urdf)
    (tmp_path / "panda_bad.yaml").write_text((robots / "panda.yaml").read_text().replace(
        "urdf: panda.urdf", "urdf: panda_bad.urdf"))
    scene = tmp_path / "scene.yaml"
    scene.write_text((ROOT / "config" / "scenes" / "panda-box.yaml").read_text().replace(
        "robot: panda", f"robot: {tmp_path / 'panda_bad.yaml'}"))
    w = load_world(str(scene))
    with pytest.raises(DriverConfigError, match=r"the model does not load: .*panda_bad\.urdf.*"
                       r"link3_missing\.stl"):
        MujocoArm(w.arm, {"scene": str(scene)})
