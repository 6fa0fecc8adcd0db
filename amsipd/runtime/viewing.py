"""The viewing stage: the live Foxglove view, the daemon's MCAP file and the ROS 2 topics, fed
by the frame loop through a latest-value slot (:meth:`offer`, the same rule as
:class:`amsipd.runtime.telemetry.TelemetryStage`) into a thread of their own. The Foxglove view
and the MCAP writer run in a child process (:mod:`amsipd.viz.viewer_process`): this thread
only stamps the payloads, pickles the frame's arrays and sends them without blocking (a full
socket drops the frame: ``send_dropped``), encodes the camera's JPEG (OpenCV, the GIL released)
and publishes ROS 2 on the daemon's own Zenoh session.

- Never the control thread, never the frame loop's time: the frame loop only drops the frame's
  view into the slot; a view that comes before the previous one was taken replaces it
  (``dropped`` counts them). The Foxglove server queues per viewer and drops the oldest message
  for a slow one: a slow viewer loses messages, never frames.
- Never raising into the daemon: every sink counts its errors and logs at most one line per
  10 s; an exception in this thread ends the stage with an error line, and the arm goes on (the
  viewing is not a safety function, so the supervisor does not stop the arm for it:
  docs/viewing.md, "Where it runs").
  The MCAP file on a full disk stops with one line (the viewer process says so once, this thread
  logs it, ``output_failures`` keeps it: the run exits 1 at its end); the live view goes on.
- Timing: ``stats[stage]`` per call in the daemon: ``payloads`` (the JSON payloads, stamped as
  the Zenoh telemetry stamps them), ``send`` (pickle and send a frame), ``jpeg`` (downscale and
  encode the camera's frame), ``ros2`` (CDR, attachment, put); ``child_times[stage]`` in the
  child, after :meth:`close`: ``arrays`` (both arms, the points and their bands), ``build``
  (the Foxglove messages), ``live`` and ``mcap`` (logging to each), ``image``.
"""

from __future__ import annotations

import logging
import pickle
import socket
import subprocess
import sys
import threading
import time
from typing import Any, Callable

import numpy as np

from ..core.kinematics import hand
from ..core.model import ArmModel, SceneModel
from ..errors import AmsipError
from ..schema.daemon import DaemonConfig
from ..viz.foxglove_view import LogQueue, encode_jpeg
from ..viz.mcap import output_stopped
from ..viz.scene import viz_scene
from .payloads import FrameView, tcp_quaternion
from .realtime import sched_fifo
from .telemetry import Stamper
from .timing import CycleStats

log = logging.getLogger("amsipd.viewing")

STAGES = ("payloads", "send", "jpeg", "ros2")
CHILD_START_S = 60.0  # the child loads numpy, numba's cached kernels and the SDK
SOCKET_BUFFER = 4 << 20
SCENE_REFRESH_S = 1.0  # a changed workpiece or path is redrawn at most this often


class ViewerChild:
    """The viewer process, spawned ahead (it loads numpy, numba's cache and the SDK, a second or
    two, while the daemon starts its other parts): :class:`ViewingStage` then hands it its
    settings. ``close()`` ends one that was never handed over."""

    def __init__(self):
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        for sk in (parent, child):
            for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
                try:
                    sk.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER)
                except OSError:
                    pass
        self.sock = parent
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "amsipd.viz.viewer_process", "--fd", str(child.fileno())],
                pass_fds=(child.fileno(),))
        except OSError:
            parent.close()
            raise
        finally:
            child.close()

    def close(self) -> None:
        self.sock.close()  # its end of the socket reads EOF: it leaves; killed if it does not
        try:
            self.proc.wait(1.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(1.0)


class ViewingStage:
    """The viewing sinks of one daemon. ``build_payloads(view) -> {topic: payload}`` makes the
    JSON payloads (unstamped); ``session`` is the daemon's Zenoh session for ROS 2 (None: no
    ROS 2). Opening raises ConfigError/AmsipError, naming the part that failed."""

    def __init__(self, cfg: DaemonConfig, arm: ArmModel, scene: SceneModel,
                 build_payloads: Callable[[FrameView], dict], *, session: Any = None,
                 zid: str = "0", mcap_path: str | None = None, child: ViewerChild | None = None):
        t = cfg.telemetry
        self.arm, self.scene, self.build_payloads = arm, scene, build_payloads
        self.realtime = cfg.realtime
        self.image_every = t.foxglove.image_every_n_frames
        self.image_width = t.foxglove.image_width_px
        self.joint_names = [f"joint_{k + 1}" for k in range(arm.n)]
        self.stamper = Stamper(cfg.robot_id, zid=zid)
        self.stats = {k: CycleStats(8192) for k in STAGES}
        self.proc: subprocess.Popen | None = None
        self.sock: socket.socket | None = None
        self.port: int | None = None
        self.child_times: dict[str, list] = {}
        self.child_counters: dict = {}
        self.send_dropped = 0
        self.output_failures: list[str] = []  # the line of each output that stopped (run.mcap)
        self.ros2 = None
        self._view = None
        self._wake = threading.Event()
        self.taken = self.dropped = 0
        self.paused = False  # the frame loop offers nothing while set (bench_viz_daemon's A/B)
        self.error: str | None = None
        self._viz = viz_scene(scene)
        self._scene_key = (scene.workpiece.version, 0)
        self._scene_t = -float("inf")
        self._image_seq = -1
        self.log_queue = LogQueue()
        self._handler_on = False
        mcap_path = mcap_path if mcap_path is not None else t.mcap.path
        try:
            if t.foxglove.enabled or mcap_path is not None:
                self._start_child(cfg, mcap_path, child)
                logging.getLogger("amsipd").addHandler(self.log_queue)
                self._handler_on = True
            if t.ros2.enabled:  # its backend, the arm's joint names, Paths as jobs
                from ..ros2.stage import open_stage

                self.ros2 = open_stage(cfg, arm, session)
        except Exception:
            self.close()
            raise

    def _start_child(self, cfg: DaemonConfig, mcap_path: str | None,
                     child: ViewerChild | None) -> None:
        t = cfg.telemetry
        child = child if child is not None else ViewerChild()
        self.proc, self.sock = child.proc, child.sock
        parent = child.sock
        settings = {"scene": cfg.scene, "joint_names": self.joint_names, "viz": self._viz,
                    "listen": t.foxglove.listen if t.foxglove.enabled else None,
                    "mcap_path": mcap_path, "compression": t.mcap.compression,
                    "name": f"amsipd {cfg.robot_id}", "backlog": t.foxglove.backlog}
        parent.settimeout(CHILD_START_S)
        try:
            parent.send(pickle.dumps(("start", settings)))
            reply = pickle.loads(parent.recv(1 << 16) or pickle.dumps(("error", "it exited")))
        except (OSError, socket.timeout) as e:
            reply = ("error", f"no answer in {CHILD_START_S:g} s ({e})")
        if reply[0] != "ready":
            raise AmsipError(f"foxglove: the viewer process did not start: {reply[1]} "
                             f"(telemetry.foxglove.listen {t.foxglove.listen}, mcap {mcap_path})")
        self.port = reply[1]
        parent.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self.sock is not None or self.ros2 is not None

    def warm(self, q: np.ndarray) -> None:
        """Call the kinematics kernel this thread uses once (before the loops run); never
        raises (a failure is logged, and the stage's own thread meets it again)."""
        try:
            hand(self.arm, q)
            tcp_quaternion(self.arm, q)
        except Exception as e:
            log.warning("viewing: warm-up failed: %s: %s", type(e).__name__, e)

    # -- the frame loop's side ---------------------------------------------------------------
    def offer(self, view: FrameView) -> None:
        """The frame's view into the slot (a dict store and an Event.set: never blocks)."""
        if self._view is not None:
            self.dropped += 1
        self._view = view
        self._wake.set()

    def wake(self) -> None:
        self._wake.set()

    # -- the stage's thread -------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        # SCHED_FIFO below the frame loop (where permitted): a thread of the normal scheduler
        # that holds the GIL can be taken off the CPU by any other process, and the control
        # thread then waits for the GIL until it is back (bench/bench_viz_daemon.py)
        sched_fifo(self.realtime, "viewing", below=2)
        try:
            while not stop.is_set():
                self._wake.wait(0.1)
                self._wake.clear()
                view, self._view = self._view, None
                if view is not None:
                    self.taken += 1
                    self.step(view)
                self._from_child()
        except Exception as e:  # the viewing ends; the arm goes on
            self.error = f"{type(e).__name__}: {e}"
            log.error("viewing stopped: %s (the arm goes on; Foxglove, MCAP and ROS 2 are "
                      "off until a restart)", self.error)

    def step(self, v: FrameView) -> None:
        clock = time.perf_counter
        s, res = v.sample, v.result
        now_ns = time.time_ns()
        if self.sock is not None:
            t0 = clock()
            self._refresh_scene(v)
            payloads = {k: self.stamper.stamp(k, p) for k, p in self.build_payloads(v).items()}
            t1 = clock()
            arrays = {"q": s.q, "qdot": s.qdot, "command": s.command, "t": s.t_path,
                      "q_target": None if res is None else res.q_target}
            self._send(("frame", arrays, payloads, now_ns))
            records = self.log_queue.records
            if records:
                lines = []
                while records:
                    r = records.popleft()
                    lines.append((r.created, r.levelno, r.name, r.getMessage(), r.pathname,
                                  r.lineno))
                self._send(("log", lines))
            self.stats["payloads"].add(t1 - t0, 0.0)
            self.stats["send"].add(clock() - t1, 0.0)
            p = v.perception
            if p is not None and p.frame is not None and p.frame.image is not None and \
                    p.seq != self._image_seq and self.taken % self.image_every == 0:
                self._image_seq = p.seq
                t3 = clock()
                jpeg, scale = encode_jpeg(p.frame.image, self.image_width)
                self._send(("image", jpeg, tuple(np.asarray(pl, np.float32) for pl in
                                                 p.polylines_px), scale, now_ns))
                self.stats["jpeg"].add(clock() - t3, 0.0)
        if self.ros2 is not None:
            t4 = clock()
            self.ros2.publish(s.q, s.qdot, hand(self.arm, s.q), tcp_quaternion(self.arm, s.q),
                              stamp_ns=now_ns, job=v.job)
            self.stats["ros2"].add(clock() - t4, 0.0)

    def _send(self, msg) -> None:
        """One message to the viewer process; a full socket drops it (never blocks)."""
        try:
            self.sock.send(pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))
        except BlockingIOError:
            self.send_dropped += 1
        except OSError as e:  # the child is gone: the view ends, the arm goes on
            log.error("viewing: the viewer process is gone (%s, exit code %s): Foxglove and MCAP "
                      "are off until a restart", e, None if self.proc is None else self.proc.poll())
            self.sock.close()
            self.sock = None

    def _from_child(self) -> None:
        """What the viewer process said (never waits): an output that stopped."""
        while self.sock is not None:
            try:
                data = self.sock.recv(1 << 16)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # gone: the next _send says so
            if not data:
                return
            self._child_message(pickle.loads(data))

    def _child_message(self, msg) -> None:
        if msg[0] == "output_failed":
            path, strerror, errno_, t_fail_s = msg[1:5]
            line = output_stopped(path, OSError(errno_, strerror), "the MCAP recording", t_fail_s)
            self.output_failures.append(line)
            log.error("%s", line)

    def _refresh_scene(self, v: FrameView) -> None:
        """A new workpiece or path is redrawn, at most every SCENE_REFRESH_S (an object map
        changes with every frame; drawing its bands takes milliseconds)."""
        wp = v.workpiece
        key = (wp.version if wp is not None else self._scene_key[0], v.path_version)
        if key == self._scene_key:
            return
        now = time.monotonic()
        if now - self._scene_t < SCENE_REFRESH_S:
            return
        self._scene_key, self._scene_t = key, now
        self._viz = viz_scene(self.scene, wp, v.path)
        self._send(("scene", self._viz, v.path))

    def summary(self) -> dict:
        return {k: st.summary() for k, st in self.stats.items() if st.n}

    def close(self) -> None:
        """ROS 2 undeclared (the session stays open); the viewer process told to stop (it stops
        the server and finishes the file), waited for a bounded time, killed past it."""
        if self._handler_on:
            logging.getLogger("amsipd").removeHandler(self.log_queue)
            self._handler_on = False
        if self.ros2 is not None:
            try:
                self.ros2.close()
            except Exception as e:
                log.warning("viewing: closing ROS 2: %s", e)
        sock, self.sock = self.sock, None
        if sock is not None:
            try:
                sock.settimeout(3.0)
                sock.send(pickle.dumps(("stop",)))
                while True:
                    data = sock.recv(64 << 20)
                    if not data:
                        break
                    msg = pickle.loads(data)
                    if msg[0] == "stats":
                        self.child_times, self.child_counters = msg[1], msg[2]
                        break
                    self._child_message(msg)
            except (OSError, socket.timeout, pickle.UnpicklingError) as e:
                log.warning("viewing: the viewer process did not report: %s", e)
            finally:
                sock.close()
        if self.proc is not None:
            try:
                self.proc.wait(3.0)
            except subprocess.TimeoutExpired:
                log.warning("viewing: the viewer process did not exit in 3 s: killed")
                self.proc.kill()
                self.proc.wait(1.0)
            self.proc = None
