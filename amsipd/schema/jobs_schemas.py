"""The JSON Schema files of the jobs wire (schemas/, one per name of
:data:`amsipd.schema.jobs_wire.FILES`), made from the declarations: the pydantic
:class:`~amsipd.schema.job.Job`, the TypedDicts of the status and the replies, and the ``job``
topic's stamped schema of :func:`amsipd.schema.telemetry.json_schema`.

``python -m amsipd.schema.jobs_schemas --write schemas`` writes them, ``--check schemas``
exits 1 naming each stale one (a test runs it)."""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

from . import telemetry as T
from .job import MAX_JOB_BYTES, MAX_WAYPOINTS, ErrorReply, Job, JobStatus, SubmitReply
from .jobs_wire import FILES, WRITE_COMMAND

DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _typed(td: type, title: str, lead: str = "") -> dict:
    return {"$schema": DRAFT, "title": title, "description": lead + " ".join(td.__doc__.split()),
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
    """The submitted job's schema, from the pydantic model (no unknown key anywhere)."""
    s = copy.deepcopy(Job.model_json_schema())
    _limit_points(s)
    desc = " ".join(s.pop("description", "").split())
    s.pop("title", None)
    return {"$schema": DRAFT, "title": "amsipd.job",
            "description": f"{desc} The payload of a query on amsip/<robot_id>/jobs: UTF-8 JSON, "
                           f"at most {MAX_JOB_BYTES} bytes, at most {MAX_WAYPOINTS} path points.",
            **s}


def schemas() -> dict[str, dict]:
    """schemas/<name>.schema.json -> its schema, for every name of FILES."""
    status = "The reply of amsip/<robot_id>/jobs/<job id>, and one per job of jobs/*. "
    cancel = ("The reply of amsip/<robot_id>/jobs/<job id>/cancel: the status once the cancel "
              "was taken. ")
    out = {"job": job_schema(),
           "submit-reply": _typed(SubmitReply, "amsipd.job.submit_reply"),
           "job-status": _typed(JobStatus, "amsipd.job.status", status),
           "cancel-reply": _typed(JobStatus, "amsipd.job.cancel_reply", cancel),
           "error-reply": _typed(ErrorReply, "amsipd.job.error_reply"),
           "job-topic": T.json_schema("job", "amsipd.job.topic")}
    assert list(out) == list(FILES), "a schema file without its row in jobs_wire.FILES"
    return out


def render(schema: dict) -> str:
    return json.dumps(schema, indent=2) + "\n"


def write(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, s in schemas().items():
        p = out / f"{name}.schema.json"
        p.write_text(render(s))
        written.append(p)
    return written


def stale(out: Path) -> list[str]:
    """The files under ``out`` that are missing or differ from the declarations, and any
    ``*.schema.json`` there that no payload has."""
    want = {f"{n}.schema.json": render(s) for n, s in schemas().items()}
    bad = [n for n, text in want.items() if not (out / n).is_file() or (out / n).read_text() != text]
    return bad + sorted(p.name for p in out.glob("*.schema.json") if p.name not in want)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in ("--write", "--check"):
        print("usage: python -m amsipd.schema.jobs_schemas --write|--check DIR", file=sys.stderr)
        return 2
    out = Path(args[1])
    if args[0] == "--write":
        for p in write(out):
            print(p)
        return 0
    bad = stale(out)
    for name in bad:
        print(f"{out / name}: stale: {WRITE_COMMAND}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
