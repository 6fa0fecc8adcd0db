"""``amsipd record``: a daemon's telemetry to JSON lines and/or MCAP (``--out`` ending in
``.mcap``; repeatable, every file gets the same samples).

The MCAP file has the Foxglove view's channels (:mod:`amsipd.schema.viz`) made from the Zenoh
telemetry: the JSON channels carry each payload as it arrived; every ``state`` sample also gives
a ``SceneUpdate`` (both arms, the object and its bands, path, targets, points) and the two
``JointStates``, drawn with the arm and scene of the daemon's effective configuration (its
config queryable). The scene is the scene file's: an object map the daemon's camera built is not
in the telemetry (the daemon's own ``run.mcap`` has it, and the camera image and log lines).
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import TextIO

from ..errors import AmsipError
from ..runtime.records import GuardedFile, close_dropping, output_stopped
from ..schema.network import DEFAULT_ENDPOINT
from ..schema.telemetry import topic_of
from hal.text import foreign

from .session import Follower, Rates, alive_of, follower, query_config, subscription, until_stopped

log = logging.getLogger("amsipd.record")


GOES_ON = "the other outputs go on and amsipd record exits 1 at its end"


class JsonlSink:
    """``{"key", "received_t", "payload"}`` per line. A write that fails (a full disk) stops
    this file with one line (``failed``); the recording goes on in the others."""

    def __init__(self, out: Path):
        self.out = out
        self.fh = open(out, "w", encoding="utf-8")
        self.failed: str | None = None

    def write(self, k: str, rt: float, payload: dict) -> None:
        if self.fh is not None:
            self._do(self.fh.write, json.dumps({"key": k, "received_t": rt, "payload": payload},
                                               separators=(",", ":")) + "\n")

    def flush(self) -> None:
        if self.fh is not None:
            self._do(self.fh.flush)

    def close(self) -> None:
        if self.fh is not None:
            fh, self.fh = self.fh, None
            try:
                fh.close()
            except OSError as e:
                self._stop(e, fh)

    def _do(self, fn, *a) -> None:
        try:
            fn(*a)
        except OSError as e:
            fh, self.fh = self.fh, None
            self._stop(e, fh)

    def _stop(self, e: OSError, fh) -> None:
        self.failed = output_stopped(self.out, e, "the JSON lines recording", goes_on=GOES_ON)
        log.error("%s", self.failed)
        close_dropping(fh)


class McapSink:
    """The Foxglove channels from the telemetry (lz4 chunks or none). ``config`` gives the
    daemon's effective configuration (called once, at the first sample), for the arm and
    scene; without one only the JSON channels are written."""

    def __init__(self, out: Path, compression: str = "lz4"):
        self.out, self.compression = out, compression
        self.view = None
        self.world = None
        self.q_target = None
        self.frames = 0
        self.failed: str | None = None  # the file stopped (a full disk): one line, no more writes
        self.file = None
        self.open_view(None)

    def open_view(self, world) -> None:
        from ..runtime.foxglove_view import FoxgloveView, viz_scene

        if world is None:
            # JSON channels first; the scene and joints once the configuration is known; the file
            # is ours (GuardedFile), so that a full disk stops it with one line, not one a message
            self.file = GuardedFile(self.out)
            self.view = FoxgloveView([], _placeholder_scene(), listen=None, mcap_path=self.file,
                                     mcap_compression=self.compression, allow_overwrite=True)
            return
        self.world = world
        self.view.msgs.joint_names = [f"joint_{k + 1}" for k in range(world.arm.n)]
        self.view.set_scene(viz_scene(world.scene))

    def write(self, k: str, rt: float, payload: dict) -> None:
        if alive_of(k) is not None or self.failed is not None:
            return
        self._write(k, rt, payload)
        self._check()

    def _check(self) -> None:
        e = self.file.failure
        if e is not None and self.failed is None:
            self.view.outputs = []  # nothing more goes to the file
            self.failed = output_stopped(self.out, e, "the MCAP recording", e.t_fail_s, GOES_ON)
            log.error("%s", self.failed)

    def _write(self, k: str, rt: float, payload: dict) -> None:
        topic = topic_of(k)[1]
        now = int(round(rt * 1e9))
        if topic == "optimizer" and isinstance(payload.get("q_target"), list):
            self.q_target = payload["q_target"]
        if topic == "state" and self.world is not None:
            self._frame(payload, now)
        self.view.log_json(topic, payload, now)

    def _frame(self, p: dict, now_ns: int) -> None:
        import numpy as np

        from ..runtime.foxglove_view import viz_frame

        arm, scene = self.world.arm, self.world.scene
        try:
            q = np.asarray(p["q"], float)
            qdot = np.asarray(p.get("qdot", np.zeros(arm.n)), float)
            cmd = np.asarray(p.get("command", np.zeros(arm.n)), float)
            if q.shape != (arm.n,) or qdot.shape != q.shape or cmd.shape != q.shape:
                return
            qt = None if self.q_target is None or len(self.q_target) != arm.n else \
                np.asarray(self.q_target, float)
            frame = viz_frame(arm, scene, q, qdot, cmd, float(p["t"]), q_target=qt,
                              viz=self.view.scene)
        except (KeyError, TypeError, ValueError):
            return
        self.view.log_frame(frame, None, log_time_ns=now_ns)
        self.frames += 1

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.view.close()
        self.file.close()
        self._check()


def _placeholder_scene():
    import numpy as np

    from ..runtime.foxglove_view import VizScene

    return VizScene(path_m=np.zeros((2, 2)), dh_m=0.1, nk=1, polygon_m=np.array(
        [[0.0, 0.0], [1e-3, 0.0], [0.0, 1e-3]]))


def _world_of(session, robot: str, zid: str):
    """The world (arm, scene) of the daemon ``zid`` of ``robot`` from its config queryable."""
    from ..core.world import load_world

    _, conf = query_config(session, robot, zid)
    return load_world(conf["daemon"]["scene"])


def record(connect: str = DEFAULT_ENDPOINT, robot: str = "*", out=Path("telemetry.jsonl"),
           duration_s: float | None = None, stop_event: threading.Event | None = None, *,
           mode: str = "client", progress: TextIO | None = None, zid: str | None = None,
           compression: str = "lz4", failures: list | None = None) -> int:
    """Write the samples of one daemon per robot under ``amsip/<robot>/**`` (and its liveliness
    changes, payload ``{"alive": bool}``) to ``out`` as JSON lines ``{"key", "received_t",
    "payload"}`` until ``duration_s`` passes, ``stop_event`` is set or Ctrl-C; returns the number
    of lines written. The daemon followed is the one with Zenoh id ``zid``, or the one whose
    config queryable answers (:func:`~.session.follower`: ConfigError before any file is made
    when several answer for a robot); what others publish there is counted and reported, not
    written. A progress line (count, rate per topic) goes to stderr (or ``progress``) every
    second when that is a terminal.

    ``out`` is a path or a list of paths: one ending in ``.mcap`` gets MCAP (``compression``
    "lz4" or "none"), any other JSON lines; each gets every sample. A file that stops (a full
    disk) is one line; the others go on; its line is appended to ``failures``."""
    outs = [Path(o) for o in (out if isinstance(out, (list, tuple)) else [out])]
    progress = sys.stderr if progress is None else progress
    with subscription(connect, robot, mode) as col:
        # which daemon, before a file is made: several answering is a ConfigError
        follow = follower(col.session, robot, zid)
        return _record(col, follow, outs, duration_s, stop_event, progress, compression, failures)


def _record(col, follow: Follower, outs: list[Path], duration_s, stop_event, progress,
            compression: str, failures: list | None) -> int:
    """:func:`record`'s body once the session is open and the daemon chosen."""
    out = outs[0]
    show = bool(getattr(progress, "isatty", lambda: False)())
    sinks: list = []
    try:
        for o in outs:
            o.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(McapSink(o, compression) if o.suffix == ".mcap" else JsonlSink(o))
    except OSError as e:
        for sk in sinks:
            sk.close()
        raise AmsipError(f"{o}: cannot write the recording: {e.strerror}") from None
    except AmsipError:
        for sk in sinks:
            sk.close()
        raise
    mcaps = [sk for sk in sinks if isinstance(sk, McapSink)]
    n = 0
    rates = Rates()

    def write_pending(col) -> None:
        nonlocal n
        for k, rt, payload in col.drain():
            if not follow.accept(k, payload):
                continue
            if mcaps and mcaps[0].world is None and follow.zids:
                _configure(col, k)
            for sk in sinks:
                sk.write(k, rt, payload)
            n += 1
            if show and alive_of(k) is None:
                rates.add(topic_of(k)[1], rt)

    asked: set = set()

    def _configure(col, k: str) -> None:
        robot_id = topic_of(k)[0] if alive_of(k) is None else alive_of(k)[0]
        if robot_id in asked or robot_id not in follow.zids:
            return
        asked.add(robot_id)
        try:
            world = _world_of(col.session, robot_id, follow.zids[robot_id])
        except Exception as e:  # the JSON channels are still written
            progress.write(f"amsipd record: no scene in the MCAP file: the daemon's configuration "
                           f"could not be had ({foreign(e)})\n")
            return
        for sk in mcaps:
            sk.open_view(world)

    try:
        last_flush = last_progress = time.monotonic()
        for now in until_stopped(duration_s, stop_event, 0.02):
            write_pending(col)
            if now - last_flush >= 0.5:
                for sk in sinks:
                    sk.flush()
                last_flush = now
            if show and now - last_progress >= 1.0:
                r = rates.rates(time.time())
                per = "  ".join(f"{t} {v:.1f} Hz" for t, v in sorted(r.items()))
                progress.write(f"\rrecorded {n} samples  {per}\x1b[K")
                progress.flush()
                last_progress = now
        write_pending(col)  # what arrived before the undeclare
    finally:
        for sk in sinks:
            sk.close()
        if failures is not None:
            failures += [sk.failed for sk in sinks if sk.failed is not None]
        if show:
            progress.write(f"\rrecorded {n} samples to {out}\x1b[K\n")
        if follow.note():
            progress.write(f"amsipd record: {follow.note()}\n")
        progress.flush()
    return n
