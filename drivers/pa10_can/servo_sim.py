"""The PA10 servo controller simulated on a python-can bus (the other end of ``pa10.dbc``):
``pa10-servo-sim --config FILE`` (:func:`main`) runs :class:`~drivers.pa10_can.servos.ServoSim`
on the bus of a daemon YAML, at SCHED_FIFO, with its faults on request as options, and prints
one JSON line of counters and state when it exits.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from . import protocol as p
from .servos import ServoSim

# the console script's robot file when --robot is not given: where the daemon's robot names
# resolve (./config/robots of the current directory); the limits come from a robot file only
DEFAULT_ROBOT = Path("config") / "robots" / "pa10.yaml"
REPORT_S = 1.0  # pa10-servo-sim prints at most one line per REPORT_S about a second controller
# pa10-servo-sim's SCHED_FIFO priority: above the daemon's control thread
# (realtime.sched_fifo_priority, 50 in the shipped configs) and the hub (hub.PRIORITY, 59). Under
# the normal scheduler the simulator's receive thread waited 20-50 ms while the daemon's real-time
# threads and other processes held the CPUs, its watchdog tripped on commands still in the hub,
# and the driver faulted on statuses never sent (drivers/pa10_can/README.md, "Measured")
PRIORITY = 60


def limits_from_robot(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, vmax) from a robot YAML (``joints: [{position_limits_deg, velocity_limit_rad_s}]``)."""
    joints = yaml.safe_load(path.read_text())["joints"]
    lim = np.radians([j["position_limits_deg"] for j in joints])
    return lim[:, 0], lim[:, 1], np.array([j["velocity_limit_rad_s"] for j in joints], dtype=float)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pa10-servo-sim", description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, type=Path,
                    help="the daemon YAML: the bus is driver.config.bus, the simulator's options "
                         "driver.config.sim (initial_q_rad, time_constant_s, velocity_limits_rad_s)")
    ap.add_argument("--robot", type=Path,
                    help=f"robot YAML for the joint limits (default: {DEFAULT_ROBOT} of the current "
                         "directory, where the daemon's robot names resolve; a missing file is an "
                         "error)")
    ap.add_argument("--drop-status-every", type=int, default=0, metavar="N",
                    help="drop one status frame (axis S1) every N syncs")
    ap.add_argument("--delay-status-ms", type=float, default=0.0, help="send every status late")
    ap.add_argument("--alarm", metavar="AXIS:CODE:AFTER_S",
                    help="raise alarm CODE (e.g. 1) on AXIS (e.g. E1) AFTER_S s after start")
    ap.add_argument("--mute-after", type=float, metavar="S", help="stop answering S s after start")
    ap.add_argument("--drop-commands-after", type=float, metavar="S",
                    help="lose the commands of 3 cycles S s after the first command (the watchdog trips)")
    ap.add_argument("--duration", type=float, metavar="S", help="exit after S s (default: run until SIGTERM)")
    ap.add_argument("--priority", type=int, default=PRIORITY, metavar="N",
                    help=f"SCHED_FIFO priority N (default {PRIORITY}: above the daemon's real-time "
                         "threads, as a servo controller on its own CPU never waits for the "
                         "controller's; 0: the normal scheduler)")
    ap.add_argument("--mlock", action="store_true",
                    help="lock the simulator's memory (mlockall; default: pageable)")
    ap.add_argument("--record", type=Path, metavar="FILE",
                    help="one CSV line per sync: monotonic s, sync counter, the mask of axes that "
                         "received a zero-speed command since the previous sync, the commands "
                         "that took effect (axis:data hex)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """``pa10-servo-sim``: run until SIGTERM/SIGINT (exit 0) or --duration; print one JSON line
    (counters, trips, final state) on exit. A bad config exits 2 with one line."""
    args = _parser().parse_args(argv)
    try:
        sim = _from_config(args)
    except NoRobotFile as e:
        print(f"pa10-servo-sim: {e}", file=sys.stderr)
        return 2
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError) as e:
        print(f"pa10-servo-sim: {args.config}: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    if args.record is not None:
        try:
            sim._record = args.record.open("w")
        except OSError as e:
            print(f"pa10-servo-sim: --record {args.record}: {type(e).__name__}: {e}", file=sys.stderr)
            return 2
    sys.setswitchinterval(1e-4)  # hand the GIL to a waking receive thread within 0.1 ms, as the daemon
    from .hub import lock_memory, set_fifo

    # before the threads start (they inherit the scheduler); said after the "axes on" line,
    # which whoever starts the simulator waits for first
    problems = [x for x in (set_fifo(args.priority), lock_memory() if args.mlock else None) if x]
    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    try:
        sim.start()
    except Exception as e:  # noqa: BLE001 - one line, no traceback
        print(f"pa10-servo-sim: the bus did not open: {type(e).__name__}: {e}", file=sys.stderr)
        return 3
    print(f"pa10-servo-sim: {p.N_AXES} axes on {sim._bus_spec.get('interface')} "
          f"{sim._bus_spec.get('channel')}", file=sys.stderr, flush=True)
    for x in problems:
        print(f"pa10-servo-sim: {x}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    plan = _fault_plan(args, sim)
    reported = t0
    while not done.wait(0.005):
        t = time.monotonic()
        now = t - t0
        for item in list(plan):
            if item[0](now):
                item[1]()
                plan.remove(item)
        if t - reported >= REPORT_S:
            reported = t
            _report(sim)
        if args.duration is not None and now >= args.duration:
            break
    sim.close()
    _report(sim)
    if sim._record is not None:
        sim._record.close()
    snap = sim.snapshot()
    print(json.dumps({"counters": snap["counters"], "received": snap["received"],
                      "sync_jitter": sim.sync_jitter(),
                      "trips": snap["trips"], "braked": snap["braked"],
                      "second_controller": snap["second_controller"],
                      "q": snap["q"], "words": snap["words"]}), flush=True)
    return 0


def _report(sim: ServoSim) -> None:
    line = sim.take_report()
    if line is not None:
        print(f"pa10-servo-sim: {line}", file=sys.stderr, flush=True)


class NoRobotFile(Exception):
    """The robot file for the limits is missing: the simulator never guesses them."""


def _from_config(args) -> ServoSim:
    cfg = yaml.safe_load(args.config.read_text())
    dcfg = cfg["driver"]["config"]
    bus = dict(dcfg["bus"])
    sim_cfg = dict(dcfg.get("sim") or {})
    robot = args.robot or DEFAULT_ROBOT
    if not robot.is_file():
        raise NoRobotFile(f"{'--robot' if args.robot else 'the default robot file'}: no file "
                          f"{robot.absolute()} (the PA10's joint limits; allowed: --robot FILE, "
                          f"e.g. config/robots/pa10.yaml of amsipd, or run where "
                          f"{DEFAULT_ROBOT} is)")
    lower, upper, vmax = limits_from_robot(robot)
    if "velocity_limits_rad_s" in sim_cfg:
        vmax = np.array(sim_cfg["velocity_limits_rad_s"], dtype=float)
    q0 = sim_cfg.get("initial_q_rad")
    for key, v in (("velocity_limits_rad_s", vmax), ("initial_q_rad", q0)):
        if v is not None and np.shape(v) != (p.N_AXES,):
            raise ValueError(f"driver.config.sim.{key}: need {p.N_AXES} numbers")
    return ServoSim(bus, lower, upper, vmax, q0, float(sim_cfg.get("time_constant_s", 0.01)))


def _fault_plan(args, sim: ServoSim) -> list:
    """(when(t since start), action) pairs from the fault options."""
    plan = []
    if args.drop_status_every > 0:
        every, due_at = args.drop_status_every, [args.drop_status_every]

        def dropper(_t):
            if sim.counters["sync"] >= due_at[0]:
                sim.drop_status(1, [0])
                due_at[0] += every
            return False  # never done: stays in the plan
        plan.append((dropper, lambda: None))
    if args.delay_status_ms > 0:
        sim.delay_status(args.delay_status_ms / 1e3)
    if args.alarm:
        axis, code, after = args.alarm.split(":")
        plan.append((lambda t, a=float(after): t >= a,
                     lambda: sim.raise_alarm(p.AXES.index(axis), int(code, 0))))
    if args.mute_after is not None:
        plan.append((lambda t: t >= args.mute_after, sim.mute))
    if args.drop_commands_after is not None:
        first: list[float] = []

        def due(t):
            if not first and sim.counters["command"]:
                first.append(t)
            return bool(first) and t - first[0] >= args.drop_commands_after
        plan.append((due, lambda: sim.drop_commands(sim.watchdog_cycles)))
    return plan


if __name__ == "__main__":
    sys.exit(main())
