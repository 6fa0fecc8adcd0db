"""The preview control law (section 3, eqs. 11-12, docs/spec.md section 2) and its safety layer.

    qdot_d = J_t^+ (xdot_d + K e_t) + N_t K_v (q_d(t*) - q)

with the task's m rows (:mod:`amsipd.core.task`): J_t the task Jacobian (the TCP's
position rows, then its orientation rows for an axis or a pose task), e_t the task error (p_d - p,
then the orientation error), xdot_d the path's linear and angular velocity fed forward, K =
``kp_per_s`` on the position rows and ``kp_rot_per_s`` on the orientation rows. For a position
task (today's) this is J_n^+ (rdot_d + K_p (r_d - r)) + N K_v (q_d - q) exactly.

The first term tracks the task (with task-space feedback, our addition to eq. 11, so integration
drift does not accumulate); the second pulls the shape towards the imaginary arm's optimum
q_d(t*) in the null space N_t = I - J_t^+ J_t, where it cannot move the TCP's task. The null-space term is
cut first where a joint would exceed its velocity limit; if the hand's own term exceeds one, the
whole command is scaled uniformly (direction kept), as docs/spec.md section 2 says.

Safety layer (ours, not the paper's): before a command goes out, the specified points are checked
one step ahead. The null-space motion may never bring a body point nearer than ``clearance_m``
(default: outside all bands) or a hand-link point into the object; where the hand's own motion
would, the null space is used to move away from the object. Where it cannot (a point the task
itself carries: with a pose task the planar arm's wrist is fixed by the hand's pose, and the body
points next to it nearly so), the command that gets least close is still safe if it brings no
point nearer than the task's own motion does, none into the nearest band (dh) nor the hand link
into the object, and keeps the joints inside: the path's geometry, not the optimizer's wish,
brings the point there (the start-up path check has judged the path). Only what fails that is
unsafe, and the daemon holds the arm.

:meth:`PreviewController.command_numpy` states the law in numpy, step by step;
:meth:`PreviewController.command` runs the same arithmetic as one compiled step
(:mod:`amsipd.preview.control_kernel`, the GIL released), which is what the control thread calls.
The tests hold the two to the same result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.index import clearance
from ..core.model import ArmModel, HandPath, SceneModel, Workpiece
from ..core.rotations import so3_log
from ..core.task import orientation_error_deg, pack_target, pack_velocity, task_error, task_jacobian
from ..schema.robot_scene import ControlConfig
from .control_kernel import control_step

NULL_SCALES = (1.0, 0.5, 0.25, 0.0)  # tried in order: as much of the optimizer's wish as is safe
# (the last, 0, is the task's own motion: what the fallback's judgement compares with)
REPULSE_SCALES = (0.25, 0.5, 1.0, 2.0)  # null-space escape speeds tried, times the joint limits
LIMIT_ZONE_RAD = 0.3  # within this of a joint limit the null space pushes the joint back
# (continuous joints, whose limits span the circle, have no limit to keep away from)
LIMIT_MARGIN_RAD = 0.02  # a safe command keeps every joint this far inside its limits
LIMIT_GAIN_PER_S = 2.0  # gain of the null-space push away from a joint limit
HAND_ZONE_M = 0.02  # below this hand-link clearance the null space also moves the hand link away
PINV_RCOND = 1e-15  # J^+ drops singular values below this times the largest (numpy's default)
# Near a singularity of J_n (e.g. the arm stretched towards a target out of reach) J^+ is damped
# (numerical filtering): lambda^2 = (1 - (s_min / SIGMA0)^2) LAMBDA_MAX^2 below SIGMA0, so the task
# term stays bounded and does not flip sign from one cycle to the next. SIGMA0 is below the
# smallest singular value met along either paper scene (0.101 m/rad PA10, 0.712 planar4) and
# along the Panda's pose jobs near its shoulder singularity (q2 ~ 0: 0.015 m/rad), where a
# SIGMA0 of 0.05 dropped 90 % of the path's velocity along the weak direction (the hand 1.3 mm
# behind). The null-space projector N_t stays the exact one (null_projector): only the task
# term is damped.
SIGMA0_M = 0.01
LAMBDA_MAX_M = 0.05
# Below this smallest singular value the optimizer's null-space pull is dropped for a cycle
# where it would bring the task Jacobian nearer a singularity (its smallest singular value one
# step ahead lower with it than without): a target across a singularity (the Panda's q2 < 0
# while the arm is at q2 > 0) would drive the arm through it, where the damped task term lets
# the hand lag (3 mm on a pose job's path).
SINGULAR_GUARD_M = 0.05


@dataclass(frozen=True)
class Command:
    """One control step: the joint velocity (rad/s) and what shaped it."""

    qdot: np.ndarray
    scale: float  # uniform velocity-limit scaling applied (1 = none)
    null_scale: float  # fraction of the optimizer's null-space pull that was let through
    repulsing: bool  # the null space was used to move away from the object
    clearance_m: float  # body clearance one step ahead (m)
    error_m: float = float("nan")  # |p_d - p|, the TCP's distance from where it should be (m)
    error_deg: float = float("nan")  # the orientation error (deg): the rotation angle from the
    # TCP's to the desired (the tool axis's angle for an axis task); NaN for a position task
    safe: bool = True  # the command keeps the clearance and the joint-limit margin (False: the
    # safety layer found none that does and sent the one that gets least close)


def task_gains(arm: ArmModel, config: ControlConfig) -> np.ndarray:
    """K (task_m,) 1/s: ``kp_per_s`` on the task's position rows (the first m), ``kp_rot_per_s``
    on its orientation rows."""
    k = np.full(arm.task_m, float(config.kp_rot_per_s))
    k[: arm.m] = float(config.kp_per_s)
    return k


def desired(arm: ArmModel, path: HandPath, t_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """What the law tracks over one step from path time ``t_s[0]`` to ``t_s[1]`` (s), ``dt_s``
    (s) of real time: x_d(t_s[0]) (arm.target_w,) and the secant feed-forward xdot_d
    (arm.task_m,), the linear velocity (p_d(t_s[1]) - p_d(t_s[0])) / dt and, for an oriented
    task, the angular velocity rotvec(R_d(t_s[1]) R_d(t_s[0])^T) / dt (base frame): the TCP
    lands on x_d(t_s[1]), not on a tangent past a corner of the path or of its orientation."""
    p = path.position(t_s)
    v = (p[1] - p[0]) / dt_s
    if arm.task_kind == "position":
        return p[0], v
    R = path.rotation(t_s)
    if R is None:
        raise ValueError(f"task {arm.task_kind} of {arm.name}: the path has no orientation (a "
                         f"camera's path carries positions only; allowed: a path with "
                         f"orientation or axis for an oriented task)")
    omega = so3_log(R[1] @ R[0].T) / dt_s
    x_d = pack_target(arm, p[0], R[0])
    return x_d, pack_velocity(arm, v, omega, x_d)


def damped_pinv(J: np.ndarray) -> np.ndarray:
    """J^+ (numpy's pinv) away from singularities; J^T (J J^T + lambda^2 I)^-1 with
    lambda^2 = (1 - (s_min / SIGMA0_M)^2) LAMBDA_MAX_M^2 where the smallest singular value
    s_min < SIGMA0_M (numerical filtering)."""
    s_min = float(np.linalg.svd(J, compute_uv=False)[-1])
    if s_min >= SIGMA0_M:
        return np.linalg.pinv(J, PINV_RCOND)
    lam2 = (1.0 - (s_min / SIGMA0_M) ** 2) * LAMBDA_MAX_M ** 2
    return J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(J.shape[0]))


def null_projector(J: np.ndarray) -> np.ndarray:
    """N_t = I - J^+ J (n, n) with the exact pseudo-inverse (singular values below PINV_RCOND
    times the largest count as zero), also where the task term's J^+ is damped: the damped
    I - J^+ J is no projector onto J's null space, J (I - J^+ J) = lambda^2 (J J^T +
    lambda^2 I)^-1 J, so near a singularity the null-space pull would move the TCP along the
    weak direction, where the damped feedback hardly brings it back (the Panda near its
    shoulder singularity, q2 ~ 0, drifted 4.8 mm off a job's path under 0.3 rad/s of pull)."""
    _, s, vh = np.linalg.svd(J)
    if s[-1] >= SIGMA0_M:  # as the compiled step computes it (a candidate's judgement can sit
        return np.eye(J.shape[1]) - np.linalg.pinv(J, PINV_RCOND) @ J  # on a rounding's edge)
    keep = vh[: len(s)][s > PINV_RCOND * s[0]]
    return np.eye(J.shape[1]) - keep.T @ keep


class PreviewController:
    """Computes joint velocities for the actual arm from its configuration, the desired motion
    of the TCP's task (x_d, xdot_d: :func:`desired`) and the imaginary arm's configuration
    q_d(t*)."""

    def __init__(self, arm: ArmModel, scene: SceneModel, config: ControlConfig,
                 safety: bool | None = None):
        self.arm = arm
        self.scene = scene
        self.cfg = config
        self.safety = config.safety if safety is None else safety
        self.min_clear_m = (scene.dh_m * len(scene.v) if config.clearance_m is None
                            else config.clearance_m) + config.clearance_margin_m
        # where the task's own motion brings a body point nearer: never into the nearest band
        self.task_floor_m = min(self.min_clear_m, float(scene.dh_m))
        self.eye = np.eye(arm.n)
        self.gains = task_gains(arm, config)
        # the compiled step always gets these buffers: one array type whatever the caller passes
        # (a read-only or a writable array would otherwise each load a specialization of it)
        self._q, self._qt = np.empty(arm.n), np.empty(arm.n)
        self._r, self._rdot = np.empty(arm.target_w), np.empty(arm.task_m)
        self._step_consts = self._pack(scene)
        self._held: tuple | None = None  # (path, its held orientation's x_d, or None)

    def desired(self, path: HandPath, t_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """:func:`desired` for this arm, the control thread's way: where ``path`` holds its
        orientation (every segment's rotation vector zero) the orientation's part of x_d is
        packed once per path and its feed-forward is zero (the general secant, a rotation's
        logarithm and two packings in numpy, cost ~0.8 ms a call on a loaded machine)."""
        arm = self.arm
        if arm.task_kind == "position":
            return desired(arm, path, t_s, dt_s)
        held = self._held
        if held is None or held[0] is not path:
            still = path.rotvecs_rad is not None and not np.any(path.rotvecs_rad)
            tail = pack_target(arm, np.zeros(arm.m), path.rotation(0.0)) if still else None
            held = self._held = (path, tail)
        if held[1] is None:
            return desired(arm, path, t_s, dt_s)
        p = path.position(t_s)
        x_d = held[1].copy()
        x_d[: arm.m] = p[0]
        xdot_d = np.zeros(arm.task_m)
        xdot_d[: arm.m] = (p[1] - p[0]) / dt_s
        return x_d, xdot_d

    def _pack(self, scene: SceneModel) -> tuple:
        """The compiled step's arguments that do not change between calls, packed once (and
        again for a new workpiece)."""
        arm, config = self.arm, self.cfg
        return (
            self.gains, float(config.kv_per_s), bool(self.safety),
            float(self.min_clear_m), float(config.hand_clearance_m), self.task_floor_m,
            arm.chain, arm.m,
            int(arm.task_code), arm.lower_rad, arm.upper_rad,
            arm.vmax_rad_s, np.ascontiguousarray(arm.continuous), arm.seg_from, arm.seg_to,
            arm.seg_pen_only, arm.per_link, scene.polygon_m, scene.boxes_m,
            np.ascontiguousarray(scene.sdf_m, dtype=np.float32), scene.sdf_geom,
            np.array(NULL_SCALES), np.array(REPULSE_SCALES), LIMIT_ZONE_RAD, LIMIT_MARGIN_RAD,
            LIMIT_GAIN_PER_S, HAND_ZONE_M, PINV_RCOND, SIGMA0_M, LAMBDA_MAX_M, SINGULAR_GUARD_M)

    def use_workpiece(self, workpiece: Workpiece) -> None:
        """Judge from now on around ``workpiece`` (a new object map): the next command sees it
        (one attribute assignment, safe while another thread calls :meth:`command`)."""
        if workpiece.version == self.scene.workpiece.version:
            return
        scene = self.scene.with_workpiece(workpiece)
        consts = self._pack(scene)
        self.scene, self._step_consts = scene, consts

    def terms(self, q, x_d, xdot_d, q_target):
        """The task term J_t^+ (xdot_d + K e_t) and the null-space term N_t K_v (q_d - q)
        (rad/s), N_t itself and the task error e_t (task_m,)."""
        J = task_jacobian(self.arm, q, x_d)
        Jp = damped_pinv(J)
        N = null_projector(J)
        e = task_error(self.arm, q, x_d)
        task = Jp @ (xdot_d + self.gains * e)
        null = N @ (self.cfg.kv_per_s * self.arm.joint_diff(q_target, q))
        return task, null, N, e

    def guard_singular(self, q, x_d, task, null, dt_s: float) -> np.ndarray:
        """The null-space term, or zero where the task Jacobian's smallest singular value is
        below SINGULAR_GUARD_M and one step of it (after the task's) would lower it."""
        arm = self.arm

        def s_min(qq):
            return float(np.linalg.svd(task_jacobian(arm, qq, x_d), compute_uv=False)[-1])

        if s_min(q) >= SINGULAR_GUARD_M:
            return null
        qa = q + dt_s * task
        return np.zeros_like(null) if s_min(qa + dt_s * null) < s_min(qa) else null

    def limit_push(self, q, N) -> np.ndarray:
        """Null-space velocity (rad/s) that moves joints within LIMIT_ZONE_RAD of a limit back
        inside; zero elsewhere. It never moves the task (it is projected by N_t)."""
        lo, hi = self.arm.lower_rad, self.arm.upper_rad
        up = np.clip((q - (hi - LIMIT_ZONE_RAD)) / LIMIT_ZONE_RAD, 0.0, None)
        down = np.clip(((lo + LIMIT_ZONE_RAD) - q) / LIMIT_ZONE_RAD, 0.0, None)
        push = np.where(self.arm.continuous, 0.0, down - up)
        return N @ (LIMIT_GAIN_PER_S * LIMIT_ZONE_RAD * push)

    def limit(self, task: np.ndarray, null: np.ndarray) -> tuple[np.ndarray, float]:
        """task + alpha null with the largest alpha <= 1 that keeps |qdot_j| <= vmax_j; if the task
        term alone exceeds a limit, the whole command is scaled uniformly (direction kept).
        Returns the command and the overall scale (1 = the task term went through unscaled).

        The null-space term is budgeted first so that velocity limits cost shape, not tracking."""
        vmax = self.arm.vmax_rad_s
        ratio = float(np.max(np.abs(task) / vmax))
        if ratio >= 1.0:
            return task / ratio, 1.0 / ratio
        qdot = task + null
        if np.all(np.abs(qdot) <= vmax):
            return qdot, 1.0
        # largest alpha in [0, 1] with |task_j + alpha null_j| <= vmax_j for all j
        with np.errstate(divide="ignore", invalid="ignore"):
            hi = np.where(null > 0, (vmax - task) / null, np.where(null < 0, (-vmax - task) / null, np.inf))
        alpha = float(np.clip(np.min(hi), 0.0, 1.0))
        return task + alpha * null, 1.0

    def command(self, q, x_d, xdot_d, q_target, dt_s: float) -> Command:
        """The velocity command (rad/s) for the next ``dt_s`` seconds from configuration ``q``
        (rad), the task's target ``x_d`` (arm.target_w,) and feed-forward ``xdot_d``
        (arm.task_m,) (:func:`desired`; a position task: the TCP's position (m) and velocity
        (m/s)) and the imaginary arm's ``q_target`` (rad): :meth:`command_numpy` as one compiled
        step."""
        qdot = np.empty(self.arm.n)
        self._q[:], self._r[:], self._rdot[:], self._qt[:] = q, x_d, xdot_d, q_target
        scale, null_scale, repulsing, clear, err, err_deg, safe = control_step(
            self._q, self._r, self._rdot, self._qt, float(dt_s), *self._step_consts, qdot)
        return Command(qdot, float(scale), float(null_scale), bool(repulsing), float(clear),
                       float(err), float(err_deg), bool(safe))

    def command_numpy(self, q, x_d, xdot_d, q_target, dt_s: float) -> Command:
        """:meth:`command` in numpy: the readable statement of the law and the safety layer."""
        q = np.asarray(q, float)
        task, null, N, e = self.terms(q, x_d, xdot_d, q_target)
        null = self.guard_singular(q, x_d, task, null, dt_s)
        err = float(np.linalg.norm(e[: self.arm.m]))
        err_deg = float("nan") if self.arm.task_kind == "position" else \
            float(orientation_error_deg(self.arm, q, x_d))
        if not self.safety:
            qdot, s = self.limit(task, null)
            return Command(qdot, s, 1.0, False, float("nan"), err, err_deg, True)
        null = null + self.limit_push(q, N)
        body0, hand0 = clearance(self.arm, self.scene, q)
        need_body = min(float(body0), self.min_clear_m)  # stay out, or at least get no closer
        need_hand = min(float(hand0), self.cfg.hand_clearance_m)

        def judge(cands):
            q_next = q + cands * dt_s
            body, handc = clearance(self.arm, self.scene, q_next)
            hand_ok = handc >= need_hand - 1e-12
            inside = self._within_limits(q, q_next)
            ok = (body >= need_body - 1e-12) & hand_ok & inside
            return ok, body, hand_ok, inside

        # as much of the optimizer's wish as is safe (the usual case: one batch of candidates)
        tried = [self.limit(task, a * null) for a in NULL_SCALES]
        ok, body, hand_ok, inside = judge(np.array([c for c, _ in tried]))
        if ok.any():
            k = int(np.argmax(ok))
            return Command(tried[k][0], tried[k][1], NULL_SCALES[k], False, float(body[k]), err,
                           err_deg, True)
        # the hand's own motion would bring the arm closer: escape through the null space
        body_grad, hand_grad = self._clearance_gradients(q, N)
        escapes = [body_grad, hand_grad] if hand0 < HAND_ZONE_M else [body_grad]
        more = [self.limit(task, b * g) for g in escapes if g is not None for b in REPULSE_SCALES]
        if more:
            ok2, body2, hand_ok2, inside2 = judge(np.array([c for c, _ in more]))
            tried, ok = tried + more, np.r_[ok, ok2]
            body, hand_ok, inside = np.r_[body, body2], np.r_[hand_ok, hand_ok2], np.r_[inside, inside2]
        n_null = len(NULL_SCALES)
        safe = bool(ok.any())
        if safe:
            k = int(np.argmax(ok))
        else:  # nothing keeps the clearance: the one that gets closest, a hand-link penetration last
            k = int(np.argmax(np.where(hand_ok, body, body - 1e3)))
            # safe all the same where the task's own motion (null scale 0) is what brings the
            # point nearer: no nearer than it, out of the nearest band, the hand link out, the
            # joints inside
            safe = bool(hand_ok[k] and inside[k] and body[k] >= body[n_null - 1] - 1e-12
                        and body[k] >= min(float(body0), self.task_floor_m) - 1e-12)
        return Command(tried[k][0], tried[k][1], 0.0, k >= n_null, float(body[k]), err, err_deg,
                       safe)

    def _within_limits(self, q, q_next) -> np.ndarray:
        """Per candidate: every joint stays LIMIT_MARGIN_RAD inside its limits, or at least does
        not move further out than it is now (joint-limit guard)."""
        lo = self.arm.lower_rad + LIMIT_MARGIN_RAD
        hi = self.arm.upper_rad - LIMIT_MARGIN_RAD
        ok_hi = (q_next <= hi) | (q_next <= q)
        ok_lo = (q_next >= lo) | (q_next >= q)
        return np.all(ok_hi & ok_lo | self.arm.continuous, axis=-1)

    def _clearance_gradients(self, q, N, eps: float = 1e-5):
        """Null-space directions that increase the body and the hand-link clearance fastest,
        from one batch of central differences, each scaled to the joint velocity limits (rad/s);
        None where that clearance does not depend on the null space."""
        n = self.arm.n
        probes = np.concatenate([q + eps * self.eye, q - eps * self.eye])
        return tuple(self._null_direction((c[:n] - c[n:]) / (2 * eps), N)
                     for c in clearance(self.arm, self.scene, probes))

    def _null_direction(self, g, N):
        if not np.all(np.isfinite(g)):
            return None
        d = N @ g
        norm = float(np.max(np.abs(d) / self.arm.vmax_rad_s))
        if norm < 1e-9:
            return None
        return d / norm
