"""The daemon's child processes (the optimizer's, the control loop's), both sides.

The parent's side is :class:`Child`: it starts ``python -m MODULE`` with the file descriptors
the child needs (a shared memory region, :mod:`amsipd.runtime.shm`) and a pipe whose read end is
the child's. A byte on the pipe wakes the child; the pipe's end of file (the parent closed it or
is gone) is the child's lifeline. :meth:`Child.stop` waits a bounded time for the child to leave,
then kills it (at once when it is SIGSTOPped: it cannot leave by itself), and says which way it
ended (:func:`exit_text`).

The child's side: :func:`die_with_parent` (the kernel's signal when the parent dies, and an exit
now if it already has), :func:`child_logging`, :class:`StopFlag` (a stop a signal handler may
set) and :func:`leave` (the exit without the interpreter's finalization). Values go on the
command line as ``--name=value`` (:func:`argv`): a value that starts with "-" (a start shape
whose first angle is negative) would otherwise be read as an option.

This module knows nothing of what the children compute: it imports the standard library only.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import time

log = logging.getLogger("amsipd")


def exit_text(code: int) -> str:
    """How a process ended, from its return code: "exit code 3", "killed by SIGKILL"."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def is_stopped(pid: int) -> bool:
    """The process is stopped (SIGSTOP, a debugger): state T or t in /proc."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except OSError:
        return False


def argv(**values) -> list[str]:
    """``--name=value`` for each keyword (underscores become dashes)."""
    return [f"--{k.replace('_', '-')}={v}" for k, v in values.items()]


def parse_args(prog: str, argv_: list[str], text: tuple[str, ...], ints: tuple[str, ...]):
    """The child's arguments: ``text`` and ``ints`` the option names (``--name``), all required."""
    ap = argparse.ArgumentParser(prog=prog)
    for name in text:
        ap.add_argument(name, required=True)
    for name in ints:
        ap.add_argument(name, type=int, required=True)
    return ap.parse_args(argv_)


class Child:
    """A child process ``python -m module``, seen from the parent. ``what`` names it in lines
    ("the control process")."""

    def __init__(self, what: str, module: str):
        self.what, self.module = what, module
        self.proc: subprocess.Popen | None = None
        self.t_spawn_s: float | None = None  # monotonic time of the spawn
        self._lifeline: int | None = None  # the write end of the pipe
        self._read_end: int | None = None  # the child's end, until it is started

    def lifeline_fd(self) -> int:
        """A new pipe: its read end's number, for the child's arguments (closed here once the
        child is started), its write end kept here. Call before :meth:`start`."""
        r, self._lifeline = os.pipe2(os.O_CLOEXEC)
        os.set_blocking(self._lifeline, False)
        self._read_end = r
        return r

    def start(self, args: list[str], pass_fds: tuple[int, ...] = ()) -> None:
        """Start ``python -m module args``, passing ``pass_fds`` and the lifeline's read end.
        Raises OSError when the process could not be started."""
        r = self._read_end
        fds = tuple(pass_fds) + (() if r is None else (r,))
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", self.module, *args], pass_fds=fds,
                                         stdin=subprocess.DEVNULL)
        finally:
            if r is not None:
                os.close(r)
                self._read_end = None
        self.t_spawn_s = time.monotonic()

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def wake(self) -> None:
        """One byte on the lifeline; never waits (a full pipe: the child lags and takes the
        newest when it comes back; a closed one: :meth:`ended` says so)."""
        if self._lifeline is not None:
            try:
                os.write(self._lifeline, b"\0")
            except (BlockingIOError, OSError):
                pass

    def close_lifeline(self) -> None:
        """End of file for the child: it leaves (idempotent)."""
        if self._lifeline is not None:
            os.close(self._lifeline)
            self._lifeline = None

    def ended(self) -> str | None:
        """None while the child runs (or before it was started); else how it ended."""
        code = None if self.proc is None else self.proc.poll()
        return None if code is None else exit_text(code)

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stopped(self) -> bool:
        """SIGSTOPped (it can neither cycle nor leave)."""
        return self.running() and is_stopped(self.proc.pid)

    def kill(self, wait_s: float | None = None) -> None:
        """SIGKILL, and wait up to ``wait_s`` for it to go (None: no wait)."""
        if not self.running():
            return
        self.proc.kill()
        if wait_s is None:
            return
        try:
            self.proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            log.error("%s (pid %d) survived SIGKILL for %.1f s", self.what, self.proc.pid, wait_s)

    def stop(self, timeout_s: float, kill_wait_s: float = 1.0) -> None:
        """Wait up to ``timeout_s`` for the child to leave (it has been told), then SIGKILL it
        and wait up to ``kill_wait_s``; a SIGSTOPped child is killed at once. The lifeline is
        closed last."""
        if self.running():
            try:
                if is_stopped(self.proc.pid):
                    raise subprocess.TimeoutExpired(self.proc.args, 0)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                log.warning("%s did not leave (stopped, or not within %.1f s): killing it",
                            self.what, timeout_s)
                self.kill(kill_wait_s)
        self.close_lifeline()


# --------------------------------------------------------------------------- the child's side


def die_with_parent(parent_pid: int, sig: int) -> None:
    """Ask the kernel for ``sig`` when the parent dies (Linux ``PR_SET_PDEATHSIG``), and leave
    now if it already has."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, sig, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(0)


def child_logging(name: str) -> None:
    """The child's lines on its standard error, marked ``name`` (the daemon's journal)."""
    logging.basicConfig(stream=sys.stderr, level=logging.INFO,
                        format=f"%(asctime)s %(levelname)s {name}: %(message)s")


def leave(code: int) -> None:
    """End the child with ``code`` without the interpreter's finalization: tearing numba,
    llvmlite and scipy down can take longer than the parent's bound on a loaded machine, which
    would then kill a child that was leaving by itself."""
    logging.shutdown()
    sys.stderr.flush()
    os._exit(code)


class StopFlag:
    """A stop flag that a signal handler may set: ``threading.Event.set`` takes a lock, and a
    handler that runs while the same thread is inside it deadlocks (a SIGTERM to the group and
    the kernel's parent-death signal in a row can do that). Readers poll it."""

    def __init__(self):
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout_s: float) -> bool:
        if not self._set:
            time.sleep(timeout_s)
        return self._set
