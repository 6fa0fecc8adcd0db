"""The peer on the same work: NEO (Haviland and Corke, RA-L 2021, the Robotics Toolbox for Python's
reactive QP controller) and amsipd on panda-box-pose, both measured by one code (Pinocchio).

    pip install -e '.[bench]'          # roboticstoolbox-python, qpsolvers, quadprog, pin
    python bench/bench_peer_neo.py --report docs/bench/bench_peer_neo.json

NEO as its ``examples/neo.py`` writes it, on the project's URDF (config/robots/panda.urdf, loaded
by the toolbox) with the scene's tool, following the scene's path instead of going to one goal:
each 10 ms cycle one QP in the joint velocities and 6 slacks,

    min 1/2 x^T Q x + c^T x,  Q = diag(lambda I_n, I_6 / e),  c = (-J_m, 0)   (J_m: jacobm)
    J_e(q) qdot + slack = v,   v = the path's velocity fed forward + p_servo(T_e, T_d(t), gain)
    joint_velocity_damper(ps, pi) rows, and a collision damper per link segment and box:
    -n^T J_p(q) qdot <= xi (d - d_s) / (d_i - d_s)  where d < d_i,
    -qdot_max <= qdot <= qdot_max, |slack| <= 10,

solved by qpsolvers (quadprog). A link segment is the straight line between two consecutive
points of the chain (every joint origin from joint 2, then the TCP); d is its distance to a box,
n the unit vector from the box to its nearest point, J_p that point's Jacobian (the toolbox's
jacob0 of the link with the point as its tool). d_s, the stopping distance, is the scene's
clearance (control.clearance_m), and NEO's own 0.05 m as a second run (``--stopping-m``).

amsipd: ``amsipd simulate`` of the same scene (its log.csv's joint angles). Before the schema
takes the pose task (issue 28) ``amsipd simulate`` refuses panda-box-pose; the bench then runs
amsipd on the position-only panda-box (``--amsipd-scene``) and says so in the report: its
orientation figures are then the TCP's turn from its start.

The amsipd measured is the one imported (``amsipd_code`` in the report): another checkout's
(a branch's snapshot) with ``PYTHONPATH=CHECKOUT:bench``; its simulator runs from this
repository's top, so the scenes are this repository's.

One code measures both runs (:func:`measure`): the TCP's position and orientation error against
the scene's path (Pinocchio), the arm's smallest distance to the box along the chain of segments
above (exact), E mean and S min along the path (``amsipd.core.index.evaluate`` on the same shapes,
the index of the pose task's self-motion: ``scene_margins.Index``), and the largest joint speed
(finite differences of the logged joint angles, rad/s, and its share of the joint's limit).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import posekit
import reportlib
from scene_margins import Index, project

ROOT = Path(__file__).resolve().parents[1]
SCENE = "panda-box-pose"
FALLBACK = "panda-box"  # amsipd's side before the pose task runs


# ---------------------------------------------------------------- NEO

class Neo:
    """NEO on the scene's arm, its URDF loaded by the Robotics Toolbox."""

    def __init__(self, s: posekit.PoseScene, stopping_m: float, influence_m: float,
                 gain: float = 1.0, lam: float = 0.01, ps: float = 0.05, pi: float = 0.9,
                 xi: float = 1.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import qpsolvers
            import roboticstoolbox as rtb
            import spatialmath as sm

        self.rtb, self.sm, self.qp = rtb, sm, qpsolvers
        robot_raw = s.raw["robot"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.r = rtb.Robot.URDF(str(posekit.ROBOTS / f"{robot_raw}.urdf"))
        self.s, self.n = s, self.r.n
        tool = s.raw.get("tool") or {}
        T = np.eye(4)
        T[:3, :3] = posekit.rpy_matrix(tool.get("rpy_deg", [0, 0, 0]))
        T[:3, 3] = tool.get("xyz_m", [0, 0, 0])
        self.tool = sm.SE3(T, check=False)
        # the chain's links: joint k's child link carries the segment from joint k's origin on
        self.links = [lk for lk in self.r.links if lk.isjoint]
        self.qdlim = np.array([lk.qdlim for lk in self.links], float)
        self.ds, self.di, self.xi = stopping_m, influence_m, xi
        self.gain, self.lam, self.ps, self.pi = gain, lam, ps, pi
        self.tip = self.r.ee_links[0]

    def chain(self, q) -> tuple[np.ndarray, list]:
        """The chain's points (joint 2's origin ... joint n's origin, the TCP), the toolbox's."""
        Ts = [self.r.fkine(q, end=lk).A for lk in self.links[1:]]
        tcp = self.r.fkine(q, end=self.tip, tool=self.tool).A
        return np.array([T[:3, 3] for T in Ts] + [tcp[:3, 3]]), Ts

    def collision_rows(self, q) -> tuple[np.ndarray, np.ndarray]:
        pts, Ts = self.chain(q)
        A, b = [], []
        for box in self.s.boxes:  # segment k on link self.links[k + 1]
            ds, ts = posekit.segment_box(pts[:-1], pts[1:], box[None])
            for k in np.flatnonzero(ds < self.di):
                d = float(ds[k])
                p = pts[k] + ts[k] * (pts[k + 1] - pts[k])
                nvec = (p - np.clip(p, box[0], box[1])) / max(d, 1e-9)
                local = np.linalg.inv(Ts[k]) @ np.r_[p, 1.0]
                Jp = self.r.jacob0(q, end=self.links[k + 1], tool=self.sm.SE3.Trans(local[:3]))[:3]
                row = np.zeros(self.n + 6)
                row[: Jp.shape[1]] = -nvec @ Jp
                A.append(row)
                b.append(self.xi * (d - self.ds) / (self.di - self.ds))
        return (np.array(A).reshape(-1, self.n + 6), np.array(b))

    def step(self, q, t_s: float) -> np.ndarray:
        """One cycle: the joint velocities (rad/s) at q and the path's time t_s."""
        sm, n = self.sm, self.n
        Te = self.r.fkine(q, end=self.tip, tool=self.tool)
        p_d, R_d = self.s.target(t_s)
        Tep = sm.SE3.Rt(R_d, p_d, check=False)
        v_servo, _ = self.rtb.p_servo(Te, Tep, self.gain)
        R_e = Te.R
        v_ff = np.r_[R_e.T @ np.r_[self.s.path.velocity(t_s), np.zeros(3 - self.s.path.vertices_m.shape[1])],
                     np.zeros(3)]
        eTep = Te.inv() * Tep
        e = max(float(np.sum(np.abs(np.r_[eTep.t, eTep.rpy() * np.pi / 180]))), 1e-6)
        Q = np.eye(n + 6)
        Q[:n, :n] *= self.lam
        Q[n:, n:] = np.eye(6) / e
        Je = self.r.jacobe(q, end=self.tip, tool=self.tool)
        Aeq = np.c_[Je, np.eye(6)]
        beq = v_servo + v_ff
        Ain = np.zeros((n + 6, n + 6))
        bin_ = np.zeros(n + 6)
        Ain[:n, :n], bin_[:n] = self.r.joint_velocity_damper(q, self.ps, self.pi, n)
        cA, cb = self.collision_rows(q)
        Ain, bin_ = np.r_[Ain, cA], np.r_[bin_, cb]
        J0 = self.r.jacob0(q, end=self.tip, tool=self.tool)
        # the manipulability Jacobian of the TCP (jacobm builds the Hessian from J0; toolbox
        # 1.5.0 refuses a Hessian passed in: its check wants (6, n, n), hessian0 gives (n, 6, n))
        c = np.r_[-self.r.jacobm(q, J=J0).reshape(n), np.zeros(6)]
        lb = -np.r_[self.qdlim, 10 * np.ones(6)]
        x = self.qp.solve_qp(Q, c, Ain, bin_, Aeq, beq, lb=lb, ub=-lb, solver="quadprog")
        if x is None:
            raise RuntimeError(f"NEO's QP has no solution at t = {t_s:.3f} s")
        return x[:n]

    def run(self, q0, duration_s: float, dt_s: float = 0.01) -> tuple[np.ndarray, np.ndarray, float]:
        steps = int(round(duration_s / dt_s))
        t = np.arange(steps + 1) * dt_s
        qs = np.empty((steps + 1, self.n))
        qs[0] = q = np.array(q0, float)
        t0 = time.perf_counter()
        for k in range(steps):
            q = q + self.step(q, t[k]) * dt_s
            qs[k + 1] = q
        return t, qs, (time.perf_counter() - t0) / steps


def amsipd_code() -> dict:
    """Which amsipd the bench ran (the checkout its ``amsipd`` package comes from, e.g. a branch's
    snapshot first on PYTHONPATH) and its commit (git, or a ``.commit`` file beside it)."""
    import amsipd

    root = Path(amsipd.__file__).resolve().parents[1]
    commit = reportlib.commit_of(root)
    if commit is None and (root / ".commit").exists():
        commit = (root / ".commit").read_text().strip()
    return {"root": "." if root == ROOT else str(root), "commit": commit}


def start_on_task(s: posekit.PoseScene, idx: Index, q_ref, seed: int, tries: int = 300,
                  margin_rad: float = 0.15) -> np.ndarray:
    """The shape on the task at the path's start nearest q_ref (amsipd's start shape) of those
    with S > 0, the chain at least the scene's clearance from the box and every joint
    ``margin_rad`` inside its limits: q_ref itself where it is one, else the nearest of random
    shapes projected onto the task."""
    def good(q):
        chain = s.kin.chain(q)
        return (idx.S(q, 0.0)[0] > 0 and np.all(np.minimum(q - s.kin.lower, s.kin.upper - q) >= margin_rad)
                and posekit.segment_box(chain[:-1], chain[1:], s.boxes)[0].min() >= s.clearance_m)

    q, err = project(s, q_ref, 0.0, iters=200)
    if err < 1e-9 and good(q):
        return q
    rng = np.random.default_rng(seed)
    best = None
    for q in rng.uniform(s.kin.lower, s.kin.upper, size=(tries, s.kin.n)):
        q, err = project(s, 0.5 * (q + q_ref), 0.0, iters=200)
        if err < 1e-9 and (best is None or np.linalg.norm(q - q_ref) < np.linalg.norm(best - q_ref)) \
                and good(q):
            best = q
    if best is None:
        raise RuntimeError(f"no shape on {s.name}'s task at the path's start with S > 0 and the "
                           "chain out of the clearance")
    return best


# ---------------------------------------------------------------- amsipd

def run_amsipd(scene: str, seed: int, out: Path, reuse: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """``amsipd simulate`` of the scene; its log.csv's t and joint angles, and its summary
    (``reuse``: the run already in ``out`` where its summary names the scene and the seed)."""
    done = out / "summary.json"
    if reuse and done.exists() and (json.loads(done.read_text()).get("scene"), json.loads(done.read_text()).get("seed")) == (scene, seed):
        return read_log(out)
    exe = Path(sys.executable).parent / "amsipd"
    cmd = [str(exe) if exe.exists() else "amsipd", "simulate", "--scene", scene, "--out", str(out),
           "--seed", str(seed)]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {res.returncode}: {res.stderr.strip()[-400:]}")
    return read_log(out)


def read_log(out: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    with open(out / "log.csv") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    qcols = [i for i, h in enumerate(head) if h[:1] == "q" and h[1:].isdigit()]  # q1 .. qn
    body = np.array([[r[head.index("t")]] + [r[i] for i in qcols] for r in rows[1:]], float)
    return body[:, 0], body[:, 1:], json.loads((out / "summary.json").read_text())


# ---------------------------------------------------------------- the one code that measures

def index_figures(idx: Index, t: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """E mean and S min of the shapes q (T, n) on the index idx."""
    S = idx.S(q, 0.0) if idx.s.core_has_task else np.array([idx.S(qk, tk)[0] for qk, tk in zip(q, t)])
    E = S - idx.index.evaluate(idx.arm, idx.scene, q).U
    return float(E.mean()), float(S.min())


def measure(s: posekit.PoseScene, indices: dict, t: np.ndarray, q: np.ndarray) -> dict:
    """The figures of a run (t (T,), q (T, n)) on the scene s it ran (the TCP, the path, the
    held orientation: without one, the orientation error is the TCP's turn from its start), and
    E mean and S min on each index of ``indices`` (name: Index), the same for every run."""
    P, R = zip(*(s.kin.pose(qk) for qk in q))
    P, R = np.array(P), np.array(R)
    p_d = np.array([s.target(tk)[0] for tk in t])
    pos = np.linalg.norm(P - p_d, axis=1)
    R_ref = s.R_d if s.R_d is not None else R[0]
    ang = posekit.angle_deg(R, R_ref)
    chain = np.array([posekit.segment_box(c[:-1], c[1:], s.boxes)[0].min()
                      for c in (s.kin.chain(qk) for qk in q)])
    qd = np.abs(np.diff(q, axis=0) / np.diff(t)[:, None])
    vmax = np.asarray(s.world.arm.vmax_rad_s)
    k, j = np.unravel_index(np.argmax(qd), qd.shape)
    out = {"samples": int(len(t)), "sample_s": float(np.median(np.diff(t))),
           "position_error_max_mm": 1e3 * float(pos.max()),
           "position_error_rms_mm": 1e3 * float(np.sqrt(np.mean(pos ** 2))),
           "orientation_error_max_deg": float(ang.max()),
           "orientation_reference": "the scene's held orientation" if s.R_d is not None
           else "the TCP's orientation at the start",
           "chain_clearance_min_m": float(chain.min()), "chain_clearance_t_s": float(t[np.argmin(chain)]),
           "joint_speed_max_rad_s": float(qd.max()), "joint_speed_max_joint": s.world.arm.joint_names[j],
           "joint_speed_max_of_limit": float(qd[k, j] / vmax[j])}
    for name, idx in indices.items():
        out[f"E_mean_{name}"], out[f"S_min_{name}"] = index_figures(idx, t, q)
    return out


COLUMNS = (("run", None, 0), ("pos max mm", "position_error_max_mm", 3), ("orient max deg", "orientation_error_max_deg", 3),
           ("chain clear m", "chain_clearance_min_m", 3), ("E mean (pose)", "E_mean_pose", 4),
           ("S min (pose)", "S_min_pose", 4), ("E mean (position)", "E_mean_position", 4),
           ("qdot max rad/s", "joint_speed_max_rad_s", 3))


def table_lines(rows: list[dict]) -> list[str]:
    out = [" | ".join(c[0] for c in COLUMNS)]
    for r in rows:
        m = r["measured"]
        out.append(" | ".join([r["run"]] + [f"{m[key]:.{d}f}" for _, key, d in COLUMNS[1:]]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=SCENE)
    ap.add_argument("--amsipd-scene", default=None,
                    help=f"amsipd's scene (default: --scene, or {FALLBACK} where amsipd refuses it)")
    ap.add_argument("--position-scene", default=FALLBACK,
                    help="the position-only scene of the same arm and work, whose index (E of the "
                         "hand point's self-motion) is the second index every run is measured on")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stopping-m", type=float, action="append", default=None,
                    help="NEO's stopping distance d_s (m), one run each (default: the scene's "
                         "clearance and NEO's own 0.05)")
    ap.add_argument("--influence-extra-m", type=float, default=0.25,
                    help="d_i - d_s (m): examples/neo.py's 0.3 - 0.05")
    ap.add_argument("--dt-s", type=float, default=0.01, help="NEO's cycle (s)")
    ap.add_argument("--duration-s", type=float, default=None, help="NEO's runs cut short (a check)")
    ap.add_argument("--reuse", action="store_true", help="amsipd's run already in --out, if of the scene and seed")
    ap.add_argument("--out", type=Path, default=None, help="amsipd's run folder (default: a temporary one)")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    run = reportlib.start()
    s = posekit.load(args.scene)
    idx = Index(s)
    s_pos = posekit.load(args.position_scene)
    indices = {"pose": idx, "position": Index(s_pos)}
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="peer-neo-")
    out = args.out or Path(tmp.name)
    notes, rows = [], []

    am_scene = args.amsipd_scene or args.scene
    try:
        t_a, q_a, summ = run_amsipd(am_scene, args.seed, out, args.reuse)
    except RuntimeError as exc:
        if args.amsipd_scene:
            raise
        why = str(exc).splitlines()[-1].replace(str(ROOT) + "/", "")[:200]
        notes.append(f"the amsipd row ran the position-only {args.position_scene} (the same arm, box "
                     f"and line; the flange its hand point, no tool, no orientation task): amsipd "
                     f"simulate refused {args.scene} ({why})")
        am_scene = args.position_scene
        t_a, q_a, summ = run_amsipd(am_scene, args.seed, out, args.reuse)
    s_a = s if am_scene == args.scene else s_pos if am_scene == args.position_scene else posekit.load(am_scene)
    rows.append({"run": f"amsipd ({am_scene}, seed {args.seed})", "scene": am_scene,
                 "measured": measure(s_a, indices, t_a, q_a),
                 "amsipd_summary": {k: summ.get(k) for k in ("tracking_error_max_m", "S_actual_min",
                                                             "min_body_clearance_m", "wall_time_s")}})

    q0 = start_on_task(s, idx, q_a[0], args.seed)
    for ds in args.stopping_m or [s.clearance_m, 0.05]:
        neo = Neo(s, ds, ds + args.influence_extra_m)
        t_n, q_n, per_step = neo.run(q0, args.duration_s or s.path.duration_s, args.dt_s)
        rows.append({"run": f"NEO (d_s {ds:.2f} m)", "scene": args.scene, "stopping_m": ds,
                     "influence_m": ds + args.influence_extra_m, "cycle_ms": 1e3 * per_step,
                     "measured": measure(s, indices, t_n, q_n)})
        print(f"NEO d_s {ds:.2f} m: {1e3 * per_step:.2f} ms a cycle", flush=True)

    report = {"scene": args.scene, "amsipd_scene": am_scene, "core_carries_task": s.core_has_task,
              "amsipd_code": amsipd_code(),
              "q_start_rad": [float(x) for x in q0], "neo": {"dt_s": args.dt_s, "gain": 1.0,
                                                            "lambda": 0.01, "ps_rad": 0.05, "pi_rad": 0.9,
                                                            "xi": 1.0, "solver": "quadprog"},
              "runs": rows, "notes": notes}
    report = run.finish(report)
    if notes:
        report["header"]["note"] = notes[0]
    print("\n".join(table_lines(rows)))
    for n_ in notes:
        print("note:", n_)
    reportlib.write(report, args.report)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
