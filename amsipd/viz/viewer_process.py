"""The Foxglove view in a process of its own: ``python -m amsipd.viz.viewer_process --fd N``
(started by :class:`amsipd.runtime.viewing.ViewingStage`, never by hand).

Why a process: building a ``SceneUpdate`` in Python takes about a millisecond of the GIL per
frame, and a control thread that wakes while another thread holds the GIL waits for it
(bench/bench_viz_daemon.py measured +0.1 to +0.7 ms on the control thread's lateness p99 with
the view in a thread). Here the daemon's side is a pickle and a non-blocking ``send`` per frame.

The link is one ``AF_UNIX`` ``SOCK_SEQPACKET`` socket (whole messages, no framing, no shared
memory left in /dev/shm): the parent sends pickled tuples

    ("start", settings)                -> the child answers ("ready", port) or ("error", text)
    ("scene", VizScene)                   a new workpiece or path
    ("frame", arrays, payloads, t_ns)     one frame (:func:`viz_frame`'s inputs and the JSON)
    ("image", jpeg, polylines, scale, t_ns)
    ("log", [(created, levelno, name, message, path, line), ...])
    ("stop",)                          -> ("stats", {stage: [seconds, ...]}, counters)

and the child exits on "stop" or when the parent's end closes (the daemon died). The child
sends ("output_failed", path, strerror, errno, t_fail_s) once when its MCAP file stops (a full
disk, :class:`amsipd.viz.mcap.GuardedFile`): the recording ends there, the live view
goes on, and the daemon logs the one line.
"""

from __future__ import annotations

import argparse
import collections
import logging
import os
import pickle
import signal
import socket
import sys
import time

import numpy as np

from hal.text import log_to_stderr

log = logging.getLogger("amsipd.viewer")
MAX_MESSAGE = 4 << 20
NICE = 10
TIMES_KEPT = 8192  # per stage, the newest: the timing record is a ring, not a list of every frame


def serve(sock: socket.socket) -> int:
    from ..core.world import load_world
    from .foxglove_view import FoxgloveView
    from .mcap import GuardedFile
    from .scene import viz_frame

    first = sock.recv(MAX_MESSAGE)
    if not first:  # spawned ahead, and the daemon's start-up failed before the settings came
        return 0
    kind, settings = pickle.loads(first)
    assert kind == "start"
    mcap = None
    try:
        world = load_world(settings["scene"])
        if settings["mcap_path"] is not None:  # ours, so that a full disk stops it quietly
            mcap = GuardedFile(settings["mcap_path"])
        view = FoxgloveView(settings["joint_names"], settings["viz"], listen=settings["listen"],
                            mcap_path=mcap, mcap_compression=settings["compression"],
                            name=settings["name"], backlog=settings["backlog"],
                            allow_overwrite=True)
        q = np.zeros(world.arm.n)
        viz_frame(world.arm, world.scene, q, q, q, 0.0, q_target=q, viz=settings["viz"])
    except Exception as e:
        sock.send(pickle.dumps(("error", f"{type(e).__name__}: {e}")))
        return 1
    sock.send(pickle.dumps(("ready", view.port)))
    arm, scene = world.arm, world.scene
    viz, path = settings["viz"], None
    times = {k: collections.deque(maxlen=TIMES_KEPT) for k in ("arrays", "build", "live", "mcap",
                                                               "image")}
    logger = logging.getLogger("amsipd.viewer.lines")
    logger.propagate = False
    logger.addHandler(view.log_queue)
    told = False  # the daemon was told the MCAP file stopped

    def mcap_stopped() -> bool:
        """Once the MCAP file failed: its output off the view (no message more goes to it), the
        daemon told once."""
        nonlocal told
        if told or mcap is None or mcap.failure is None:
            return told
        view.outputs = [o for o in view.outputs if o.name != "mcap"]
        e = mcap.failure
        try:
            sock.send(pickle.dumps(("output_failed", mcap.path, e.strerror, e.errno, e.t_fail_s)))
        except OSError:
            pass  # the daemon is gone
        told = True
        return told

    try:
        while True:
            data = sock.recv(MAX_MESSAGE)
            if not data:
                break  # the parent is gone
            msg = pickle.loads(data)
            kind = msg[0]
            if kind == "stop":
                break
            if kind == "scene":
                viz, path = msg[1], msg[2]
                view.set_scene(viz)
            elif kind == "frame":
                a, payloads, t_ns = msg[1], msg[2], msg[3]
                if not view.wants_frame():
                    view.skip(t_ns)
                    continue
                t0 = time.perf_counter()
                frame = viz_frame(arm, scene, a["q"], a["qdot"], a["command"], a["t"],
                                  a["q_target"], viz=viz, path=path)
                times["arrays"].append(time.perf_counter() - t0)
                view.log_frame(frame, payloads, log_time_ns=t_ns)
                for k in ("build", "live", "mcap"):
                    if k in view.counters.stage_s:
                        times[k].append(view.counters.stage_s[k])
            elif kind == "image":
                t0 = time.perf_counter()
                view.log_jpeg(msg[1], msg[2], msg[3], msg[4])
                times["image"].append(time.perf_counter() - t0)
            elif kind == "log":
                for created, levelno, name, message, pathname, lineno in msg[1]:
                    r = logging.LogRecord(name, levelno, pathname, lineno, message, None, None)
                    r.created = created
                    view.log_queue.emit(r)
            mcap_stopped()
    finally:
        view.close()  # the MCAP file finished first: a failure of its last writes is reported
        if mcap is not None:
            mcap.close()
            mcap_stopped()
        c = view.counters
        try:
            sock.send(pickle.dumps(("stats", {k: list(v) for k, v in times.items()}, {
                "frames": c.frames, "skipped": c.skipped, "images": c.images, "errors": c.errors,
                "log_lines": c.log_lines, "last_error": c.last_error})))
        except OSError:
            pass
    return 0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fd", type=int, required=True)
    args = ap.parse_args(argv)
    # a Ctrl-C or a stop for the whole process group (systemd's KillMode=mixed sends SIGTERM to
    # the main process only; a terminal's Ctrl-C reaches everyone): the daemon ends this process
    # with "stop", so that the MCAP file is finished; should the daemon die, the socket closes
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    # the daemon's stderr, one line per record like the daemon's own (what a Foxglove client
    # sends reaches the SDK's log lines: client_errors.ClientErrors); the SDK's INFO lines
    # (every client's connect and disconnect) stay out, as before
    log_to_stderr("INFO")
    logging.getLogger("foxglove").setLevel(logging.WARNING)
    try:
        # best effort: on a busy machine this process yields the CPU to the daemon's threads
        # (one of which may hold the daemon's GIL that the control thread waits for)
        os.nice(NICE)
    except OSError:
        pass
    sock = socket.socket(fileno=args.fd)
    try:
        return serve(sock)
    finally:
        sock.close()


if __name__ == "__main__":
    code = main(sys.argv[1:])
    # the server's threads may still be working through what a flooding client queued
    # (FoxgloveView.close waits for them a bounded time): end without waiting for them
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
