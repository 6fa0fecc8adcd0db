"""The MuJoCo driver's physics: what a step costs, what the physics costs per control cycle, how
fast it could run, and how it keeps real time on its own thread.

    python bench/bench_mujoco.py [--steps 20000] [--seconds 20] [--daemon] [--report docs/bench/bench_mujoco.json]

For each MuJoCo configuration (config/planar4_mujoco.yaml, pa10_mujoco.yaml, panda_mujoco.yaml,
their driver options as configured):

- **free-running** (one thread, no pacing): ``--steps`` steps as the physics thread does them
  (the joints' servo, ``mj_step``, the contact and limit checks, the sample copied out), CPU
  time per step (p50 / p99 / mean), and one distance query (every link against every workpiece
  geom, ``mj_geomDistance``); from them the **physics cost per control cycle** (the steps of
  one control period at ``physics_rate_hz`` and the distance queries that fall into it), and
  the **free-running real-time factor** (simulated seconds per CPU second).
- **paced** (the driver itself, ``--seconds``): the driver configured and activated, a thread
  writing a smooth command at the control rate (100 Hz) as the daemon's control loop does, the
  physics thread on absolute deadlines (each joint away from its nearer limit and back, at
  most 0.08 rad); its ``summary()``: steps, the real-time factor,
  late steps and the worst lateness, the CPU time of a step; beside ``bench/probe.py`` (the
  machine's own stalls, SCHED_FIFO above the physics thread).
- **in the daemon** (``--daemon``, the acceptance runs): ``amsipd run`` of each config for its
  whole path (in this process, as bench_camera.py runs it), beside the probe: the exit code,
  MuJoCo's contacts and minimum distance against the scene's clearance margin, S of the actual
  arm, the hand's error, the overruns after READY and how many of the loops' stalls of 2 ms or
  more coincide with a stall of the machine (the probe's), the physics' figures.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import mujoco
import numpy as np
import yaml

import reportlib

from amsipd.core.world import load_world
from amsipd.preview.pipeline import start_configuration
from drivers.mujoco_sim import MujocoArm

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("planar4_mujoco.yaml", "pa10_mujoco.yaml", "panda_mujoco.yaml")
CONTROL_HZ = 100.0
AMPLITUDE_RAD_S = 0.05  # the paced run's command: a slow sine on every joint, inside the limits


def driver_of(config: str) -> tuple[MujocoArm, dict, np.ndarray]:
    daemon = yaml.safe_load((ROOT / "config" / config).read_text())
    world = load_world(daemon["scene"])
    d = MujocoArm(world.arm, daemon["driver"]["config"])
    q0 = start_configuration(world, 0)
    d.set_initial(q0)
    return d, daemon, q0


def free_running(config: str, steps: int) -> dict:
    """The physics thread's step, timed alone: the driver's own code, called in a loop."""
    d, daemon, _ = driver_of(config)
    m, data, b = d.model, d.data, d.built
    cost = np.zeros(steps)
    t_s = time.monotonic()
    for k in range(steps):
        c0 = time.thread_time()
        d._step(t_s)  # the step as the thread does it (no lock taken: nothing else runs)
        cost[k] = time.thread_time() - c0
    rounds = max(200, steps // 100)
    c0 = time.thread_time()
    for _ in range(rounds):
        d._distances()
    dist_cost = (time.thread_time() - c0) / rounds
    dt = m.opt.timestep
    per_cycle = (1.0 / CONTROL_HZ) / dt
    queries_per_cycle = d.distance_rate_hz / CONTROL_HZ
    mean = float(cost.mean())
    return {
        "config": config, "model": b.source, "nq": m.nq, "ngeom": m.ngeom,
        "arm_geoms": len(b.arm_geoms), "scene_geoms": len(b.scene_geoms),
        "physics_rate_hz": d.physics_rate_hz, "steps": steps,
        "step_us_p50": 1e6 * float(np.percentile(cost, 50)),
        "step_us_p99": 1e6 * float(np.percentile(cost, 99)), "step_us_mean": 1e6 * mean,
        "distance_query_us": 1e6 * dist_cost,
        "distance_pairs": len(b.arm_geoms) * len(b.scene_geoms),
        "physics_per_control_cycle_us": 1e6 * (per_cycle * mean + queries_per_cycle * dist_cost),
        "steps_per_control_cycle": per_cycle,
        "free_running_realtime_factor": dt / (mean + dist_cost * d.distance_rate_hz * dt),
        "contacts": d.contacts,
    }


def start_probe(seconds: float, priority: int) -> subprocess.Popen:
    """bench/probe.py beside the run (its JSON on its stdout at the end)."""
    return subprocess.Popen([sys.executable, str(ROOT / "bench" / "probe.py"), "--seconds",
                             f"{seconds:.1f}", "--priority", str(priority), "--threshold-ms", "1"],
                            stdout=subprocess.PIPE, text=True)


def paced(config: str, seconds: float, probe_priority: int) -> dict:
    """The driver on its physics thread, commanded at 100 Hz for ``seconds``, beside the probe."""
    d, daemon, q0 = driver_of(config)
    probe = start_probe(seconds + 2, probe_priority)
    d.configure()
    d.activate()
    stop = threading.Event()
    # each joint away from its nearer limit and back: q0 + dir A/w (1 - cos w t), at most 0.08 rad
    toward = np.sign((d.arm.lower_rad + d.arm.upper_rad) / 2 - q0)
    toward[toward == 0] = 1.0

    def control():
        t0 = time.monotonic()
        k = 0
        while not stop.is_set():
            k += 1
            t = t0 + k / CONTROL_HZ
            time.sleep(max(0.0, t - time.monotonic()))
            d.write(AMPLITUDE_RAD_S * toward * math.sin(2 * math.pi * 0.2 * (t - t0)))

    th = threading.Thread(target=control, name="control", daemon=True)
    t_wall = time.monotonic()
    th.start()
    time.sleep(seconds)
    stop.set()
    th.join(1.0)
    d.shutdown()
    wall = time.monotonic() - t_wall
    fig = d.summary()["mujoco"]
    probe_out = json.loads(probe.communicate(timeout=seconds + 30)[0])
    return {
        "config": config, "seconds": wall, "steps": fig["steps"],
        "expected_steps": wall * d.physics_rate_hz, "realtime_factor": fig["realtime_factor"],
        "late_steps": fig["late_steps"], "lateness_max_ms": fig["lateness_max_ms"],
        "dropped_s": fig["dropped_s"], "step_cost_us_mean": fig["step_cost_us_mean"],
        "step_cost_us_p99": fig["step_cost_us_p99"], "contacts": fig["contacts"],
        "min_distance_m": fig["min_distance_m"], "thread_priority": d.thread_priority,
        "faults": list(d.faults),
        "probe": {"p99_ms": probe_out["lateness_p99_ms"], "max_ms": probe_out["lateness_max_ms"],
                  "stalls_ge_2ms": sum(1 for e in probe_out.get("events", []) if e[1] >= 2.0)},
    }


DURATIONS_S = {"planar4_mujoco.yaml": 56.0, "pa10_mujoco.yaml": 24.0, "panda_mujoco.yaml": 24.0}


def daemon_run(config: str, out: Path) -> dict:
    """The whole path of ``config`` in the daemon, beside the probe (as bench_camera.py)."""
    from bench_loop import free_port, score

    from amsipd.offline.runlog import write_run_report
    from amsipd.runtime.service import Service
    from amsipd.runtime.telemetry import NullTelemetry
    from amsipd.schema.daemon import load_daemon_config

    path = ROOT / "config" / config
    duration = DURATIONS_S.get(config, 30.0)
    sets = [f"telemetry.listen=[tcp/127.0.0.1:{free_port()}]", "loop.stats_interval_s=60"]
    cfg = load_daemon_config(path, sets)
    d = Service(cfg, path, sets, duration_s=duration, keep_records=True,
                telemetry_factory=lambda c, e: NullTelemetry(), keep_samples_s=duration + 5)
    probe = start_probe(duration + 40, cfg.realtime.sched_fifo_priority + 1
                        if cfg.realtime.sched_fifo_priority > 0 else 0)
    code = d.run()
    probe_out = json.loads(probe.communicate()[0])
    rec = d.records
    summary = write_run_report(d.world, rec.arrays(), d.frame_stats.summary(), d.control_stats.summary(),
                               cfg, out, rec.views, rec.maps, driver_summary=d.driver_summary())
    p_ev = np.array(probe_out.get("events", [])).reshape(-1, 2)
    run = {"stall_events": {"probe": p_ev.tolist()}}
    for name, st in (("frame", d.frame_stats), ("control", d.control_stats)):
        dl, lt = st.events()
        run["stall_events"][name] = np.c_[dl / 1e9, lt * 1e3].tolist() if len(dl) else []
        run[name] = {"overruns": summary[name]["overruns"],
                     "lateness_p99_ms": 1e3 * summary[name].get("lateness_p99_s", 0.0),
                     "lateness_max_ms": 1e3 * summary[name].get("lateness_max_s", 0.0)}
    score(run)  # bench_loop's: the stalls >= 2 ms, those with a machine stall, the own max
    loops = {name: run[name] for name in ("frame", "control")}
    scene = d.world.config.scene
    fig = summary.get("mujoco", {})
    return {"config": config, "exit_code": int(code), "path_time_s": summary["wall_time_s"],
            "path_duration_s": d.world.scene.path.duration_s,
            "contacts": fig.get("contacts"), "min_distance_m": fig.get("min_distance_m"),
            "min_distance_at": fig.get("min_distance_at"),
            "clearance_margin_m": (cfg.control or scene.control).clearance_margin_m,
            "S_actual_min": summary["S_actual_min"], "collisions": summary["collisions"],
            "tracking_error_max_mm": 1e3 * summary["tracking_error_max_m"],
            "path_error_max_mm": 1e3 * summary["path_error_max_m"], "loops": loops,
            "realtime_factor": fig.get("realtime_factor"), "late_steps": fig.get("late_steps"),
            "physics_lateness_max_ms": fig.get("lateness_max_ms"),
            "step_cost_us_mean": fig.get("step_cost_us_mean"),
            "probe": {"p99_ms": probe_out["lateness_p99_ms"], "max_ms": probe_out["lateness_max_ms"],
                      "stalls_ge_2ms": int((p_ev[:, 1] >= 2).sum()) if p_ev.size else 0}}


def daemon_table(runs: list[dict]) -> str:
    lines = ["| config | exit | path | contacts | MuJoCo min distance (margin) | S min | hand error max | "
             "overruns control / frame | stalls >= 2 ms with a machine stall | own max | probe max |",
             "|" + "---|" * 11]
    for r in runs:
        c, f = r["loops"]["control"], r["loops"]["frame"]
        lines.append(
            f"| {r['config']} | {r['exit_code']} | {r['path_time_s']:.1f} s of {r['path_duration_s']:.0f} | "
            f"{r['contacts']} | {1e3 * r['min_distance_m']:.1f} mm ({1e3 * r['clearance_margin_m']:.0f} mm) | "
            f"{r['S_actual_min']:.3f} | {r['tracking_error_max_mm']:.2f} mm | {c['overruns']} / "
            f"{f['overruns']} | {c['stalls_with_machine_stall']}/{c['stalls_over_2ms']}, "
            f"{f['stalls_with_machine_stall']}/{f['stalls_over_2ms']} | {c['own_stall_max_ms']:.1f} / "
            f"{f['own_stall_max_ms']:.1f} ms | {r['probe']['max_ms']:.1f} ms |")
    return "\n".join(lines)


def table(free: list[dict], runs: list[dict]) -> str:
    lines = ["| config | step CPU p50 / p99 us | distance query us (pairs) | physics per 10 ms "
             "control cycle | free-running RTF |", "|---|---|---|---|---|"]
    for f in free:
        lines.append(f"| {f['config']} | {f['step_us_p50']:.1f} / {f['step_us_p99']:.1f} | "
                     f"{f['distance_query_us']:.1f} ({f['distance_pairs']}) | "
                     f"{f['physics_per_control_cycle_us']:.0f} us ({f['steps_per_control_cycle']:.0f} "
                     f"steps) | {f['free_running_realtime_factor']:.0f} x |")
    lines += ["", "| config | paced s | steps (expected) | RTF | late steps | lateness max ms | "
              "step CPU mean us | probe p99 / max ms |", "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['config']} | {r['seconds']:.1f} | {r['steps']} ({r['expected_steps']:.0f}) | "
                     f"{r['realtime_factor']:.4f} | {r['late_steps']} | {r['lateness_max_ms']:.2f} | "
                     f"{r['step_cost_us_mean']:.1f} | {r['probe']['p99_ms']:.2f} / "
                     f"{r['probe']['max_ms']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    run = reportlib.start()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="free-running steps per config")
    ap.add_argument("--seconds", type=float, default=20.0, help="the paced run per config (s)")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--daemon", action="store_true", help="also the whole path of each config in "
                    "the daemon beside the probe (the acceptance runs; about 3 min)")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench" / "mujoco",
                    help="the daemon runs' report folders (--daemon)")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    configs = [c for c in args.configs.split(",") if c]
    free = [free_running(c, args.steps) for c in configs]
    runs = []
    for c in configs:
        prio = (yaml.safe_load((ROOT / "config" / c).read_text())["driver"]["config"]
                .get("thread_priority") or 0)
        runs.append(paced(c, args.seconds, prio + 11 if prio else 0))
    daemon = [daemon_run(c, args.out / Path(c).stem) for c in configs] if args.daemon else []
    report = {"free_running": free, "paced": runs, "daemon": daemon, "control_rate_hz": CONTROL_HZ,
              "mujoco_version": mujoco.__version__}
    report = run.finish(report, probe=reportlib.worst_probe([r["probe"] for r in runs + daemon]))
    print(table(free, runs))
    if daemon:
        print()
        print(daemon_table(daemon))
    print(reportlib.dumps(report))
    reportlib.write(report, args.report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
