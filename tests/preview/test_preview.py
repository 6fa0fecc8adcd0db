"""Preview control (docs/spec.md section 2, eqs. 11-12), the 1-step GA (section 3) and the safety layer."""

import numpy as np
import pytest

from helpers.fitness import Peak
from helpers.tier import FAST

from amsipd.core.angles import wrap
from amsipd.schema.robot_scene import ControlConfig, GAConfig
from amsipd.preview.control import SIGMA0_M, PreviewController
from amsipd.errors import OptimizerError
from amsipd.preview.ga import ImaginaryArm, OneStepGA
from amsipd.core.index import clearance
from amsipd.core.kinematics import hand
from amsipd.core.rotations import so3_exp
from amsipd.core.task import pack_target, task_jacobian, tcp_pose
from amsipd.core.world import World, build_arm
from amsipd.preview.pipeline import start_configuration


def test_ga_follows_a_moving_peak():
    ga = OneStepGA(Peak(), GAConfig(population=40), seed=3)
    for f in range(200):
        best = ga.step(np.array([0.01 * f]))
    assert abs(wrap(best.q[0] - 0.01 * 199)) < 0.05
    assert best.S > 0.99


def test_fixed_seed_reproduces(planar):
    def run():
        ga = OneStepGA(ImaginaryArm(planar.arm, planar.scene), GAConfig(population=60), seed=5)
        return [ga.step(planar.scene.path.position(10.0 + 0.1 * f)).S for f in range(5)]

    assert run() == run()


def test_nan_fitness_holds_last_best_or_raises():
    ga = OneStepGA(Peak(nan=True), GAConfig(population=10, random_immigrants=2), seed=0)
    with pytest.raises(OptimizerError, match="no result yet"):
        ga.step(np.array([0.0]))
    ok = OneStepGA(Peak(), GAConfig(population=10, random_immigrants=2), seed=0)
    first = ok.step(np.array([0.0]))
    ok.fitness = Peak(nan=True)
    assert ok.step(np.array([0.0])) is first
    ok.genes = ok.genes[:0]
    assert ok.step(np.array([0.0])) is first


def _worst_clearance(planar, safety: bool) -> tuple[float, float]:
    arm, sc = planar.arm, planar.scene
    ctl = PreviewController(arm, sc, ControlConfig(kv_per_s=5.0), safety=safety)
    q = start_configuration(planar, 0)
    bad = q + np.array([-1.5, 1.5, -1.5, 1.5])  # pulls the shape hard through the workpiece
    dt = 1 / 33
    body0, _ = clearance(arm, sc, q)
    worst = float(body0)
    for f in range(60):
        t = f * dt
        rdot = (sc.path.position(t + dt) - sc.path.position(t)) / dt
        q = q + ctl.command(q, sc.path.position(t), rdot, bad, dt).qdot * dt
        worst = min(worst, float(clearance(arm, sc, q)[0]))
    return float(body0), worst


def test_safety_keeps_body_out_of_band_1_under_a_bad_target(planar):
    body0, unsafe = _worst_clearance(planar, safety=False)
    assert unsafe < planar.scene.dh_m  # the bad target really drags a body point into band 1
    body0, worst = _worst_clearance(planar, safety=True)
    assert worst >= min(body0, planar.scene.dh_m) - 1e-9


MIN_STATES = 105  # one whole period of the kinds of state below (i % 3, i % 5, i % 7)
# the worlds of the law's test: the paper's arms with a position task (today's), and with an
# oriented task (issue 28): the planar arm's pose (position and hand angle, 3 rows), the PA10's
# pose (6 rows) and tool axis (5 rows)
TASK_WORLDS = {"planar": ("planar", "position"), "pa10": ("pa10", "position"),
               "planar-pose": ("planar", "pose"), "pa10-pose": ("pa10", "pose"),
               "pa10-axis": ("pa10", "axis")}


def task_world(request, name: str) -> tuple[World, np.ndarray]:
    """The world of TASK_WORLDS' ``name`` and a start shape near its object (the position
    task's: its path has no orientation to start an oriented task's search from)."""
    base, task = TASK_WORLDS[name]
    w = request.getfixturevalue(base)
    q_near = start_configuration(w, 0)
    if task == "position":
        return w, q_near
    arm = build_arm(w.config.robot, task=task)
    return World(w.config, arm, w.scene), q_near


def random_target(arm, q, rng, pos_m: float = 0.01, rot_rad: float = 0.02) -> np.ndarray:
    """x_d near the TCP's task at q: its position moved by ~pos_m, its orientation turned by
    ~rot_rad about a random axis (the plane's normal for a planar arm)."""
    if arm.task_kind == "position":
        return hand(arm, q) + rng.normal(0, pos_m, arm.m)
    p, R = tcp_pose(arm, q)
    w = rng.normal(0, rot_rad, 3)
    if arm.m == 2:
        w[:2] = 0.0
    return pack_target(arm, p[: arm.m] + rng.normal(0, pos_m, arm.m), so3_exp(w) @ R)


@pytest.mark.parametrize("world", list(TASK_WORLDS))
@pytest.mark.parametrize("safety,hand_m", [(True, 0.0), (True, 0.02), (False, 0.0)])
def test_compiled_step_is_the_numpy_law(world, safety, hand_m, request):
    """command (the compiled step the control thread runs) gives what command_numpy gives, on
    random states that reach every branch: the optimizer's pull let through, cut, an escape
    through the null space, and the closest-fallback; with and without a hand-link margin;
    for a position task and for the oriented ones (their orientation rows, gains and error).
    The states run until each branch has been met (at least MIN_STATES of them, at most 600):
    the numpy law takes ~50 ms a state, and 600 every time took 170 s for the six cases."""
    if FAST and world.startswith("pa10") and (safety, hand_m) != (True, 0.02):
        pytest.skip("the fast tier checks the PA10's compiled law with the hand margin only "
                    "(about 5 s a case); make test checks all three")
    w, q_near = task_world(request, world)
    arm, sc = w.arm, w.scene
    # distinct gains on the orientation rows: a row given the wrong gain shows
    ctl = PreviewController(arm, sc, ControlConfig(hand_clearance_m=hand_m, kp_rot_per_s=17.0),
                            safety=safety)
    rng = np.random.default_rng(7)
    branches = {}

    def every_branch_met() -> bool:
        keys = set(branches)
        met = any(k.startswith("scaled") for k in keys) and any("damped" in k for k in keys)
        if safety:
            met &= ({"null1.0", "null0.0"} <= keys and any("escape" in k for k in keys)
                    and any(k.endswith("fallback") for k in keys))
        return met

    for i in range(600):
        if i >= MIN_STATES and every_branch_met():
            break
        q = arm.random_q(rng, 1)[0]
        if i % 3 == 0:  # near the object: the safety layer has work to do
            q = q_near + rng.normal(0, 0.3, arm.n)
            q = np.clip(q, arm.lower_rad, arm.upper_rad)
        if i % 7 == 1:  # nearly stretched: a singular task Jacobian, the damped pseudo-inverse
            q = rng.normal(0, 0.01, arm.n)
        r_d = random_target(arm, q, rng)
        # every 5th: beyond the velocity limits (an oriented task's J_t^+ amplifies more: a
        # smaller feed-forward leaves the unscaled branches their share)
        rdot = rng.normal(0, (0.3 if arm.task_kind == "position" else 0.1) if i % 5 else 3.0,
                          arm.task_m)
        q_t = arm.random_q(rng, 1)[0]
        dt = float(rng.choice([0.002, 0.01, 1 / 33]))
        a = ctl.command(q, r_d, rdot, q_t, dt)
        b = ctl.command_numpy(q, r_d, rdot, q_t, dt)
        # an escape direction is a central difference (eps 1e-5 rad) of a clearance with kinks:
        # the two builds' last-bit differences in the clearance show up at ~1e-9 there
        tol = 1e-7 if b.repulsing else 1e-9
        np.testing.assert_allclose(a.qdot, b.qdot, rtol=tol, atol=tol)
        assert (a.scale, a.null_scale, a.repulsing) == pytest.approx((b.scale, b.null_scale, b.repulsing), rel=1e-9)
        if safety:
            assert a.clearance_m == pytest.approx(b.clearance_m, rel=1e-9, abs=1e-12)
        assert a.error_m == pytest.approx(b.error_m, rel=1e-9) and a.safe == b.safe
        if arm.task_kind == "position":
            assert np.isnan(a.error_deg) and np.isnan(b.error_deg)
        else:
            assert a.error_deg == pytest.approx(b.error_deg, rel=1e-9, abs=1e-12)
        key = ("scaled" if b.scale < 1 else "") + ("escape" if b.repulsing else f"null{b.null_scale}")
        if np.linalg.svd(task_jacobian(arm, q), compute_uv=False)[-1] < SIGMA0_M:
            key += "-damped"
        if not b.safe:
            key += "-fallback"
        branches[key] = branches.get(key, 0) + 1
    if safety:  # the cases above really reached the branches they are meant to
        assert {"null1.0", "null0.0"} <= set(branches) and any("escape" in k for k in branches), branches
        assert any(k.endswith("fallback") for k in branches), branches
    assert any(k.startswith("scaled") for k in branches), branches
    assert any("damped" in k for k in branches), branches


def test_chain_target_selector_moves_the_target_continuously_along_checked_segments(pa10):
    """The chain selector (PA10): the returned q_d has the hand on r_d(t), lies within
    reach_rad of the actual shape, inside the joint limits, with S > 0 all along the straight
    segment from the actual shape; a pool whose only peak lies across the object gives None."""
    from amsipd.core.closure import dls_project
    from amsipd.core.index import evaluate
    from amsipd.preview.ga import Ranked
    from amsipd.preview.selector import TargetSelector

    arm, sc = pa10.arm, pa10.scene
    fit = ImaginaryArm(arm, sc, 4)
    ga = OneStepGA(fit, GAConfig(), seed=3)
    q = start_configuration(pa10, 0)
    sel = TargetSelector(fit, seed=3)
    t = 5.0
    now, star = sc.path.position(t), sc.path.position(t + sc.preview_s)
    ga.step(star, actual_q=q)
    pick = sel.choose(ga.ranked, q, star, now, sc.path.position(t + 2.0))
    assert pick is not None
    q_d, S_peak, source = pick
    assert source in ("ga", "local") and S_peak > 0
    np.testing.assert_allclose(hand(arm, q_d), now, atol=1e-4)  # a pure change of shape
    assert np.all((q_d >= arm.lower_rad) & (q_d <= arm.upper_rad))
    assert np.max(np.abs(q_d - q)) <= sel.reach_rad + 0.3  # the closure moves the rest a little
    u = np.linspace(0, 1, 20)[:, None]
    seg = fit((q + u * (fit.genes_of(q_d) - q)), now)
    assert (seg.S[seg.reachable] > 0).all()
    # a peak better than the actual shape at r_d(t*) whose straight way from the actual shape
    # crosses S <= 0 at r_d(t): offered alone, it is refused, the shape is held instead
    qs, ok = dls_project(arm, arm.random_q(np.random.default_rng(7), 3000), star, iters=30)
    S_star = np.where(ok, evaluate(arm, sc, qs).S, -np.inf)
    S_here = float(fit(q[None], star).fitness[0])
    fresh = TargetSelector(fit, seed=3, local=0, reach_rad=10.0)
    k = None
    for i in np.argsort(-S_star)[:300]:
        if S_star[i] <= S_here:
            break
        way = fit(q + u * (qs[i] - q), now)
        if np.any(way.fitness <= 0) and fresh._near(fit.genes_of(q), qs[i:i + 1].copy())[0]:
            k = int(i)  # on the arm's side of every joint, better at t*, blocked on the way
            break
    assert k is not None, "no blocked peak found to offer"
    bad = Ranked(qs[k:k + 1], S_star[k:k + 1], qs[k:k + 1], S_star[k:k + 1])
    pick = fresh.choose(bad, q, star, now)
    assert pick is None or pick[2] == "local"  # the actual shape, never the blocked peak
