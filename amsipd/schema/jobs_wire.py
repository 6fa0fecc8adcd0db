"""What a jobs client in any language needs beside the declarations of
:mod:`amsipd.schema.job`: the JSON Schema files there are (schemas/, written by
:mod:`amsipd.schema.jobs_schemas`), the exit codes of ``amsipd job``, and the "Jobs" section of
docs/telemetry.md (:func:`section`, which the telemetry's page generator draws with its own
table helpers: this module sits below :mod:`amsipd.schema.telemetry`, which imports it)."""

from __future__ import annotations

import enum
from typing import Callable

from .job import ENDED_KEPT, MAX_JOB_BYTES, MAX_WAYPOINTS, ErrorReply, SubmitReply


class JobExit(enum.IntEnum):
    """The exit codes of ``amsipd job`` (a client: not the daemon's codes of
    :class:`amsipd.runtime.exits.Exit`, with which it shares 0 and 2)."""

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

# schemas/<name>.schema.json -> what it is the schema of
FILES = {
    "job": "the query payload of `amsip/<id>/jobs`",
    "submit-reply": "its reply",
    "job-status": "the reply of `amsip/<id>/jobs/<job id>` and each reply of `amsip/<id>/jobs/*`",
    "cancel-reply": "the reply of `amsip/<id>/jobs/<job id>/cancel`",
    "error-reply": "an error reply of any of them (an unknown job id)",
    "job-topic": "a sample of the topic `amsip/<id>/job`",
}
WRITE_COMMAND = "python -m amsipd.schema.jobs_schemas --write schemas"

Fields = Callable[[type], list[tuple[str, str, str, str, bool]]]


def section(fields: Fields, md: Callable[[str], str]) -> list[str]:
    """The "Jobs" section of docs/telemetry.md, its lines; ``fields`` and ``md`` are the page's
    (:func:`amsipd.schema.telemetry.fields`, its Markdown escaping)."""
    head = ["| field | type | unit | meaning |", "| --- | --- | --- | --- |"]

    def rows(td: type) -> list[str]:
        return [f"| `{n}` | {k} | {u or '-'} | {md(m)} |" for n, k, u, m, _ in fields(td)]

    return [
        "## Jobs", "",
        "A running daemon takes jobs on the same session: hand paths it runs one after another "
        "([jobs](jobs.md) for how a lab uses them; `amsipd job` is a client of these keys). "
        "The keys are in the table at the top: a query on `jobs` with the job as its payload "
        "(UTF-8 JSON; YAML text is taken too) submits it; `jobs/<job id>` answers its status, "
        f"`jobs/*` one status per known job (queued, running, the last {ENDED_KEPT} ended), each "
        "on its own key `amsip/<id>/jobs/<job id>`; `jobs/<job id>/cancel` (any payload) answers "
        "the status once the cancel was taken (`cancelled`, or still moving with "
        "`cancel_requested` while the hand slows down along the path); the [`job`](#job) topic "
        "carries the running job's status every frame (state `idle` and id null with no job). "
        "A client asks every queryable (`QueryTarget.ALL`, no consolidation) and keeps to the "
        "replies whose `replier_id` is the daemon's zid, as for `config`.", "",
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
        "One per payload in the repository's `schemas/`, draft 2020-12, no unknown field "
        "admitted: a client in any language validates what it sends and what it gets "
        "(`tests/jobs_wire/test_wire_client.py` does, with zenoh-python and these files alone). "
        f"They are generated: `{WRITE_COMMAND}` (a test fails when one is stale). A job the "
        "schema admits may still be refused: the daemon checks the path's own rules, the reach, "
        "the approach and the queue too.", "",
        "| file | the schema of |", "| --- | --- |",
        *[f"| `schemas/{n}.schema.json` | {what} |" for n, what in FILES.items()], "",
        "### Exit codes of `amsipd job`", "",
        "| code | meaning |", "| --- | --- |",
        *[f"| {int(c)} | {md(EXIT_MEANINGS[c])} |" for c in JobExit], ""]
