"""The operating-system side of real time: the GIL switch interval, mlockall, SCHED_FIFO for a
loop thread, a tight timer slack, and a garbage collector that never runs a full collection while
the loops run. Each step that is not permitted logs a clear warning and the daemon runs on."""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import sys

from ..schema.daemon import RealtimeSection

log = logging.getLogger("amsipd")

GC_GEN2_NEVER = 1_000_000_000  # generation-1 collections before a full one: in effect never
PR_SET_TIMERSLACK = 29
MCL_CURRENT_FUTURE = 3


def apply_process_settings(rt: RealtimeSection) -> None:
    """Switch interval and, where configured, mlockall (for the whole process)."""
    sys.setswitchinterval(rt.switch_interval_s)
    if rt.mlockall:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT_FUTURE) != 0:
            log.warning("mlockall failed (%s): memory stays pageable; raise LimitMEMLOCK or set "
                        "realtime.mlockall: false", os.strerror(ctypes.get_errno()))


def sched_fifo(rt: RealtimeSection, which: str, below: int = 0) -> None:
    """SCHED_FIFO for the calling thread (the control thread at the configured priority, the
    frame loop one below) where permitted; a clear warning where not."""
    prio = rt.sched_fifo_priority - below
    if rt.sched_fifo_priority <= 0 or prio <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        log.info("%s thread runs SCHED_FIFO priority %d", which, prio)
    except (PermissionError, OSError) as e:
        log.warning("SCHED_FIFO priority %d not permitted for the %s thread (%s): it runs under "
                    "the normal scheduler; grant LimitRTPRIO or CAP_SYS_NICE", prio, which, e)


def tight_timer_slack() -> bool:
    """Ask Linux for a 1 us timer slack on the calling thread (default 50 us): sleeps end closer
    to their deadline. Returns False where prctl is not available."""
    try:
        return ctypes.CDLL(None).prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def freeze_garbage_collector() -> None:
    """One full collection now, the start-up objects out of the collector's view, and no full
    collection from now on: a generation-2 collection of the daemon's heap holds the GIL for tens
    of milliseconds, longer than a control period; the young generations still run."""
    gc.collect()
    gc.freeze()
    g0, g1, _ = gc.get_threshold()
    gc.set_threshold(g0, g1, GC_GEN2_NEVER)
