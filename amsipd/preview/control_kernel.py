"""The preview control law and its safety layer as one compiled step (numba, GIL released).

``control_step`` computes exactly what :meth:`amsipd.preview.control.PreviewController.command_numpy`
computes (eqs. 11-12 of the paper with the task-space feedback and the safety layer of
docs/spec.md section 2; see :mod:`amsipd.preview.control` for the law in readable numpy), for
one configuration, with the task's rows from :func:`amsipd.core.task_kernels.task_rows_one` (the
one definition of J_t and e_t).

Why a kernel: in the daemon the control thread wakes every 2 ms from a sleep with cold caches,
where the numpy version's ~100 small-array calls cost 0.35 ms of CPU per cycle while holding
the GIL most of that time (measured: docs/notes.md, "The loop timing investigation"). The
kernel does the same arithmetic in a few microseconds, with the GIL released, so the frame loop
and the optimizer thread are not held up by the control thread.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core import jit  # noqa: F401  (numba's cache keyed by all the kernel sources: before any @njit)

from ..core.kernels import NJIT, clearance_batch, frames_one, wrap_one
from ..core.task_kernels import TASK_POSITION, task_rows_one


@njit(**NJIT)
def _limit(task, null, coef, vmax, out):
    """out = task + alpha coef null with the largest alpha <= 1 inside the velocity limits, or the
    task term scaled uniformly if it alone exceeds one (control.PreviewController.limit);
    returns the overall scale."""
    n = task.shape[0]
    ratio = 0.0
    for j in range(n):
        ratio = max(ratio, abs(task[j]) / vmax[j])
    if ratio >= 1.0:
        for j in range(n):
            out[j] = task[j] / ratio
        return 1.0 / ratio
    inside = True
    for j in range(n):
        v = task[j] + coef * null[j]
        if abs(v) > vmax[j]:
            inside = False
    if inside:
        for j in range(n):
            out[j] = task[j] + coef * null[j]
        return 1.0
    alpha = np.inf
    for j in range(n):
        nj = coef * null[j]
        if nj > 0:
            alpha = min(alpha, (vmax[j] - task[j]) / nj)
        elif nj < 0:
            alpha = min(alpha, (-vmax[j] - task[j]) / nj)
    alpha = min(1.0, max(0.0, alpha))
    for j in range(n):
        out[j] = task[j] + alpha * (coef * null[j])
    return 1.0


@njit(**NJIT)
def _within_limits(q, q_next, lo, hi, cont, margin):
    """Every joint stays ``margin`` inside its limits or moves no further out (continuous joints
    always pass)."""
    for j in range(q.shape[0]):
        if cont[j]:
            continue
        ok_hi = q_next[j] <= hi[j] - margin or q_next[j] <= q[j]
        ok_lo = q_next[j] >= lo[j] + margin or q_next[j] >= q[j]
        if not (ok_hi and ok_lo):
            return False
    return True


@njit(**NJIT)
def _null_direction(g, N, vmax, out):
    """N g scaled to the joint velocity limits into ``out``; False where g is not finite or N g
    vanishes (the clearance does not depend on the null space)."""
    n = g.shape[0]
    for j in range(n):
        if not math.isfinite(g[j]):
            return False
    norm = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += N[i, j] * g[j]
        out[i] = s
        norm = max(norm, abs(s) / vmax[i])
    if norm < 1e-9:
        return False
    for i in range(n):
        out[i] /= norm
    return True


@njit(**NJIT)
def _s_min_at(q, chain, m, task_code, x_d, tm):
    """The smallest singular value of the task Jacobian at ``q`` (n,) rad."""
    n = q.shape[0]
    o = np.empty((n + 1, 3))
    z = np.empty((n + 3, 3))
    frames_one(q, chain, o, z)
    J = np.zeros((tm, n))
    e = np.empty(tm)
    task_rows_one(o, z, task_code, m, x_d, J, e)
    return np.linalg.svd(J)[1][-1]


@njit(**NJIT)
def control_step(q, x_d, xdot_d, q_target, dt_s, gains, kv_per_s, safety, min_clear_m,
                 min_hand_m, floor_m, chain, m, task_code, lo, hi, vmax, cont, seg_from, seg_to, seg_pen,
                 per_link, poly, boxes, sdf, sdf_geom, null_scales, repulse_scales, limit_zone_rad,
                 limit_margin_rad, limit_gain_per_s, hand_zone_m, rcond, sigma0, lambda_max,
                 singular_guard, out_qdot):
    """One control step for configuration ``q`` (n,) rad: writes the joint velocity (rad/s) into
    ``out_qdot`` and returns (scale, null_scale, repulsing, body clearance one step ahead (m),
    position error |p_d - p| (m), orientation error (deg; NaN for a position task), safe).
    ``x_d`` (target_w,) and ``xdot_d`` (task_m,) the task's target and feed-forward, ``gains``
    (task_m,) K (1/s), ``task_code`` the kind (amsipd.core.task_kernels), ``floor_m`` the body
    clearance (m) that the task's own motion may not take a point below (the nearest band); the
    other arguments as in :class:`amsipd.preview.control.PreviewController` and its module
    constants."""
    n = q.shape[0]
    tm = xdot_d.shape[0]  # the task's rows
    o = np.empty((n + 1, 3))
    z = np.empty((n + 3, 3))  # rows n+1, n+2: the TCP's x and y axes
    frames_one(q, chain, o, z)
    J = np.zeros((tm, n))
    e = np.empty(tm)
    err, err_rad = task_rows_one(o, z, task_code, m, x_d, J, e)
    err_deg = np.nan if task_code == TASK_POSITION else math.degrees(err_rad)
    _, sv, vh = np.linalg.svd(J)
    s_min = sv[-1]
    if s_min >= sigma0:
        Jp = np.ascontiguousarray(np.linalg.pinv(J, rcond))
        N = np.eye(n) - Jp @ J
    else:  # near a singularity: damped (numerical filtering, control.damped_pinv)
        lam2 = (1.0 - (s_min / sigma0) ** 2) * lambda_max * lambda_max
        Jp = np.ascontiguousarray(J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(tm)))
        # ... but the null space exact (control.null_projector): I - Jp J of the damped Jp
        # would move the TCP along the weak direction
        # (the loop's names are its own: judge below is a closure, inlined by numba)
        N = np.eye(n)
        tol = rcond * sv[0]
        for sk in range(sv.shape[0]):
            if sv[sk] > tol:
                for ni in range(n):
                    for nj in range(n):
                        N[ni, nj] -= vh[sk, ni] * vh[sk, nj]
    # task term J_t^+ (xdot_d + K e_t) (eq. 11 with task-space feedback)
    w = np.empty(tm)
    for r in range(tm):
        w[r] = xdot_d[r] + gains[r] * e[r]
    task = Jp @ w
    # null-space term N K_v (q_d(t*) - q) (eq. 12), the short way round on continuous joints
    dq = np.empty(n)
    for j in range(n):
        dj = q_target[j] - q[j]
        if cont[j]:
            dj = wrap_one(dj)
        dq[j] = kv_per_s * dj
    null = N @ dq
    if s_min < singular_guard:  # the optimizer's pull may not bring the arm nearer a
        # singularity of the task (control.PreviewController.guard_singular)
        qa = q + dt_s * task
        if _s_min_at(qa + dt_s * null, chain, m, task_code, x_d, tm) < \
                _s_min_at(qa, chain, m, task_code, x_d, tm):
            null[:] = 0.0
    if not safety:
        s = _limit(task, null, 1.0, vmax, out_qdot)
        return s, 1.0, False, np.nan, err, err_deg, True
    # push away from joint limits, inside the null space
    push = np.zeros(n)
    for j in range(n):
        if not cont[j]:
            up = max(0.0, (q[j] - (hi[j] - limit_zone_rad)) / limit_zone_rad)
            down = max(0.0, ((lo[j] + limit_zone_rad) - q[j]) / limit_zone_rad)
            push[j] = limit_gain_per_s * limit_zone_rad * (down - up)
    null = null + N @ push
    qb = np.empty((1, n))
    qb[0] = q
    body1 = np.empty(1)
    hand1 = np.empty(1)
    clearance_batch(qb, chain, m, seg_from, seg_to, seg_pen, per_link, poly, boxes,
                    sdf, sdf_geom, body1, hand1)
    hand0 = hand1[0]
    body0 = body1[0]
    need_body = min(body0, min_clear_m)
    need_hand = min(hand0, min_hand_m)
    n_null = null_scales.shape[0]
    n_rep = repulse_scales.shape[0]
    cap = n_null + 2 * n_rep
    cands = np.empty((cap, n))
    scales = np.empty(cap)
    body = np.empty(cap)
    hand_ok = np.zeros(cap, np.bool_)
    inside = np.zeros(cap, np.bool_)
    qn = np.empty((1, n))

    def judge(k):  # closure: clearance one step ahead of candidate k; True if it is safe
        for j in range(n):
            qn[0, j] = q[j] + cands[k, j] * dt_s
        clearance_batch(qn, chain, m, seg_from, seg_to, seg_pen, per_link, poly,
                        boxes, sdf, sdf_geom, body1, hand1)
        body[k] = body1[0]
        hand_ok[k] = hand1[0] >= need_hand - 1e-12
        inside[k] = _within_limits(q, qn[0], lo, hi, cont, limit_margin_rad)
        return (body1[0] >= need_body - 1e-12) and hand_ok[k] and inside[k]

    # as much of the optimizer's wish as is safe: the first safe scale wins
    for k in range(n_null):
        scales[k] = _limit(task, null, null_scales[k], vmax, cands[k])
        if judge(k):
            out_qdot[:] = cands[k]
            return scales[k], null_scales[k], False, body[k], err, err_deg, True
    # the hand's own motion would bring the arm closer: escape through the null space along the
    # clearance gradients (central differences)
    eps = 1e-5
    probes = np.empty((2 * n, n))
    for i in range(n):
        for j in range(n):
            probes[i, j] = q[j]
            probes[n + i, j] = q[j]
        probes[i, i] += eps
        probes[n + i, i] -= eps
    pb = np.empty(2 * n)
    ph = np.empty(2 * n)
    clearance_batch(probes, chain, m, seg_from, seg_to, seg_pen, per_link, poly,
                    boxes, sdf, sdf_geom, pb, ph)
    g = np.empty(n)
    dirs = np.empty((2, n))
    n_dirs = 0
    for which in range(2):
        if which == 1 and not hand0 < hand_zone_m:
            break
        src = pb if which == 0 else ph
        for j in range(n):
            g[j] = (src[j] - src[n + j]) / (2 * eps)
        if _null_direction(g, N, vmax, dirs[n_dirs]):
            n_dirs += 1
    total = n_null
    for i in range(n_dirs):
        for b in range(n_rep):
            scales[total] = _limit(task, dirs[i], repulse_scales[b], vmax, cands[total])
            total += 1
    for k in range(n_null, total):
        if judge(k):
            out_qdot[:] = cands[k]
            return scales[k], 0.0, True, body[k], err, err_deg, True
    # nothing keeps the clearance: the one that gets closest, a hand-link penetration last
    best = 0
    best_v = -np.inf
    for k in range(total):
        v = body[k] if hand_ok[k] else body[k] - 1e3
        if v > best_v:
            best_v = v
            best = k
    # safe all the same where the task's own motion (the last null scale, 0) is what brings the
    # point nearer: no nearer than it, out of the nearest band, the hand link out, joints inside
    safe = (hand_ok[best] and inside[best] and body[best] >= body[n_null - 1] - 1e-12
            and body[best] >= min(body0, floor_m) - 1e-12)
    out_qdot[:] = cands[best]
    return scales[best], 0.0, best >= n_null, body[best], err, err_deg, safe
