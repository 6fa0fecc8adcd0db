"""The daemon's shutdown: end the loops (the control loop's last act is the zero command), then
shut every part down, each step bounded in time (:func:`bounded`): a part that hangs in its
shutdown is logged and left behind, never waited for. Should the control loop not have stopped
the arm (it died or hangs), its worker stops it, with an error line.
"""

from __future__ import annotations

import logging
import threading
import time

log = logging.getLogger("amsipd")

JOIN_S = 0.3  # how long the daemon's threads may take, together, to end after a stop (s)
SHUTDOWN_S = 0.5  # how long each part's shutdown may take (s); the optimizer's is bounded itself
KILL_WAIT_S = 1.0  # how long a SIGKILLed optimizer process may take to go (s)
VIEWING_STOP_S = 1.5  # how long the viewer process may take to finish its MCAP file (s)


def bounded(what: str, fn, timeout_s: float) -> None:
    """Run ``fn`` in a thread of its own and wait at most ``timeout_s``: a part that hangs in its
    shutdown is logged and left behind (a daemon thread), never waited for."""
    def run():
        try:
            fn()
        except Exception as e:  # logged, never raised: the other parts still get shut down
            log.error("%s: %s: %s", what, type(e).__name__, e)

    t = threading.Thread(target=run, name=what, daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        log.error("%s did not finish within %.1f s: left behind", what, timeout_s)


def stop_everything(svc) -> list[str]:
    """Stop the parts of ``svc`` (its ``control``, ``camera``, threads, ``worker``, viewing and
    telemetry) in order; the names of the threads still running after it (a camera thread
    inside a device read that does not return: the process must then leave without Python's
    finalization, which would free the device under the read)."""
    svc.stop_event.set()
    control = svc.control
    if control is not None:  # first: zero velocity at the control loop's next cycle
        control.request_stop()
    svc.notify.stopping()
    if svc.stage is not None:
        svc.stage.wake()
    if svc.viewing is not None:
        svc.viewing.wake()
    if svc.camera is not None:  # a grab() that hangs returns once the camera is stopped
        bounded("camera stop", svc.camera.stop, SHUTDOWN_S)
    t_end = time.monotonic() + JOIN_S
    for t in svc.threads.values():
        t.join(max(0.0, t_end - time.monotonic()))
    log.debug("stop: threads joined %.3f s after the stop", time.monotonic() - t_end + JOIN_S)
    left = [name for name, t in svc.threads.items() if t.is_alive()]
    if "camera" in left and svc.camera is not None and svc.camera.grabbing:
        log.error("camera %s: its thread is still inside grab() after the stop; the device is "
                  "released by that thread when the read returns, never under it",
                  svc.cfg.camera.name)
    if control is not None:
        control.wait_stopped(JOIN_S)
        t = time.monotonic()
        bounded("control shutdown", control.stop, control.shutdown_s)
        log.debug("stop: control shut down in %.3f s", time.monotonic() - t)
        left += control.threads_left()
    # the optimizer process gets SHUTDOWN_S to leave, then SIGKILL and up to KILL_WAIT_S to go:
    # waiting less would log it "left behind" while it is being killed. The viewing before the
    # telemetry: its ROS 2 node lives on the telemetry's session; its viewer process finishes
    # run.mcap (VIEWING_STOP_S; past it, the process finishes it alone when our socket closes)
    for name, part, how, limit_s in (("optimizer", svc.worker, "stop", SHUTDOWN_S + KILL_WAIT_S + 0.2),
                                     ("viewer process", svc.viewer_child, "close", 2.5),
                                     ("viewing", svc.viewing, "close", VIEWING_STOP_S),
                                     ("telemetry", svc.telemetry, "close", SHUTDOWN_S)):
        if part is not None:
            t = time.monotonic()
            bounded(f"{name} shutdown", getattr(part, how), limit_s)
            log.debug("stop: %s shut down in %.3f s", name, time.monotonic() - t)
    if svc.results is not None:
        svc.results.close()
    log.info("stopped: %s", svc.summary_line())
    svc.notify.close()
    return left
