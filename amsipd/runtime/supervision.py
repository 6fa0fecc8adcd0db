"""The supervisor: the daemon's main thread from READY to the stop.

Its one rule: each part shows that it is alive (a heartbeat, or a child process that answers);
the first one that dies, raises or stalls past its bound (``supervisor:``) is named in a log
line, the arm gets its zero command within one control cycle (the control loop's next cycle,
told at once by :meth:`Supervisor.fail`; a control loop that stalled is stopped by its own
worker's health check), and the daemon exits with the part's code (:class:`Exit`) in bounded
time. Besides: signals (handled between its waits), reloads, the watchdog, the progress and
stats lines, and ``--duration``.
"""

from __future__ import annotations

import logging
import sys
import threading
import time

from .exits import Exit

log = logging.getLogger("amsipd")

SUPERVISE_S = 0.02  # the main thread's period: signals, health, progress (s)


class Supervisor:
    """The run's faults and stops: :meth:`fail` (any thread), :meth:`request_stop` (a signal),
    ``stop_event`` (every loop ends on it), the first fault's ``fault`` line, ``fault_t``
    (monotonic s of its detection) and ``exit_code``. ``svc`` is the service whose parts it
    watches (its ``control``, ``worker``, ``cam_thread``, ``frames``, ``stage``, ``notify``,
    ``reloader``, ``cfg``)."""

    def __init__(self, svc):
        self.svc = svc
        self.stop_event = threading.Event()
        self.reload_flag = threading.Event()
        self.exit_code = Exit.OK
        self.fault: str | None = None
        self.fault_t: float | None = None

    def fail(self, code: int, message: str, detected_s: float | None = None) -> None:
        """Record the first fault (its message, exit code and monotonic time: ``detected_s``
        where another process or thread detected it) and ask every part to stop: the control
        loop commands zero velocity at its next cycle."""
        first = self.fault is None
        if first:
            self.fault_t = time.monotonic() if detected_s is None else detected_s
            self.fault, self.exit_code = message, Exit(code)
            # the control side takes the stop from the thread that judged the fault, before the
            # line is written and the main thread wakes (both can cost a cycle)
            if self.svc.control is not None:
                self.svc.control.request_stop()
        self.stop_event.set()
        if first:
            log.error("%s (detected at monotonic %.6f s)", message, self.fault_t)

    def request_stop(self, reason: str) -> None:
        """A clean stop (SIGTERM, SIGINT): the same path as a fault, with exit code 0. The event
        first, the line after it: a signal handler's line waits for the logging lock, and the
        main thread takes the stop to the control side only once it sees the event."""
        self.stop_event.set()
        log.info("%s: stopping", reason)

    def wait_first_cycle(self, timeout_s: float) -> bool:
        """Until the control loop's first command; False (the fault recorded) when it failed,
        died or did not get there within ``timeout_s``, or a stop came."""
        control = self.svc.control
        t_end = time.monotonic() + timeout_s
        while not control.first_cycle.is_set():
            if self.stop_event.is_set():
                return False
            failed = control.failure()  # its driver may fault, or it may die, before its first cycle
            if failed is not None:
                self.fail(*failed)
                return False
            why = control.health(time.monotonic(), timeout_s)
            if why is not None:
                self.fail(Exit.LOOP, f"control loop failed: {why}; stopping the arm")
                return False
            if time.monotonic() > t_end:
                self.fail(Exit.LOOP, f"the control loop did not complete a cycle in {timeout_s:g} s")
                return False
            self.stop_event.wait(SUPERVISE_S)
        return True

    def supervise(self, t_ready: float, duration_s: float | None, progress: bool) -> None:
        """The main thread until a stop: signals (handled between these waits), reloads, the
        parts' health, the watchdog, the progress and stats lines, and ``duration_s`` (counted
        from ``t_ready``)."""
        svc = self.svc
        next_stats = t_ready + svc.cfg.loop.stats_interval_s
        next_progress = t_ready
        last_ping = 0.0
        while not self.stop_event.wait(SUPERVISE_S):
            now = time.monotonic()
            self.check_health(now)
            wd = svc.notify.watchdog_s
            if wd and now - last_ping >= wd / 2 and svc.control.healthy(now, svc.cfg.supervisor.control_s):
                svc.notify.watchdog()  # only while the control loop cycles
                last_ping = now
            if self.reload_flag.is_set():
                self.reload_flag.clear()
                svc.reloader.request()
            if progress and now >= next_progress:
                sys.stderr.write(f"\r{svc.summary_line(2.0)}   ")
                next_progress = now + 0.25
            if now >= next_stats:
                line = svc.summary_line()
                log.info("%s", line)
                svc.notify.status(line)
                next_stats = now + svc.cfg.loop.stats_interval_s
            if duration_s is not None and now - t_ready >= duration_s:
                break
        if progress:
            sys.stderr.write("\n")

    def check_health(self, now: float) -> None:
        """The supervisor's rule: the first part that is dead, failed or stalled past its bound
        stops the arm and names itself."""
        svc = self.svc
        sup = svc.cfg.supervisor
        failed = svc.control.failure()
        if failed is not None:  # the control side's own line, with its detection time
            self.fail(*failed)
            return
        by_signal = svc.control.stopped_by_signal()
        if by_signal:
            self.request_stop(by_signal)
            return
        parts = [("optimizer", lambda: svc.worker.health(now), Exit.OPTIMIZER),
                 ("camera", lambda: svc.cam_thread.health(now), Exit.CAMERA),
                 ("frame loop", lambda: svc.frames.health(now, sup.frames_s), Exit.LOOP),
                 ("control loop", lambda: svc.control.health(now, sup.control_s), Exit.LOOP)]
        if svc.stage is not None:
            parts.append(("telemetry", lambda: svc.stage.health(now), Exit.LOOP))
        for name, health, code in parts:
            why = health()
            if why is not None:
                # detected at ``now``, the time the part was judged at: a control side's health()
                # has already told it to stop (or stopped the arm), and its zero may come first
                self.fail(code, f"{name} failed: {why}; stopping the arm", detected_s=now)
                return
