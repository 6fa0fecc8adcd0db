"""The ``amsipd`` command line. A user error prints one clear line per problem and exits 2; no
traceback. Every command takes ``--json`` for machine-readable output. Exit codes are
:class:`amsipd.runtime.exits.Exit`, with their meanings there."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

from hal import HalError
from hal.text import log_to_stderr, one_line

from .errors import AmsipError, ConfigError
from .runtime.exits import Exit


# --------------------------------------------------------------------------- argument types
# Each raises ArgumentTypeError with what is wrong and what is allowed; the parser prints it as
# one line and exits 2.

MAX_GRID = {"planar": 1001, "dh": 200_000, "urdf": 200_000}  # a larger exploration runs out of memory here


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"{text!r} has a value that is not finite (allowed: "
                                         "finite numbers)")
    return values


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite (allowed: a finite number)")
    return v


def _positive_seconds(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not > 0 (allowed: seconds > 0)")
    return v


def _count(low: int, high: int | None = None):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < low or (high is not None and v > high):
            rng = f">= {low}" if high is None else f"{low}..{high}"
            raise argparse.ArgumentTypeError(f"{v} is out of range (allowed: {rng})")
        return v
    return parse


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``amsipd COMMAND: what is wrong``, exit 2."""

    def error(self, message: str):
        self.exit(Exit.CONFIG, f"{self.prog}: {message}\n")


def _writable_dir(path: str) -> Path:
    """Create ``path`` and check that a file can be written there, before any work starts."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".amsipd-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError([f"--out {path}: <argument>: cannot write there: {e.strerror} (allowed: "
                           "a directory you can write)"]) from None
    return out


def _print_table(headers: list[str], rows: list[list], out=None) -> None:
    cells = [[h for h in headers]] + [[f"{c:.6g}" if isinstance(c, float) else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    for k, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)), file=out)
        if k == 0:
            print("  ".join("-" * w for w in widths), file=out)


# --------------------------------------------------------------------------- commands


def cmd_check_config(args) -> int:
    from .core.checks import path_problems
    from .core.world import load_world
    from .schema.check import check_file, is_daemon_file, scene_of

    from .runtime.daemon import driver_problems
    from .schema.daemon import load_daemon_config

    problems = []
    for f in args.files:
        found = check_file(f)
        if not found and (scene := scene_of(f)) is not None:
            found = path_problems(load_world(scene), f)  # what needs the numeric core
        if not found and is_daemon_file(f):
            found = driver_problems(load_daemon_config(Path(f)), Path(f))  # the drivers' own checks
        problems += found
    if args.json:
        print(json.dumps({"ok": not problems, "problems": problems}))
    else:
        for p in problems:
            print(one_line(p), file=sys.stderr)
        if not problems:
            print(f"{len(args.files)} file(s) valid")
    return Exit.CONFIG if problems else Exit.OK


def cmd_index(args) -> int:
    from .core.index import evaluate
    from .core.world import load_world

    world = load_world(args.scene)
    for q in args.q:
        if len(q) != world.arm.n:
            raise ConfigError([f"--q {','.join(map(str, q))}: {len(q)} values for the {world.arm.n} "
                               f"joints of {world.arm.name} (allowed: {world.arm.n} angles in rad)"])
    res = evaluate(world.arm, world.scene, np.array(args.q))
    rows = [res.row(i) for i in range(len(args.q))]
    if args.json:
        print(json.dumps(rows[0] if len(rows) == 1 else rows))
    else:
        _print_table(["q (rad)", "E", "U", "S", "V"],
                     [[",".join(f"{x:g}" for x in q), r["E"], r["U"], r["S"],
                       ",".join(f"{v:.6g}" for v in r["V"])] for q, r in zip(args.q, rows)])
    return Exit.OK


def cmd_scan(args) -> int:
    from .core.scan import REFERENCE_GRID, scan
    from .core.world import load_world

    world = load_world(args.scene)
    path = world.scene.path
    grid = args.grid or REFERENCE_GRID[world.arm.kind]
    if grid > MAX_GRID[world.arm.kind]:
        raise ConfigError([f"--grid {grid}: <argument>: too large for {world.arm.kind} arms "
                           f"(allowed: 2..{MAX_GRID[world.arm.kind]})"])
    if args.vertices:
        points = [(chr(ord("A") + i) if i < 26 else str(i), float(s)) for i, s in enumerate(path.cum_s_m)]
    elif args.s is not None:
        points = [("s", args.s)]
    else:
        points = [("t", args.t * path.speed_m_s)]
    results = []
    for label, s in points:
        if not 0.0 <= s <= path.length_m + 1e-9:
            raise ConfigError([f"--s/--t: arclength {s:g} m is off the path of {world.scene.name} "
                               f"(allowed: 0..{path.length_m:g} m, 0..{path.duration_s:g} s)"])
        t0 = time.perf_counter()
        r = scan(world, path.at_arclength(s), grid=grid, seed=args.seed)
        results.append((label, s, r, time.perf_counter() - t0))
    if args.json:
        out = [dict(r.as_dict(), s=s, wall_time_s=dt) for _, s, r, dt in results]
        print(json.dumps(out if args.vertices else out[0]))
    else:
        print(f"global exploration of {world.scene.name} ({world.arm.name}, "
              f"{'grid ' + str(grid) + ' x ' + str(grid) + ' x 2 branches' if world.arm.kind == 'planar' else str(grid) + ' random starts'})")
        _print_table(["point", "s (m)", "target (m)", "S_max", "E", "U", "q (rad)", "time (s)"],
                     [[lab, s, ",".join(f"{x:.3f}" for x in r.target), r.S_max, r.E, r.U,
                       ",".join(f"{x:.3f}" for x in r.q), dt] for lab, s, r, dt in results])
    return Exit.OK


def cmd_simulate(args) -> int:
    from .core.world import load_world
    from .offline.simulate import simulate_to

    world = load_world(args.scene)
    _writable_dir(args.out)
    summary = simulate_to(world, args.out, optimizer=args.optimizer, scan_every=args.scan_every,
                          seed=args.seed, safety=not args.no_safety,
                          progress=not args.json and sys.stderr.isatty() or args.progress)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_table(["summary", "value"], [[k, v if v is not None else "-"] for k, v in summary.items()])
        print(f"wrote {args.out}/log.csv, summary.json and fig_*.png")
    return Exit.OK


def _floor(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r} is not SCENE=VALUE (e.g. paper-pa10=0.02)")
    return name, _finite(value)


def cmd_tune(args) -> int:
    """An Optuna study over the GA's parameters (docs/tune.md)."""
    import shlex

    from .offline.tune.study import TuneOptions, tune

    opts = TuneOptions(
        scenes=args.scene, storage=Path(args.storage), out=Path(args.out), trials=args.trials,
        seeds=args.seeds, frames=args.frames, workers=args.workers, cluster=args.cluster,
        cluster_timeout_s=args.cluster_timeout,
        scan_every=args.scan_every, floors=dict(args.s_floor or []), budget=args.max_population,
        study_name=args.study_name, cache=None if args.cache is None else Path(args.cache),
        sampler_seed=args.sampler_seed, progress=not args.json and sys.stderr.isatty() or args.progress,
        command=shlex.join(["amsipd", *sys.argv[1:]]) if sys.argv[1:2] == ["tune"] else "")
    summary = tune(opts)
    if args.json:
        print(json.dumps(summary))
        return Exit.OK
    best = summary["best"]
    print(f"study {summary['study']} in {summary['storage']}: {summary['trials_complete']} trials "
          f"complete ({summary['trials_failed']} failed), {summary['study_time_s']:.0f} s of trials, "
          f"on {summary['engine']}")
    if best is not None:
        print(f"best: trial {best['trial']}, quality {best['quality']:.4f}, population "
              f"{best['population']}, feasible: {'yes' if best['feasible'] else 'no'}")
        _print_table(["scene", "GA/max p05", "GA/max mean", "frames", "S min", "seed"],
                     [[n, s["p05"], s["mean"], s["ratio_frames"], s["S_min"], s["S_min_seed"]]
                      for n, s in best["scenes"].items()])
    print(f"wrote {args.out}/trials.csv, best.yaml, summary.json and "
          f"{', '.join(summary['figures'])}")
    return Exit.OK


def setup_logging(level: str = "INFO") -> None:
    """Log to stderr, one line per event (journald adds its own timestamps), every record's
    control characters escaped (:class:`hal.text.OneLineFormatter`): nothing a record carries,
    a client's text included, can start a line that looks like one of ours."""
    log_to_stderr(level)


def cmd_run(args) -> int:
    """The service; exit codes as :class:`amsipd.runtime.exits.Exit`. With ``--out DIR`` the
    frame records stream to DIR/log.csv as the run goes (:class:`amsipd.offline.report.RunLog`
    fed by the records' own thread: the runtime imports no offline code) and the rest of the
    report is written after the service returned. An output that stops (a full disk: run.mcap,
    log.csv, the report at the end) is one line when it stops; the run goes on to its end or its
    stop, and then exits 1 (:attr:`Exit.OUTPUT`) unless a fault gave its own code."""
    from .schema.daemon import load_daemon_config

    setup_logging()
    log = logging.getLogger("amsipd")
    try:
        if args.out is not None:
            _writable_dir(args.out)
        cfg = load_daemon_config(args.config, args.set or [])
        # after the file is read: a bad file is its line in a fraction of a second, not after the
        # daemon's imports (numba, the kernels: 1.3 s)
        from .runtime.daemon import Service
        from .runtime.telemetry import open_telemetry

        service = Service(cfg, Path(args.config), args.set or [], args.duration,
                          telemetry_factory=open_telemetry,
                          progress=args.progress or sys.stderr.isatty(),
                          mcap_path=None if args.out is None else str(Path(args.out) / "run.mcap"))
        run_log = None if args.out is None else _stream_records(service, Path(args.out))
    except ConfigError as e:
        for line in e.problems:
            log.error("%s", line)
        return Exit.CONFIG
    except AmsipError as e:
        log.error("%s", e)
        return Exit.CONFIG
    try:
        code = service.run()
    finally:
        if service.records is not None:
            service.records.close()
    stopped = [] if service.viewing is None else list(service.viewing.output_failures)
    rec = service.records
    if run_log is not None:
        stopped += rec.failures + ([] if rec.error is None else [rec.error])
    if run_log is not None and rec.frames:
        from .offline.report import write_run_report

        try:
            write_run_report(service.world, rec.arrays(), service.frame_stats.summary(),
                             service.control_stats.summary(), service.cfg, Path(args.out),
                             rec.views, rec.maps, run_log=run_log,
                             driver_summary=service.driver_summary())
        except OSError as e:  # summary.json or a figure: the report is incomplete
            log.error("output stopped: %s: %s: the report at the end is incomplete",
                      e.filename or Path(args.out) / "fig_*.png", e.strerror or e)
            stopped.append("report")
    code = Exit.OUTPUT if stopped and code == Exit.OK else code
    if service.left_behind:  # a thread inside a device call (a camera read that does not
        # return): Python's finalization would free the device under it (a segfault); leave now
        log.info("leaving with %s still running: exit %d", ", ".join(service.left_behind), int(code))
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(code))
    return int(code)


def _stream_records(service, out: Path):
    """The run's frame records, streamed to ``out``/log.csv (a RunLog, its kernels loaded now,
    before the loops run); a file that cannot be created is one line and exit 2, before the arm
    moves."""
    from .offline.report import RunLog
    from .runtime.records import FrameRecords

    try:
        run_log = RunLog(service.world, out / "log.csv")
    except OSError as e:
        raise ConfigError([f"--out {out}: <argument>: cannot write log.csv there: {e.strerror} "
                           "(allowed: a directory you can write)"]) from None
    run_log.warm(service.q_start)
    service.records = FrameRecords(run_log, realtime=service.cfg.realtime)
    return run_log


def cmd_warm_up(args) -> int:
    """Build numba's cache for a daemon configuration (a set-up step)."""
    from .runtime.daemon import warm_kernels
    from .schema.daemon import load_daemon_config

    from .core import jit

    took = warm_kernels(load_daemon_config(args.config, args.set or []))
    print(f"kernels for {args.config} loaded in {took:.1f} s "
          f"(cache: {jit.CACHE_DIR or 'next to the sources'})")
    return Exit.OK


def cmd_watch(args) -> int:
    from .clients.watch import watch

    setup_logging("WARNING")
    watch(connect=args.connect, robot=args.robot, duration_s=args.duration, zid=args.zid)
    return Exit.OK


def cmd_record(args) -> int:
    from .clients.record import record

    setup_logging("WARNING")
    outs = [Path(o) for o in args.out]
    failures: list[str] = []
    n = record(connect=args.connect, robot=args.robot, out=outs, duration_s=args.duration,
               zid=args.zid, compression=args.compression, failures=failures)
    print(f"recorded {n} samples to {', '.join(map(str, outs))}")
    return Exit.OUTPUT if failures else Exit.OK  # a file that stopped said so in its one line


def cmd_show_config(args) -> int:
    from .clients.session import check_robot, open_client, query_config

    setup_logging("WARNING")
    check_robot(args.robot)
    session = open_client(args.connect)
    try:
        zid, conf = query_config(session, args.robot, args.zid)
    finally:
        session.close()
    print(json.dumps({"zid": zid, "config": conf}, indent=None if args.json else 2))
    return Exit.OK


def cmd_plot(args) -> int:
    from .clients.plot import plot

    for f in plot(Path(args.recording), Path(args.out)):
        print(f"wrote {f}")
    return Exit.OK


def cmd_surface(args) -> int:
    from .perception.commands import surface

    return Exit(surface(args))


def cmd_calibrate(args) -> int:
    from .perception.commands import calibrate

    return Exit(calibrate(args))

def cmd_kinematics(args) -> int:
    """The hand, its position Jacobian and every named point of a robot at given shapes: a
    model checked against the robot's own software (docs/robots.md, "The kinematics tool");
    and the TCP (the tip, or the tip with ``--tool``): its position, rotation and 6 x n
    Jacobian (linear rows, then angular, base frame; issue 28)."""
    from .core.kinematics import frames, jacobian
    from .core.task import jacobian6, tcp_pose
    from .core.world import build_arm
    from .schema.loading import load_robot, resolve

    robot = load_robot(resolve(args.robot, "robot"))
    arm = build_arm(robot)
    for q in args.q:
        if len(q) != arm.n:
            raise ConfigError([f"--q {','.join(map(str, q))}: {len(q)} values for the {arm.n} "
                               f"joints of {arm.name} (allowed: {arm.n} angles in rad, in the "
                               f"order {', '.join(arm.joint_names)})"])
    tool = None
    if args.tool is not None:
        if len(args.tool) != 6:
            raise ConfigError([f"--tool {','.join(map(str, args.tool))}: {len(args.tool)} values "
                               f"(allowed: 6, X,Y,Z in m and ROLL,PITCH,YAW in deg)"])
        tool = (args.tool[:3], args.tool[3:])
    try:
        tcp_arm = build_arm(robot, tool)
    except ValueError as exc:
        raise ConfigError([f"--tool: {exc}"]) from None
    q = np.array(args.q, float)
    o, J = frames(arm, q), jacobian(arm, q, arm.n)
    p, R = tcp_pose(tcp_arm, q)
    J6 = jacobian6(tcp_arm, q)
    rows = [{"q": q[i].tolist(), "hand": o[i, -1].tolist(), "jacobian": J[i].tolist(),
             "frames": {name: o[i, k].tolist() for name, k in arm.named_frames},
             "tcp": p[i, : arm.m].tolist(), "rotation": R[i].tolist(), "jacobian6": J6[i].tolist()}
            for i in range(len(q))]
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"q = {', '.join(f'{x:g}' for x in r['q'])} (rad; {', '.join(arm.joint_names)})")
            print(f"  hand {_vec(r['hand'])} m")
            for k, row in enumerate(r["jacobian"]):
                print(f"  J[{'xyz'[k]}] {_vec(row)} m/rad")
            for name, pt in r["frames"].items():
                print(f"  {name:24} {_vec(pt)} m")
            print(f"  tcp  {_vec(r['tcp'])} m" + ("" if tool is None else " (with --tool)"))
            for k, row in enumerate(r["rotation"]):
                print(f"  R[{k}] {_vec(row)}")
            for k, row in enumerate(r["jacobian6"]):
                unit = "m/rad" if k < 3 else "rad/rad"
                print(f"  J6[{('vx', 'vy', 'vz', 'wx', 'wy', 'wz')[k]}] {_vec(row)} {unit}")
    return Exit.OK


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:+.6f}" for x in v) + ")"


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="amsipd", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    c = sub.add_parser("check-config", help="validate robot and scene YAML files")
    c.add_argument("files", nargs="+", metavar="FILE")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_check_config)

    c = sub.add_parser("index", help="E, U, S (eqs. 13-19) at given configurations")
    c.add_argument("--scene", required=True, help="scene name (config/scenes/NAME.yaml) or path")
    c.add_argument("--q", type=_floats, action="append", required=True, metavar="Q1,...,Qn",
                   help="joint angles in rad; repeat for several configurations")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_index)

    c = sub.add_parser("kinematics", help="hand position, its Jacobian and the named points at given "
                       "joint angles; the TCP's position, rotation and 6 x n Jacobian")
    c.add_argument("--robot", required=True, help="robot name (config/robots/NAME.yaml) or path")
    c.add_argument("--q", type=_floats, action="append", required=True, metavar="Q1,...,Qn",
                   help="joint angles in rad; repeat for several configurations")
    c.add_argument("--tool", type=_floats, metavar="X,Y,Z,ROLL,PITCH,YAW",
                   help="the TCP in the tip's frame: position in m, fixed-axis roll, pitch, yaw "
                        "in deg (URDF's rpy); default the tip itself")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_kinematics)

    c = sub.add_parser("scan", help="global exploration (the paper's maximum value) on the path")
    c.add_argument("--scene", required=True, help="scene name (config/scenes/NAME.yaml) or path")
    where = c.add_mutually_exclusive_group(required=True)
    where.add_argument("--s", type=_finite, metavar="ARCLENGTH_M", help="arclength along the path (m)")
    where.add_argument("--t", type=_finite, metavar="TIME_S", help="time along the path (s)")
    where.add_argument("--vertices", action="store_true", help="every vertex of the path (A, B, ...)")
    c.add_argument("--grid", type=_count(2), default=None,
                   help="planar: N x N grid over (q1, q2) (default 361); chains: N random starts (default 20000)")
    c.add_argument("--seed", type=_count(0, 2**32 - 1), default=0, help="seed of the random starts (chains)")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_scan)

    c = sub.add_parser("simulate", help="run a whole scene offline in simulated time (33 Hz)")
    c.add_argument("--scene", required=True, help="scene name (config/scenes/NAME.yaml) or path")
    c.add_argument("--out", required=True, help="output folder: log.csv, summary.json, figures")
    c.add_argument("--optimizer", choices=["ga", "scan"], default="ga",
                   help="ga: the 1-step GA (default); scan: global exploration every frame")
    c.add_argument("--scan-every", type=_count(0), default=0, metavar="K",
                   help="global exploration every K-th frame as the reference S_max (0: never)")
    c.add_argument("--seed", type=_count(0, 2**32 - 1), default=0)
    c.add_argument("--no-safety", action="store_true",
                   help="the paper's law as written: no safety layer, pull towards the GA's best")
    c.add_argument("--progress", action="store_true", help="progress bar even when not a terminal")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_simulate)

    c = sub.add_parser("tune", help="search the GA's parameters over scenes and seeds (an Optuna study)")
    c.add_argument("--scene", required=True, action="append", metavar="NAME",
                   help="scene name or path (repeatable: every trial runs every scene)")
    c.add_argument("--seeds", type=_count(1, 1000), default=5, metavar="N",
                   help="seeds 1..N of every scene per trial (default 5)")
    c.add_argument("--trials", type=_count(0), required=True, metavar="T",
                   help="complete trials the study should hold (a resumed study runs the rest)")
    c.add_argument("--storage", required=True, metavar="FILE",
                   help="the study's Optuna journal file (created, or resumed)")
    c.add_argument("--out", required=True, metavar="DIR",
                   help="trials.csv, best.yaml, summary.json and the figures")
    c.add_argument("--frames", type=_count(1), default=None, metavar="F",
                   help="only the first F frames of each path (default: the whole path)")
    c.add_argument("--scan-every", type=_count(1), default=33, metavar="K",
                   help="GA / max at every K-th frame (default 33, as simulate --scan-every 33)")
    c.add_argument("--workers", type=_count(1, 256), default=1, metavar="K",
                   help="processes on this machine (default 1: this process)")
    c.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the trials on the Dask scheduler at ADDRESS (tcp://HOST:PORT)")
    c.add_argument("--cluster-timeout", type=_positive_seconds, default=10.0, metavar="S",
                   help="how long to wait for the scheduler to answer (default 10 s)")
    c.add_argument("--s-floor", type=_floor, action="append", metavar="SCENE=VALUE",
                   help="S of the actual arm must stay >= VALUE on every seed of SCENE "
                        "(default 0; repeatable)")
    c.add_argument("--max-population", type=_count(2), default=None, metavar="N",
                   help="the budget: no trial above N individuals per generation (default: "
                        "the scene's population today)")
    c.add_argument("--study-name", default="amsipd-tune", metavar="NAME")
    c.add_argument("--cache", default=None, metavar="DIR",
                   help="the references' cache (default ~/.cache/amsipd/references)")
    c.add_argument("--sampler-seed", type=_count(0, 2**31 - 1), default=0, metavar="N")
    c.add_argument("--progress", action="store_true", help="progress bar even when not a terminal")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_tune)

    c = sub.add_parser("run", help="the service: control the arm in real time (systemd Type=notify)")
    c.add_argument("--config", required=True, help="daemon YAML (e.g. config/planar4_sim.yaml)")
    c.add_argument("--set", action="append", metavar="DOTTED.KEY=VALUE",
                   help="override a field, e.g. --set loop.control_rate_hz=500 (repeatable)")
    c.add_argument("--duration", type=_positive_seconds, default=None, metavar="S",
                   help="stop S seconds after READY (default: run until SIGTERM/SIGINT)")
    c.add_argument("--out", default=None, metavar="DIR",
                   help="write the run's MCAP (run.mcap) and log.csv here as it goes and, at "
                        "the end, its summary.json and figures")
    c.add_argument("--progress", action="store_true", help="live progress line even when not a terminal")
    c.set_defaults(func=cmd_run)

    c = sub.add_parser("warm-up", help="build numba's cache for a daemon configuration (set-up)")
    c.add_argument("--config", required=True, help="daemon YAML (e.g. config/planar4_sim.yaml)")
    c.add_argument("--set", action="append", metavar="DOTTED.KEY=VALUE")
    c.set_defaults(func=cmd_warm_up)

    for name, helptext in (("watch", "live terminal view of a running daemon's telemetry"),
                           ("record", "record a daemon's telemetry to JSON lines or MCAP")):
        c = sub.add_parser(name, help=helptext)
        c.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
        c.add_argument("--robot", default="*", metavar="ID", help="robot_id (default: all)")
        c.add_argument("--duration", type=_positive_seconds, default=None, metavar="S")
        c.add_argument("--zid", default=None, metavar="ZENOH_ID",
                       help="follow the daemon with this Zenoh id (default: the one whose config "
                            "queryable answers for the robot; when several do: exit 2, name them)")
        if name == "record":
            c.add_argument("--out", required=True, action="append", metavar="FILE.jsonl|FILE.mcap",
                           help="JSON lines, or MCAP for a name ending in .mcap (repeatable: "
                                "every file gets the same samples)")
            c.add_argument("--compression", choices=("lz4", "none"), default="lz4",
                           help="MCAP chunk compression (zstd stalled writes: not offered)")
        c.set_defaults(func=cmd_watch if name == "watch" else cmd_record)

    c = sub.add_parser("show-config", help="the effective configuration of a running daemon")
    c.add_argument("--robot", required=True, metavar="ID")
    c.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    c.add_argument("--zid", default=None, metavar="ZENOH_ID",
                   help="the daemon to ask, when several answer for the robot")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_show_config)

    c = sub.add_parser("surface", help="the object's surface in a camera image, in metres (sub-pixel)")
    c.add_argument("image", metavar="IMAGE")
    c.add_argument("--calib", required=True, metavar="FILE", help="calibration YAML (amsipd calibrate)")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_surface)

    c = sub.add_parser("calibrate", help="camera calibration from a picture of a chessboard on the work plane")
    c.add_argument("image", metavar="IMAGE")
    c.add_argument("--pattern", required=True, metavar="chessboard:COLSxROWS:SQUARE_M",
                   help="inner corners and square side (m), e.g. chessboard:9x6:0.025")
    c.add_argument("--out", required=True, metavar="FILE", help="calibration YAML to write")
    c.add_argument("--origin", choices=["image_centre", "board"], default="image_centre",
                   help="camera-plane origin: under the image centre (default) or at the board's corner")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_calibrate)

    c = sub.add_parser("plot", help="figures (Fig. 11/15 style) from a recording")
    c.add_argument("recording", metavar="FILE.jsonl|FILE.mcap")
    c.add_argument("--out", required=True, metavar="DIR")
    c.set_defaults(func=cmd_plot)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """Let ``--q -0.5,1`` through: argparse would read ``-0.5,1`` as an option."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a in ("--q", "--s", "--t"):
            nxt = next(it, None)
            out.append(a if nxt is None else f"{a}={nxt}")
        else:
            out.append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return args.func(args)
    except ConfigError as e:  # a problem line may quote a value or a name from outside
        for line in e.problems:
            print(one_line(line), file=sys.stderr)
        return Exit.CONFIG
    except (AmsipError, HalError) as e:
        print(one_line(f"amsipd: {e}"), file=sys.stderr)
        return Exit.OUTPUT
    except OSError as e:  # an output that cannot be written (disk full, a file vanished)
        print(one_line(f"amsipd: {getattr(e, 'filename', None) or 'output'}: {e.strerror or e}"),
              file=sys.stderr)
        return Exit.OUTPUT
    except KeyboardInterrupt:
        return Exit.INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
