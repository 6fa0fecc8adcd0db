"""Where a pose scene's margins are: a shape that holds the task (position and orientation) along
the whole path, tracked through the self-motion that remains, and its smallest joint-limit margin
and smallest S along the path.

    python bench/scene_margins.py --scene panda-box-pose
    python bench/scene_margins.py --scene panda-box-pose --orientation 180,0,45 --orientation 180,0,-45

For each candidate orientation (the scene's own, or each ``--orientation R,P,Y`` in deg, the
planar arms' ``A`` the hand's angle; ``--axis X,Y,Z`` for an axis task): random shapes within the
limits are projected onto the task at the path's start (damped least squares on all the task's
rows, ``posekit.PoseScene.task_rows``), the best by the objective below climb it through the
self-motion, and each is then tracked along the path: at each sample the previous shape is
projected onto the new target and climbs again through the self-motion (null-space steps of the
task Jacobian, re-projected). The objective is S (``amsipd.core.index.evaluate`` on the same
shapes: amsipd's arm with the task where the core carries it, else U of the position arm plus E
of the task's null space, eqs. 6, 13-17) less a penalty within ``--margin-deg`` of a joint limit.
What is printed for the best track: the smallest joint-limit margin (deg, which joint, when), the
smallest S and the smallest clearance of the specified points (when) and of the chain of joint
origins from joint 2 to the TCP. This is a search of the scene, not amsipd's controller: it shows
that a continuous branch within the limits with S > 0 exists, and where it is tight.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

import posekit
from posekit import rpy_matrix


def project(s, q, t_s, iters: int = 60, damping: float = 1e-4, tol: float = 1e-10):
    """q projected onto the task at t_s by damped least squares, clamped to the limits; returns
    q and the final error norm."""
    lo, hi = s.kin.lower, s.kin.upper
    q = np.clip(np.array(q, float), lo, hi)
    err = np.inf
    for _ in range(iters):
        e, J = s.task_rows(q, t_s)
        err = float(np.linalg.norm(e))
        if err < tol:
            break
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(len(e)), e), lo, hi)
    return q, err


class Index:
    """S of shapes q (N, n) for the scene's task (module docstring)."""

    def __init__(self, s):
        from amsipd.core import index, kinematics

        self.s, self.index, self.kin = s, index, kinematics
        self.arm, self.scene = s.world.arm, s.world.scene
        if not s.core_has_task:  # the task's ranks: the generic rank of J_i N_t
            rng = np.random.default_rng(12345)
            qs = self.arm.random_q(rng, 8)
            self.frames = [int(f) for f in self.arm.amsi_frames]
            ranks = np.zeros(len(self.frames), int)
            for q in qs:
                N = self._null(q)
                for i, f in enumerate(self.frames):
                    sv = np.linalg.svd(kinematics.jacobian(self.arm, q, f) @ N, compute_uv=False)
                    ranks[i] = max(ranks[i], int(np.sum(sv > 1e-9 * max(1.0, sv.max()))))
            self.ranks = ranks
            self.c_p = np.array([math.pi ** (p / 2) / math.gamma(p / 2 + 1) for p in ranks])

    def _null(self, q, t_s: float = 0.0):
        _, J = self.s.task_rows(q, t_s)
        return np.eye(len(q)) - np.linalg.pinv(J) @ J

    def S(self, q, t_s: float) -> np.ndarray:
        q = np.atleast_2d(q)
        r = self.index.evaluate(self.arm, self.scene, q)
        if self.s.core_has_task:
            return r.S
        E = np.zeros(len(q))
        for k, qk in enumerate(q):
            N = self._null(qk, t_s)
            for f, p, c in zip(self.frames, self.ranks, self.c_p):
                if p > 0:
                    sv = np.linalg.svd(self.kin.jacobian(self.arm, qk, f) @ N, compute_uv=False)
                    E[k] += c * np.prod(sv[:p])
        return E + r.U

    def clearance(self, q) -> float:
        return float(self.index.clearance(self.arm, self.scene, np.atleast_2d(q))[0][0])


def margins_rad(s, q) -> np.ndarray:
    return np.minimum(q - s.kin.lower, s.kin.upper - q)


def objective(s, idx, q, t_s, margin_rad, scale):
    m = margins_rad(s, q)
    return float(idx.S(q, t_s)[0] - scale * np.sum(np.maximum(0.0, margin_rad - m) ** 2) / margin_rad ** 2)


def climb(s, idx, q, t_s, margin_rad, scale, steps: int = 6, step_rad: float = 0.08):
    """Null-space hill climbing of the objective from q (on the task at t_s)."""
    f0 = objective(s, idx, q, t_s, margin_rad, scale)
    for _ in range(steps):
        _, J = s.task_rows(q, t_s)
        basis = np.linalg.svd(J)[2][J.shape[0]:]  # (n - m, n): the self-motion's directions
        h = 1e-4
        g = np.array([(objective(s, idx, q + h * v, t_s, margin_rad, scale)
                       - objective(s, idx, q - h * v, t_s, margin_rad, scale)) / (2 * h) for v in basis])
        if not np.any(g):
            break
        d = basis.T @ (g / np.linalg.norm(g))
        best = (f0, q)
        for a in (step_rad, step_rad / 3, step_rad / 10):
            qa, err = project(s, q + a * d, t_s)
            if err < 1e-8:
                fa = objective(s, idx, qa, t_s, margin_rad, scale)
                if fa > best[0]:
                    best = (fa, qa)
        if best[1] is q:
            step_rad /= 4
            continue
        f0, q = best
    return q, f0


def track(s, idx, q0, times, margin_rad, scale):
    """A shape per path sample, each from the one before (projected, then climbed)."""
    qs, q = [], q0
    for t in times:
        q, err = project(s, q, t)
        if err > 1e-6:
            return None
        q, _ = climb(s, idx, q, t, margin_rad, scale, steps=3, step_rad=0.03)
        qs.append(q)
    return np.array(qs)


def beam(s, idx, times, rng, width: int, fresh: int, step_rad: float, min_margin_rad: float,
         null_step_rad: float = 0.12):
    """A chain of shapes, one per path sample, that keeps the smallest S along it as large as it
    can (a beam search of width ``width``): each sample's candidates are the last sample's
    shapes projected onto the new target, moved a ``null_step_rad`` either way along each
    self-motion direction first, and ``fresh`` random shapes projected; consecutive shapes of a
    chain differ by at most ``step_rad`` in every joint; a shape within ``min_margin_rad`` of a
    joint limit is not taken. Returns the chain (samples, n) or None."""
    def layer_scores(Q, t):
        S = idx.S(Q, t) if s.core_has_task else np.array([idx.S(q, t)[0] for q in Q])
        ok = margins_rad(s, Q).min(axis=1) >= min_margin_rad
        return np.where(ok, S, -np.inf)

    def on_task(seeds, t):
        out = []
        for q in seeds:
            q, err = project(s, q, t)
            if err < 1e-8:
                out.append(q)
        return np.array(out).reshape(-1, s.kin.n)

    prev_q, prev_v, back = None, None, []
    for k, t in enumerate(times):
        seeds = list(rng.uniform(s.kin.lower, s.kin.upper, size=(fresh if k else 4 * fresh, s.kin.n)))
        if prev_q is not None:
            for q in prev_q:
                seeds.append(q)
                _, J = s.task_rows(q, t)
                for v in np.linalg.svd(J)[2][J.shape[0]:]:
                    seeds += [q + null_step_rad * v, q - null_step_rad * v]
        Q = on_task(seeds, t)
        if not len(Q):
            return None
        score = layer_scores(Q, t)
        if prev_q is None:
            value, parent = score, np.full(len(Q), -1)
        else:
            near = np.max(np.abs(Q[:, None, :] - prev_q[None, :, :]), axis=-1) <= step_rad  # (N, P)
            cand = np.where(near, prev_v[None, :], -np.inf)
            parent = np.argmax(cand, axis=1)
            value = np.minimum(cand[np.arange(len(Q)), parent], score)
            value[~near.any(axis=1)] = -np.inf
        keep = np.argsort(-value)[:width]
        keep = keep[np.isfinite(value[keep])]
        if not len(keep):
            return None
        prev_q, prev_v = Q[keep], value[keep]
        back.append((Q[keep], parent[keep]))
    chain, i = [], 0  # the best of the last layer (sorted first), then its parents
    for Qk, par in reversed(back):
        chain.append(Qk[i])
        i = par[i]
    return np.array(chain[::-1])


def measure(s, idx, times, qs) -> dict:
    names = s.world.arm.joint_names
    m = np.array([margins_rad(s, q) for q in qs])
    S = idx.S(qs, 0.0) if s.core_has_task else np.array([idx.S(q, t)[0] for q, t in zip(qs, times)])
    clear = np.array([idx.clearance(q) for q in qs])
    k, j = np.unravel_index(np.argmin(m), m.shape)
    out = {"joint_margin_min_deg": float(np.degrees(m[k, j])), "joint_margin_joint": names[j],
           "joint_margin_t_s": float(times[k]), "S_min": float(S.min()),
           "S_min_t_s": float(times[np.argmin(S)]), "S_mean": float(S.mean()),
           "body_clearance_min_m": float(clear.min()), "body_clearance_t_s": float(times[np.argmin(clear)])}
    if len(s.boxes):
        chain = np.array([posekit.segment_box(c[:-1], c[1:], s.boxes)[0].min()
                          for c in (s.kin.chain(q) for q in qs)])
        out["chain_clearance_min_m"] = float(chain.min())
    out["task_error_max"] = float(max(np.linalg.norm(s.task_rows(q, t)[0]) for q, t in zip(qs, times)))
    return out


def search(s, starts: int, keep: int, samples: int, margin_deg: float, seed: int,
           beam_width: int = 150, beam_margin_deg: float = 10.0) -> dict:
    idx = Index(s)
    rng = np.random.default_rng(seed)
    margin_rad = math.radians(margin_deg)
    times = np.linspace(0.0, s.path.duration_s, samples)
    cands = []
    for q in rng.uniform(s.kin.lower, s.kin.upper, size=(starts, s.kin.n)):
        q, err = project(s, q, 0.0)
        if err < 1e-8:
            cands.append(q)
    if not cands:
        return {"reachable_at_start": False}
    scale = max(1e-3, float(np.percentile(idx.S(np.array(cands), 0.0) if s.core_has_task else
                                          [idx.S(q, 0.0)[0] for q in cands[:50]], 90)))
    scored = sorted(((objective(s, idx, q, 0.0, margin_rad, scale), i) for i, q in enumerate(cands)),
                    reverse=True)
    best = None
    for _, i in scored[:keep]:
        q, _ = climb(s, idx, cands[i], 0.0, margin_rad, scale)
        qs = track(s, idx, q, times, margin_rad, scale)
        if qs is None:
            continue
        r = measure(s, idx, times, qs)
        r["q_start_rad"] = [round(float(x), 4) for x in qs[0]]
        r["method"] = "tracked"
        key = (min(r["S_min"], 0.0), r["joint_margin_min_deg"] > 0, r["S_min"] + 1e-3 * r["joint_margin_min_deg"])
        if best is None or key > best[0]:
            best = (key, r)
    vmin = float(np.min(s.world.arm.vmax_rad_s))
    step_rad = 0.5 * vmin * float(times[1] - times[0])  # half the slowest joint's limit
    qs = beam(s, idx, times, rng, width=beam_width, fresh=60, step_rad=step_rad,
              min_margin_rad=math.radians(beam_margin_deg)) if beam_width else None
    if qs is not None:
        r = measure(s, idx, times, qs)
        r["q_start_rad"] = [round(float(x), 4) for x in qs[0]]
        r["method"] = f"beam {beam_width}, steps <= {step_rad:.3f} rad"
        key = (min(r["S_min"], 0.0), r["joint_margin_min_deg"] > 0, r["S_min"] + 1e-3 * r["joint_margin_min_deg"])
        if best is None or key > best[0]:
            best = (key, r)
    out = {"reachable_at_start": True, "starts_on_task": len(cands), "tracks": keep,
           "samples": samples, "core_carries_task": s.core_has_task}
    return out | (best[1] if best else {"tracked": False})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", required=True)
    ap.add_argument("--orientation", action="append", default=[],
                    help="R,P,Y deg (a planar arm: the hand's angle A deg) instead of the scene's")
    ap.add_argument("--axis", action="append", default=[], help="X,Y,Z instead of the scene's")
    ap.add_argument("--tool", default=None, help="X,Y,Z,ROLL,PITCH,YAW (m, deg) instead of the scene's tool")
    ap.add_argument("--starts", type=int, default=400)
    ap.add_argument("--keep", type=int, default=4, help="tracks followed from the best starts")
    ap.add_argument("--samples", type=int, default=41, help="path samples tracked")
    ap.add_argument("--margin-deg", type=float, default=15.0)
    ap.add_argument("--beam", type=int, default=150, help="the beam search's width (0: tracking only)")
    ap.add_argument("--beam-margin-deg", type=float, default=10.0,
                    help="the beam search takes no shape nearer a joint limit than this")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    tool = None
    if args.tool:
        v = [float(x) for x in args.tool.split(",")]
        tool = {"xyz_m": v[:3], "rpy_deg": v[3:6]}
    s = posekit.load(args.scene, tool=tool)
    variants = [("scene", None, None)]
    variants += [(o, [float(x) for x in o.split(",")], None) for o in args.orientation]
    variants += [(a, None, [float(x) for x in a.split(",")]) for a in args.axis]
    if len(variants) > 1:
        variants = variants[1:]
    results = {}
    for label, rpy, axis in variants:
        if rpy is not None:
            s.R_d = rpy_matrix([0, 0, rpy[0]] if len(rpy) == 1 else rpy)
        if axis is not None:
            s.axis_d = np.asarray(axis) / np.linalg.norm(axis)
        results[label] = search(s, args.starts, args.keep, args.samples, args.margin_deg, args.seed,
                                args.beam, args.beam_margin_deg)
        print(label, json.dumps(results[label]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
