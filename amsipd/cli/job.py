"""``amsipd job``: submit a job to a running daemon, follow it, list, cancel. Its exit codes are
:class:`amsipd.schema.jobs_wire.JobExit` (docs/telemetry.md, "Exit codes of amsipd job")."""

from __future__ import annotations

import json
import sys

from hal.text import foreign, one_line

from ..errors import ConfigError
from ..schema.jobs_wire import EXIT_MEANINGS, JobExit
from ..schema.network import DEFAULT_ENDPOINT
from .common import Parser, add_json, positive_seconds, print_table, setup_logging


def _common(c) -> None:
    c.add_argument("--robot", default=None, metavar="ID",
                   help="the daemon's robot_id (default: the one daemon that answers)")
    c.add_argument("--connect", default=DEFAULT_ENDPOINT, metavar="ENDPOINT")
    c.add_argument("--timeout", type=positive_seconds, default=15.0, metavar="S",
                   help="how long to wait for each reply (default 15: the daemon checks a long "
                        "path whole before it answers a submit)")
    add_json(c)


def register(sub) -> None:
    codes = "; ".join(f"{int(k)} {v.replace('`', '')}" for k, v in EXIT_MEANINGS.items())
    c = sub.add_parser("job", help="submit, follow, list and cancel a running daemon's jobs",
                       description=f"A running daemon's jobs (docs/jobs.md). Exit codes: {codes}.")
    actions = c.add_subparsers(dest="action", required=True, metavar="ACTION", parser_class=Parser)
    s = actions.add_parser("submit", help="submit a job file (YAML or JSON)")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--wait", action="store_true",
                   help="return when the job ends: exit 0 only when it is done")
    st = actions.add_parser("status", help="a job's status (default: the running job's)")
    st.add_argument("id", nargs="?", default=None, metavar="ID")
    cancel = actions.add_parser("cancel", help="cancel a job: the hand slows down along the path")
    cancel.add_argument("id", metavar="ID")
    listing = actions.add_parser("list", help="the jobs the daemon knows: queued, running, ended")
    for p, func in ((s, run_submit), (st, run_status), (cancel, run_cancel), (listing, run_list)):
        _common(p)
        p.set_defaults(func=func)


def _emit(args, status: dict) -> None:
    from ..clients.jobs import progress_line

    print(json.dumps(status) if args.json else progress_line(status), flush=True)


def _guarded(work):
    """Run ``work(args)``, its errors to one line on stderr and their exit codes."""
    def run(args) -> int:
        from ..clients.jobs import NoDaemon, Refused, UnknownJob

        setup_logging("WARNING")
        try:
            return work(args)
        except Refused as e:
            if args.json:
                print(json.dumps(e.reply))
            for line in e.reply.get("errors") or ["refused, no reason given"]:
                print(one_line(f"amsipd job: refused: {line}"), file=sys.stderr)
            return JobExit.REFUSED
        except UnknownJob as e:
            print(one_line(f"amsipd job: {e}"), file=sys.stderr)
            return JobExit.UNKNOWN_JOB
        except NoDaemon as e:
            print(one_line(f"amsipd job: {e}"), file=sys.stderr)
            return JobExit.NO_DAEMON
        except ConfigError as e:
            for line in e.problems:
                print(one_line(line), file=sys.stderr)
            return JobExit.REFUSED
    return run


@_guarded
def run_submit(args) -> int:
    from ..clients.jobs import connect, read_job_file

    job = read_job_file(args.file)
    with connect(args.connect, args.robot, args.timeout) as client:
        reply = client.submit(job)
        print(json.dumps(reply) if args.json else
              f"accepted: {reply['id']} on robot {client.robot}", flush=True)
        if not args.wait:
            return JobExit.OK
        final = client.wait(reply["id"], on_change=lambda st: _emit(args, st))
    return JobExit.OK if final.get("state") == "done" else JobExit.NOT_DONE


@_guarded
def run_status(args) -> int:
    from ..clients.jobs import connect

    with connect(args.connect, args.robot, args.timeout) as client:
        _emit(args, client.status(args.id) if args.id else client.current())
    return JobExit.OK


@_guarded
def run_cancel(args) -> int:
    from ..clients.jobs import connect

    with connect(args.connect, args.robot, args.timeout) as client:
        _emit(args, client.cancel(args.id))
    return JobExit.OK


@_guarded
def run_list(args) -> int:
    from ..clients.jobs import connect

    with connect(args.connect, args.robot, args.timeout) as client:
        jobs = client.list()
    if args.json:
        print(json.dumps(jobs))
        return JobExit.OK
    if not jobs:
        print("no jobs")
        return JobExit.OK
    print_table(["id", "name", "state", "done_m", "length_m", "left_s", "queue", "reason"],
                [[foreign(j.get("id"), 40), foreign(j.get("name"), 64), foreign(j.get("state"), 20),
                  j.get("progress_m"), j.get("length_m"),
                  "-" if j.get("time_left_s") is None else j["time_left_s"],
                  "-" if j.get("queue_position") is None else j["queue_position"],
                  foreign(j.get("reason") or "", 80)] for j in jobs])
    return JobExit.OK
