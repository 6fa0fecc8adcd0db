"""``amsipd run --config FILE``: the service (systemd Type=notify); exit codes as
:class:`amsipd.runtime.exits.Exit`."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from ..errors import AmsipError, ConfigError
from ..runtime.exits import Exit
from .common import positive_seconds, setup_logging, writable_dir


def register(sub) -> None:
    c = sub.add_parser("run", help="the service: control the arm in real time (systemd Type=notify)")
    c.add_argument("--config", required=True, help="daemon YAML (e.g. config/planar4_sim.yaml)")
    c.add_argument("--set", action="append", metavar="DOTTED.KEY=VALUE",
                   help="override a field, e.g. --set loop.control_rate_hz=500 (repeatable)")
    c.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                   help="stop S seconds after READY (default: run until SIGTERM/SIGINT)")
    c.add_argument("--out", default=None, metavar="DIR",
                   help="write the run's MCAP (run.mcap) and log.csv here as it goes and, at "
                        "the end, its summary.json and figures")
    c.add_argument("--progress", action="store_true", help="live progress line even when not a terminal")
    c.add_argument("--idle", action="store_true",
                   help="start with no job: the arm held still (zero velocity) until a job is "
                        "submitted (amsipd job submit); default: the scene's path is the first job")
    c.add_argument("--exit-after-job", action="store_true",
                   help="end the service when its first job ends, with that job's exit code (0 "
                        "done or cancelled, the fault's when failed)")
    c.set_defaults(func=run)


def run(args) -> int:
    """The service; exit codes as :class:`amsipd.runtime.exits.Exit`. With ``--out DIR`` the
    frame records stream to DIR/log.csv as the run goes (:class:`amsipd.offline.runlog.RunLog`
    fed by the records' own thread: the runtime imports no offline code) and the rest of the
    report is written after the service returned. An output that stops (a full disk: run.mcap,
    log.csv, the report at the end) is one line when it stops; the run goes on to its end or its
    stop, and then exits 1 (:attr:`Exit.OUTPUT`) unless a fault gave its own code."""
    from ..schema.daemon import load_daemon_config

    setup_logging()
    log = logging.getLogger("amsipd")
    try:
        if args.out is not None:
            writable_dir(args.out)
        cfg = load_daemon_config(args.config, args.set or [])
        # after the file is read: a bad file is its line in a fraction of a second, not after the
        # daemon's imports (numba, the kernels: 1.3 s)
        from ..runtime.service import Service
        from ..runtime.telemetry import open_telemetry

        service = Service(cfg, Path(args.config), args.set or [], args.duration,
                          telemetry_factory=open_telemetry,
                          progress=args.progress or sys.stderr.isatty(),
                          mcap_path=None if args.out is None else str(Path(args.out) / "run.mcap"),
                          idle=args.idle, exit_after_job=args.exit_after_job)
        run_log = None if args.out is None else _stream_records(service, Path(args.out))
        if args.out is not None:
            service.job_recorder = _job_recorder(service, Path(args.out))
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
        from ..offline.runlog import write_run_report

        try:
            write_run_report(service.world, rec.arrays(), service.frame_stats.summary(),
                             service.control_stats.summary(), service.cfg, Path(args.out),
                             rec.views, rec.maps, run_log=run_log,
                             driver_summary=service.driver_summary())
            if service.jobs is not None:
                _count_jobs(Path(args.out) / "summary.json", service.jobs.totals())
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


def _count_jobs(summary_json: Path, totals: dict) -> None:
    """summary.json's ``jobs``: how many ended done, cancelled, failed, and were refused."""
    import json

    data = json.loads(summary_json.read_text())
    data["jobs"] = totals
    summary_json.write_text(json.dumps(data, indent=2) + "\n")


def _job_recorder(service, out: Path):
    """A job's records under ``out``/jobs/<id>/ (log.csv as the run's, summary.json at its end):
    the runtime's JobRecorder with the offline RunLog as its sink."""
    from ..offline.runlog import RunLog
    from ..runtime.job_records import JobRecorder

    def sink(world, path):
        run_log = RunLog(world, path)
        return run_log, run_log.totals.summary

    def make(entry):
        world = service.world if entry.checked is None else entry.checked.world
        return JobRecorder(entry.id, world, out, sink, service.cfg.realtime)

    return make


def _stream_records(service, out: Path):
    """The run's frame records, streamed to ``out``/log.csv (a RunLog, its kernels loaded now,
    before the loops run); a file that cannot be created is one line and exit 2, before the arm
    moves."""
    from ..offline.runlog import RunLog
    from ..runtime.records import FrameRecords

    try:
        run_log = RunLog(service.world, out / "log.csv")
    except OSError as e:
        raise ConfigError([f"--out {out}: <argument>: cannot write log.csv there: {e.strerror} "
                           "(allowed: a directory you can write)"]) from None
    run_log.warm(service.q_start)
    service.records = FrameRecords(run_log, realtime=service.cfg.realtime)
    return run_log
