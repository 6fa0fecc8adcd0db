"""The jobs wire for a client in any language: a JSON Schema file per payload (schemas/), the
exit codes of ``amsipd job``, and the "Jobs" section of docs/telemetry.md, all made from the
declarations of :mod:`amsipd.schema.job` (the pydantic :class:`~amsipd.schema.job.Job`, the
TypedDicts of the status and the replies) and of :mod:`amsipd.schema.telemetry` (the ``job``
topic, stamped).

``python -m amsipd.schema.jobs_wire --write schemas`` writes the files, ``--check schemas``
exits 1 naming a stale one (a test runs the check). The schema of a job says the document's
shape; the daemon checks more before it accepts one (the path's own rules, reach, the approach,
the queue) and says each problem in its reply."""

from __future__ import annotations

import copy
import enum
import json
import sys
from pathlib import Path

from . import telemetry as T
from .job import (ENDED_KEPT, MAX_JOB_BYTES, MAX_WAYPOINTS, ErrorReply, Job, JobStatus,
                  SubmitReply)

DRAFT = "https://json-schema.org/draft/2020-12/schema"


class JobExit(enum.IntEnum):
    """The exit codes of ``amsipd job`` (a client: not the daemon's codes of
    :class:`amsipd.runtime.exits.Exit`, whose 1 and 2 they share)."""

    OK = 0
    NOT_DONE = 1
    REFUSED = 2
    NO_DAEMON = 3
    UNKNOWN_JOB = 4


EXIT_MEANINGS = {
    JobExit.OK: "submit: the job was accepted (with `--wait`: it ended `done`); status, list, "
                "cancel: the daemon answered",
    JobExit.NOT_DONE: "submit `--wait`: the job ended `cancelled` or `failed`",
    JobExit.REFUSED: "the daemon refused the job (its reasons on stderr, one a line), or the job "
                     "file or the command line is wrong",
    JobExit.NO_DAEMON: "no daemon answers for the robot at `--connect`, or it did not reply "
                       "within `--timeout`",
    JobExit.UNKNOWN_JOB: "status or cancel of a job id the daemon does not know",
}


def _typed(td: type, title: str, description: str | None = None) -> dict:
    return {"$schema": DRAFT, "title": title,
            "description": description or " ".join(td.__doc__.split()),
            **T._object_schema(td)}


def _limit_points(node) -> None:
    """maxItems on the path's point lists (the daemon counts them before it validates)."""
    if isinstance(node, dict):
        for name in ("points_m", "waypoints"):
            prop = node.get("properties", {}).get(name)
            for branch in (prop or {}).get("anyOf", [prop] if prop else []):
                if isinstance(branch, dict) and branch.get("type") == "array":
                    branch["maxItems"] = MAX_WAYPOINTS
        for v in node.values():
            _limit_points(v)
    elif isinstance(node, list):
        for v in node:
            _limit_points(v)


def job_schema() -> dict:
    """The submitted job's JSON Schema, from the pydantic model (no unknown key anywhere)."""
    s = copy.deepcopy(Job.model_json_schema())
    _limit_points(s)
    desc = " ".join(s.pop("description", "").split())
    return {"$schema": DRAFT, "title": "amsipd.job",
            "description": f"{desc} The payload of a query on amsip/<robot_id>/jobs: UTF-8 JSON, "
                           f"at most {MAX_JOB_BYTES} bytes, at most {MAX_WAYPOINTS} path points.",
            **{k: v for k, v in s.items() if k != "title"}}


# file name (schemas/<name>.schema.json) -> (what it is for, the schema)
def schemas() -> dict[str, tuple[str, dict]]:
    status_doc = ("The reply of amsip/<robot_id>/jobs/<job id>, and one reply per job of "
                  "amsip/<robot_id>/jobs/*. ")
    cancel_doc = ("The reply of amsip/<robot_id>/jobs/<job id>/cancel: the job's status once the "
                  "cancel was taken (cancelled, or still running with cancel_requested while the "
                  "hand slows down). ")
    return {
        "job": ("the query payload of `amsip/<id>/jobs`", job_schema()),
        "submit-reply": ("its reply", _typed(SubmitReply, "amsipd.job.submit_reply")),
        "job-status": ("the reply of `amsip/<id>/jobs/<job id>` and each reply of "
                       "`amsip/<id>/jobs/*`", _typed(JobStatus, "amsipd.job.status", status_doc
                                                     + " ".join(JobStatus.__doc__.split()))),
        "cancel-reply": ("the reply of `amsip/<id>/jobs/<job id>/cancel`",
                         _typed(JobStatus, "amsipd.job.cancel_reply", cancel_doc
                                + " ".join(JobStatus.__doc__.split()))),
        "error-reply": ("an error reply of any of them (an unknown job id)",
                        _typed(ErrorReply, "amsipd.job.error_reply")),
        "job-topic": ("a sample of the topic `amsip/<id>/job`", T.json_schema("job", "amsipd.job")),
    }


def render(schema: dict) -> str:
    return json.dumps(schema, indent=2, sort_keys=False) + "\n"


def write(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (_, s) in schemas().items():
        p = out / f"{name}.schema.json"
        p.write_text(render(s))
        written.append(p)
    return written


def stale(out: Path) -> list[str]:
    """The schema files under ``out`` that are missing or differ from the declarations, and any
    ``*.schema.json`` there that no payload has."""
    want = {f"{n}.schema.json": render(s) for n, (_, s) in schemas().items()}
    bad = [n for n, text in want.items()
           if not (out / n).is_file() or (out / n).read_text() != text]
    return bad + sorted(p.name for p in out.glob("*.schema.json") if p.name not in want)


def markdown() -> str:
    """The "Jobs" section of docs/telemetry.md."""
    md = T._md
    rows = lambda td: [f"| `{n}` | {k} | {u or '-'} | {md(m)} |" for n, k, u, m, _ in T.fields(td)]
    head = ["| field | type | unit | meaning |", "| --- | --- | --- | --- |"]
    out = [
        "## Jobs", "",
        "A running daemon takes jobs over the same session: hand paths it runs one after another "
        "([jobs](jobs.md) for how a lab uses them; `amsipd job` is a client of these keys). "
        "Queries go to every queryable (`QueryTarget.ALL`, no consolidation); a client keeps to "
        "the reply whose `replier_id` is the daemon's zid, as it does for `config`.", "",
        "| key | what |", "| --- | --- |",
        "| `amsip/<id>/jobs` | queryable: the query's payload is a job (UTF-8 JSON; YAML text is "
        "taken too), the reply a submit reply |",
        "| `amsip/<id>/jobs/<job id>` | queryable: the reply is the job's status |",
        f"| `amsip/<id>/jobs/*` | the same: one status per known job (queued, running, the last "
        f"{ENDED_KEPT} ended), each on its own key `amsip/<id>/jobs/<job id>` |",
        "| `amsip/<id>/jobs/<job id>/cancel` | queryable, any payload: the job's status once the "
        "cancel was taken (`cancelled`, or still moving with `cancel_requested` while the hand "
        "slows down along the path) |",
        "| `amsip/<id>/job` | topic, every published frame: the running job's status, stamped "
        "([`job`](#job) above; state `idle` and id null with no job) |", "",
        "A job id the daemon does not know gets an error reply (`reply_err`) with an error "
        f"object. A job is at most {MAX_JOB_BYTES} bytes and {MAX_WAYPOINTS} path points; its "
        "keys are in [the configuration reference](configuration.md#jobs-top-level). A refused "
        "job's `errors` say each problem on one line, naming the field as a configuration error "
        "does: `job: path.waypoints.3.position_m: ...`.", "",
        "### The submit reply", "", *head, *rows(SubmitReply), "",
        "### The status", "",
        "The reply of `jobs/<job id>`, of `jobs/*` and of `cancel`: the fields of the "
        "[`job`](#job) topic without the stamp.", "",
        "### The error reply", "", *head, *rows(ErrorReply), "",
        "### JSON Schema files", "",
        "One per payload in the repository's `schemas/`, "
        "draft 2020-12, no unknown field admitted: a client in any language validates what it "
        "sends and what it gets (`tests/jobs_wire/test_wire_client.py` does, with zenoh-python "
        "and these files alone). They are generated: `python -m amsipd.schema.jobs_wire "
        "--write schemas`.", "",
        "| file | for |", "| --- | --- |",
        *[f"| `schemas/{n}.schema.json` | {what} |" for n, (what, _) in schemas().items()], "",
        "### Exit codes of `amsipd job`", "",
        "| code | meaning |", "| --- | --- |",
        *[f"| {int(c)} | {md(EXIT_MEANINGS[c])} |" for c in JobExit], ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in ("--write", "--check"):
        print("usage: python -m amsipd.schema.jobs_wire --write|--check DIR", file=sys.stderr)
        return 2
    out = Path(args[1])
    if args[0] == "--write":
        for p in write(out):
            print(p)
        return 0
    bad = stale(out)
    for name in bad:
        print(f"{out / name}: stale: python -m amsipd.schema.jobs_wire --write {out}",
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
