"""The jobs on the wire: three queryables on the daemon's Zenoh session (the telemetry's, on the
loopback), as :mod:`amsipd.schema.job` declares them::

    amsip/<id>/jobs               submit: the query's payload is the job; the reply a SubmitReply
    amsip/<id>/jobs/*             status of one job (jobs/<job id>), or of every known one (a
                                  wildcard: one reply per job on its own key)
    amsip/<id>/jobs/*/cancel      cancel: the status after the cancel was taken

An unknown job id is an error reply ({"error": ...}). Zenoh calls these in its own threads; none
waits for a loop: a submit is handed to the job thread, which replies when its check is done
(the query is kept until then), a status is read under the jobs' lock.
"""

from __future__ import annotations

import logging

from ..schema.job import MAX_JOB_BYTES
from ..schema.telemetry import dumps, key

log = logging.getLogger("amsipd.telemetry")

JOBS = "jobs"


class JobWire:
    """The queryables of ``jobs`` (a :class:`amsipd.runtime.jobs.JobManager`) on ``session``
    (a zenoh.Session) for ``robot_id``. :meth:`close` undeclares them."""

    def __init__(self, session, robot_id: str, jobs):
        import zenoh

        self._zenoh, self.jobs, self.robot_id = zenoh, jobs, robot_id
        self.base = key(robot_id, JOBS)
        self._declared = []
        try:
            for k, cb in ((self.base, self._on_submit), (f"{self.base}/*", self._on_status),
                          (f"{self.base}/*/cancel", self._on_cancel)):
                self._declared.append(session.declare_queryable(k, cb))
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        for q in self._declared:
            try:
                q.undeclare()
            except Exception:
                pass
        self._declared = []

    # -- replies ---------------------------------------------------------------------------
    def _reply(self, query, at: str, payload) -> None:
        try:
            query.reply(at, dumps(payload), encoding=self._zenoh.Encoding.APPLICATION_JSON)
        except Exception as e:  # a callback in Zenoh's thread: never let it escape
            log.warning("jobs: a reply on %s failed: %s", at, e)

    def _error(self, query, message: str) -> None:
        try:
            query.reply_err(dumps({"error": message}),
                            encoding=self._zenoh.Encoding.APPLICATION_JSON)
        except Exception as e:
            log.warning("jobs: an error reply failed: %s", e)

    @staticmethod
    def _done(query) -> None:
        try:
            query.drop()  # the query's end: the client's get returns
        except Exception:
            pass

    # -- the queryables ----------------------------------------------------------------------
    def _on_submit(self, query) -> None:
        if str(query.key_expr) != self.base:  # a wildcard query (amsip/<id>/**) is no submit
            return
        payload = query.payload
        if payload is None:
            self._error(query, "a submit needs the job as the query's payload (JSON)")
            return
        data = payload.to_bytes()

        def answer(reply: dict) -> None:
            self._reply(query, self.base, reply)
            self._done(query)

        if len(data) > MAX_JOB_BYTES:  # refused here: a big payload never waits in the queue
            self.jobs.refuse(answer, [f"job: <payload>: {len(data)} bytes (allowed: at most "
                                      f"{MAX_JOB_BYTES} bytes)"])
            return
        self.jobs.submit(data, answer)

    def _on_status(self, query) -> None:
        k = str(query.key_expr)
        job_id = k[len(self.base) + 1:] if k.startswith(self.base + "/") else ""
        if job_id and "*" not in job_id and "/" not in job_id:
            st = self.jobs.status(job_id)
            if st is None:
                self._error(query, f"unknown job id {job_id}")
            else:
                self._reply(query, f"{self.base}/{job_id}", st)
            return
        for st in self.jobs.statuses():  # a wildcard: every known job on its own key
            self._reply(query, f"{self.base}/{st['id']}", st)

    def _on_cancel(self, query) -> None:
        k = str(query.key_expr)
        parts = k[len(self.base) + 1:].split("/") if k.startswith(self.base + "/") else []
        if len(parts) != 2 or "*" in parts[0]:
            self._error(query, f"cancel one job: {self.base}/<job id>/cancel")
            return
        st = self.jobs.cancel(parts[0])
        if st is None:
            self._error(query, f"unknown job id {parts[0]}")
        else:
            self._reply(query, f"{self.base}/{parts[0]}/cancel", st)
