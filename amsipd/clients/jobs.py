"""``amsipd job``'s side of the jobs wire (docs/telemetry.md, "Jobs"): a job file read and
checked as the daemon checks the document, submitted to one daemon, its status asked, the
daemon's jobs listed, a job cancelled or waited for.

One daemon is spoken to: the one whose config queryable answers for the robot (its Zenoh id
then picks its replies out of any others, as ``watch`` keeps to it). The errors say which exit
code they mean (:class:`~amsipd.schema.jobs_wire.JobExit`): no daemon or no reply in time
(:class:`NoDaemon`), an id the daemon does not know (:class:`UnknownJob`), a job it refused
(:class:`Refused`)."""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any, Callable, Iterator

from hal.text import foreign

from ..errors import AmsipError, ConfigError
from ..schema.job import ENDED, MAX_JOB_BYTES, WHERE, JobStatus, SubmitReply, idle_status, parse_job
from ..schema.network import DEFAULT_ENDPOINT
from ..schema.telemetry import key
from .session import answering, check_robot, open_client

JOBS = "jobs"


class NoDaemon(AmsipError):
    """No daemon answered (none runs there, or it did not reply in time)."""


class UnknownJob(AmsipError):
    """The daemon does not know the job id (never submitted, or ended more than 32 jobs ago)."""


class Refused(AmsipError):
    """The daemon refused the job; ``reply`` is its :class:`SubmitReply`."""

    def __init__(self, reply: SubmitReply):
        self.reply = reply
        super().__init__("; ".join(map(str, reply.get("errors") or ["refused, no reason given"])))


def check_job_id(job_id: str) -> str:
    if not job_id or any(c in job_id for c in "/*?#$ \t\n"):
        raise ConfigError([f"{foreign(job_id, 60)!r}: <argument>: not a job id (allowed: an id "
                           f"such as j0001, as submit printed it)"])
    return job_id


def read_job_file(path: str | Path) -> dict[str, Any]:
    """A job file (YAML or JSON) checked as the daemon checks a submitted document, as the JSON
    data to submit (the keys the file gives, nothing added). ConfigError with one line per
    problem, each naming the file and the field."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_JOB_BYTES + 1)
    except OSError as e:
        raise ConfigError([f"{p}: <file>: cannot read it: {e.strerror or e} (allowed: a job "
                           f"file, YAML or JSON)"]) from None
    job, problems = parse_job(raw)
    if problems:
        raise ConfigError([f"{p}{line[len(WHERE):]}" if line.startswith(WHERE + ":") else line
                           for line in problems])
    return job.model_dump(mode="json", exclude_unset=True)


def progress_line(st: dict) -> str:
    """One line of a job's status: id, name, state, path length done of total, time left."""
    done, total = st.get("progress_m"), st.get("length_m")
    parts = [foreign(st.get("id") or "-", 40), foreign(st.get("name") or "-", 64),
             foreign(st.get("state"), 20)]
    if isinstance(done, (int, float)) and isinstance(total, (int, float)) and total > 0:
        parts.append(f"{done:.3f}/{total:.3f} m ({100.0 * done / total:.0f}%)")
    if isinstance(st.get("time_left_s"), (int, float)):
        parts.append(f"{st['time_left_s']:.1f} s left")
    if isinstance(st.get("queue_position"), int) and st["queue_position"] > 0:
        parts.append(f"queue {st['queue_position']}")
    if st.get("cancel_requested") and st.get("state") not in ENDED:
        parts.append("cancel requested")
    if st.get("reason"):
        parts.append(f"({foreign(st['reason'])})")
    return "  ".join(parts)


class JobsClient:
    """The jobs queryables of the daemon ``zid`` of ``robot`` over ``session``; every call asks
    and waits at most ``timeout_s`` for that daemon's reply."""

    def __init__(self, session, robot: str, zid: str, timeout_s: float = 15.0):
        self.session, self.robot, self.zid, self.timeout_s = session, robot, zid, timeout_s

    def _ask(self, k: str, payload: str | None = None) -> list[tuple[bool, str, Any]]:
        """(ok, key, decoded payload) of the followed daemon's replies; others are dropped."""
        import zenoh

        out = []
        for r in self.session.get(k, payload=payload, target=zenoh.QueryTarget.ALL,
                                  consolidation=zenoh.ConsolidationMode.NONE,
                                  timeout=self.timeout_s):
            if r.replier_id is None or str(r.replier_id.zid) != self.zid:
                continue
            ok = r.ok is not None
            raw = bytes((r.ok if ok else r.err).payload.to_bytes())
            try:
                data = json.loads(raw.decode("utf-8"))
            except ValueError:  # UnicodeDecodeError too
                data = None
            if not isinstance(data, dict):  # every reply of the contract is an object
                ok, data = False, {"error": f"a reply that is not a JSON object: {foreign(raw)}"}
            out.append((ok, str(r.ok.key_expr) if ok else k, data))
        return out

    def _one(self, k: str, job_id: str, payload: str | None = None) -> JobStatus:
        replies = self._ask(k, payload)
        if not replies:
            raise NoDaemon(f"no reply from the daemon of robot {self.robot} on {k} within "
                           f"{self.timeout_s:g} s")
        ok, _, data = replies[0]
        if not ok:
            raise UnknownJob(f"robot {self.robot}: {foreign(data.get('error', data))}")
        return data

    def submit(self, job: dict[str, Any]) -> SubmitReply:
        """Submit ``job`` (JSON data); the daemon's reply. Refused when it is refused."""
        k = key(self.robot, JOBS)
        replies = self._ask(k, json.dumps(job))
        if not replies:
            raise NoDaemon(f"no reply from the daemon of robot {self.robot} on {k} within "
                           f"{self.timeout_s:g} s")
        ok, _, reply = replies[0]
        if not ok:
            reply = {"accepted": False, "id": None, "errors": [str(reply.get("error", reply))]}
        if not reply.get("accepted"):
            raise Refused(reply)
        return reply

    def status(self, job_id: str) -> JobStatus:
        return self._one(key(self.robot, f"{JOBS}/{check_job_id(job_id)}"), job_id)

    def cancel(self, job_id: str) -> JobStatus:
        return self._one(key(self.robot, f"{JOBS}/{check_job_id(job_id)}/cancel"), job_id, "")

    def list(self) -> list[JobStatus]:
        """Every job the daemon knows (queued, running, the last ended), by id."""
        return sorted((d for ok, _, d in self._ask(key(self.robot, f"{JOBS}/*")) if ok),
                      key=lambda s: str(s.get("id")))

    def current(self) -> JobStatus:
        """The running job's status, or the idle status with no job running."""
        running = [s for s in self.list() if s.get("queue_position") == 0
                   and s.get("state") not in ENDED]
        return running[0] if running else idle_status()

    def wait(self, job_id: str, on_change: Callable[[JobStatus], None] | None = None,
             poll_s: float = 0.2, every_s: float = 1.0, lost_s: float = 15.0) -> JobStatus:
        """Poll the job until it ends; ``on_change(status)`` at each change of state and at most
        every ``every_s`` while it moves. Its last status; NoDaemon once no reply came for
        ``lost_s`` (a reply missed now and then is waited out)."""
        last_state, last_t, answered = None, -float("inf"), time.monotonic()
        while True:
            try:
                st = self.status(job_id)
            except NoDaemon:
                if time.monotonic() - answered > lost_s:
                    raise
                time.sleep(poll_s)
                continue
            now = answered = time.monotonic()
            if st.get("state") != last_state or now - last_t >= every_s:
                if on_change is not None:
                    on_change(st)
                last_state, last_t = st.get("state"), now
            if st.get("state") in ENDED:
                return st
            time.sleep(poll_s)


def _daemon_of(session, robot: str | None, timeout_s: float) -> tuple[str, str]:
    """(robot id, zid) of the one daemon that answers for ``robot`` (None: for any robot)."""
    found = answering(session, robot or "*", timeout_s)
    if robot is not None:
        found = {r: z for r, z in found.items() if r == robot}
    if not found:
        raise NoDaemon(f"no daemon answers for robot {robot or '*'} (is amsipd running with "
                       f"telemetry enabled? is --robot its robot_id?)")
    if len(found) > 1:
        raise ConfigError([f"--robot: {len(found)} robots answer ({', '.join(sorted(found))}): "
                           f"give --robot to choose one (allowed: "
                           f"{' | '.join('--robot ' + r for r in sorted(found))})"])
    (rid, zids), = found.items()
    if len(zids) > 1:
        raise ConfigError([f"--robot {rid}: {len(zids)} sessions answer for robot {rid} "
                           f"({', '.join(sorted(zids))}): two daemons with one robot_id, or a "
                           f"peer posing as one; stop the one you do not mean"])
    return rid, next(iter(zids))


@contextlib.contextmanager
def connect(endpoint: str = DEFAULT_ENDPOINT, robot: str | None = None,
            timeout_s: float = 15.0) -> Iterator[JobsClient]:
    """A :class:`JobsClient` to the one daemon of ``robot`` reachable at ``endpoint``, its
    session closed on the way out."""
    if robot is not None:
        check_robot(robot)
        if robot == "*":
            robot = None
    try:
        session = open_client(endpoint)
    except ConfigError:
        raise
    except AmsipError as e:
        raise NoDaemon(str(e)) from None
    try:
        rid, zid = _daemon_of(session, robot, timeout_s)
        yield JobsClient(session, rid, zid, timeout_s)
    finally:
        try:
            session.close()
        except Exception:
            pass


__all__ = ["JOBS", "JobsClient", "NoDaemon", "Refused", "UnknownJob",
           "check_job_id", "connect", "progress_line", "read_job_file"]
