"""The Foxglove view: a live WebSocket server (``foxglove-sdk``) and/or an MCAP file with the
channels of :mod:`amsipd.schema.viz`, logged from one call per frame.

- :meth:`FoxgloveView.log_frame` builds the ``SceneUpdate`` (from :class:`.scene.VizScene` and
  :class:`.scene.VizFrame`) and the two ``JointStates``, logs them and the JSON payloads, and
  flushes the queued log lines; it never raises (errors are counted). The daemon calls it in its
  viewer process (:mod:`amsipd.viz.viewer_process`, fed by :mod:`amsipd.runtime.viewing`), never
  from the control thread; ``amsipd record`` calls it in its own process.
- A slow viewer loses data, not the daemon's time: each client has a bounded queue
  (``backlog``) from which the oldest data message is dropped when it is full.
- The MCAP writer uses lz4 chunks or none (zstd chunk writes stalled up to 3 ms; :mod:`.mcap`).
- What a client sends is foreign: the SDK's lines about it go through
  :data:`.client_errors.CLIENT_ERRORS` while a server runs.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import AmsipError, ConfigError
from ..schema import viz as V
from ..schema.network import loopback_hostport
from ..schema.telemetry import dumps
from .client_errors import CLIENT_ERRORS
from .mcap import MCAP_COMPRESSIONS, mcap_options
from .scene import VizFrame, VizScene, contour_segments, polygon_band_outlines

log = logging.getLogger("amsipd.foxglove")

DEFAULT_LISTEN = "127.0.0.1:8765"
ERROR_LOG_INTERVAL_S = 10.0
SERVER_STOP_S = 0.5  # close() waits this long for the server's stop


def _xyz(a) -> np.ndarray:
    """(..., 2 or 3) -> (..., 3), planar coordinates at z = 0."""
    a = np.asarray(a, float)
    if a.shape[-1] == 3:
        return a
    return np.concatenate([a, np.zeros(a.shape[:-1] + (1,))], axis=-1)



# -- Foxglove messages ---------------------------------------------------------------------------
ACTUAL_RGBA = (0.15, 0.45, 0.95, 1.0)
IMAGINARY_RGBA = (1.0, 0.55, 0.1, 0.55)
OBJECT_RGBA = (0.35, 0.35, 0.38, 0.9)
PATH_RGBA = (0.1, 0.7, 0.3, 1.0)
RD_T_RGBA = (0.1, 0.8, 0.3, 1.0)
RD_TSTAR_RGBA = (0.85, 0.2, 0.85, 1.0)
INSIDE_RGBA = (0.5, 0.0, 0.0, 1.0)
BEYOND_RGBA = (0.2, 0.75, 0.3, 1.0)
SURFACE_RGBA = (1.0, 0.2, 0.1, 1.0)
AXIS_RGBA = ((0.9, 0.1, 0.1, 1.0), (0.1, 0.75, 0.1, 1.0), (0.1, 0.3, 1.0, 1.0))  # x, y, z
TOOL_AXIS_FRACTION = 0.08  # the tool frame's axes: this fraction of the arm's length


def band_rgba(code: int, nk: int) -> tuple[float, float, float, float]:
    """Colour of a band code: dark red inside, red (u_1) to yellow (u_nk), green beyond."""
    if code <= 0:
        return INSIDE_RGBA
    if code > nk:
        return BEYOND_RGBA
    s = (code - 1) / max(nk - 1, 1)
    return (1.0, 0.15 + 0.75 * s, 0.1, 1.0)


class _Messages:
    """Builds the SceneUpdate entities and JointStates from numpy arrays (foxglove.messages)."""

    def __init__(self, joint_names: Sequence[str]):
        import foxglove.messages as M

        self.M = M
        self.joint_names = [str(j) for j in joint_names]
        self._colors: dict[tuple, Any] = {}
        self._identity = M.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        self._outlines: tuple = (None, [])

    def color(self, rgba) -> Any:
        c = self._colors.get(rgba)
        if c is None:
            c = self._colors[rgba] = self.M.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        return c

    def pose(self, p=(0.0, 0.0, 0.0)) -> Any:
        M = self.M
        return M.Pose(position=M.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                      orientation=self._identity)

    def points(self, a) -> list:
        P3 = self.M.Point3
        return [P3(x=x, y=y, z=z) for x, y, z in _xyz(a).tolist()]

    def spheres(self, centres, size_m: float, colors) -> list:
        M = self.M
        size = M.Vector3(x=size_m, y=size_m, z=size_m)
        return [M.SpherePrimitive(pose=self.pose(c), size=size, color=col)
                for c, col in zip(_xyz(centres).tolist(), colors)]

    def line(self, pts, rgba, thickness_m: float, kind: str = "LineStrip") -> Any:
        M = self.M
        return M.LinePrimitive(type=getattr(M.LinePrimitiveLineType, kind), pose=self.pose(),
                               thickness=thickness_m, points=self.points(pts),
                               color=self.color(rgba))

    def entity(self, entity_id: str, stamp, **prims) -> Any:
        return self.M.SceneEntity(timestamp=stamp, frame_id=V.WORLD_FRAME, id=entity_id, **prims)

    def arm(self, entity_id: str, frames_m, rgba, stamp) -> Any:
        return self.entity(entity_id, stamp, lines=[self.line(frames_m, rgba, 0.025)],
                           spheres=self.spheres(frames_m, 0.05, [self.color(rgba)] * len(frames_m)))

    def axes(self, entity_id: str, origin_m, rotation, length_m: float, alpha: float,
             stamp) -> Any:
        """A frame's x, y, z axes (red, green, blue) of ``length_m`` from ``origin_m`` along the
        columns of ``rotation`` (3, 3)."""
        o = _xyz(origin_m)
        R = np.asarray(rotation, float)
        lines = [self.line(np.stack([o, o + length_m * R[:, k]]), AXIS_RGBA[k][:3] + (alpha,),
                           0.006, "LineList") for k in range(3)]
        return self.entity(entity_id, stamp, lines=lines)

    def outlines(self, scene: VizScene) -> list:
        """The band outlines of a planar scene (a polygon's, or an object map's with the
        object's own outline first), computed once per scene."""
        if self._outlines[0] is not scene:
            if scene.polygon_m is not None:
                segs = polygon_band_outlines(scene.polygon_m, scene.dh_m, scene.nk)
            else:
                nx, ny = scene.sdf_m.shape
                x = scene.sdf_origin_m[0] + (np.arange(nx) + 0.5) * scene.sdf_h_m
                y = scene.sdf_origin_m[1] + (np.arange(ny) + 0.5) * scene.sdf_h_m
                segs = [contour_segments(x, y, scene.sdf_m, k * scene.dh_m)
                        for k in range(0, scene.nk + 1)]
            self._outlines = (scene, segs)
        return self._outlines[1]

    def static_entities(self, scene: VizScene, stamp) -> list:
        """The object with its bands and the desired path."""
        M = self.M
        if scene.sdf_m is not None:
            outline, *bands = self.outlines(scene)
            lines = [self.line(outline.reshape(-1, 2), OBJECT_RGBA, 0.012, "LineList")]
            for k, segs in enumerate(bands):
                rgba = band_rgba(k + 1, scene.nk)[:3] + (0.8,)
                lines.append(self.line(segs.reshape(-1, 2), rgba, 0.004, "LineList"))
            obj = self.entity("object", stamp, lines=lines)
        elif scene.polygon_m is not None:
            lines = [self.line(scene.polygon_m, OBJECT_RGBA, 0.012, "LineLoop")]
            for k, segs in enumerate(self.outlines(scene)):
                rgba = band_rgba(k + 1, scene.nk)[:3] + (0.8,)
                lines.append(self.line(segs.reshape(-1, 2), rgba, 0.004, "LineList"))
            obj = self.entity("object", stamp, lines=lines)
        else:
            cubes = []
            for lo, hi in np.asarray(scene.boxes_m, float).tolist():
                lo, hi = np.array(lo), np.array(hi)
                for k in range(scene.nk, -1, -1):  # the bands as boxes grown by k dh (outer bound)
                    rgba = OBJECT_RGBA if k == 0 else band_rgba(k, scene.nk)[:3] + (0.07,)
                    size = hi - lo + 2 * k * scene.dh_m
                    cubes.append(M.CubePrimitive(
                        pose=self.pose((lo + hi) / 2),
                        size=M.Vector3(x=size[0], y=size[1], z=size[2]), color=self.color(rgba)))
            obj = self.entity("object", stamp, cubes=cubes)
        path = self.entity("path", stamp, lines=[self.line(scene.path_m, PATH_RGBA, 0.006)])
        return [obj, path]

    def frame_entities(self, f: VizFrame, nk: int, stamp) -> list:
        """The actual and imaginary arms, r_d(t), r_d(t*), the specified points and the tool
        frame (the TCP's axes; the desired one's, fainter, at r_d(t) on a path with one)."""
        out = [self.arm("arm/actual", f.actual_frames_m, ACTUAL_RGBA, stamp)]
        if f.imaginary_frames_m is not None:
            out.append(self.arm("arm/imaginary", f.imaginary_frames_m, IMAGINARY_RGBA, stamp))
        targets = [f.rd_t_m] + ([] if f.rd_tstar_m is None else [f.rd_tstar_m])
        cols = [self.color(RD_T_RGBA), self.color(RD_TSTAR_RGBA)][:len(targets)]
        out.append(self.entity("targets", stamp, spheres=self.spheres(np.array(targets), 0.04, cols)))
        cols = [self.color(band_rgba(int(c), nk)) for c in np.asarray(f.point_bands).tolist()]
        out.append(self.entity("points", stamp, spheres=self.spheres(f.points_m, 0.025, cols)))
        if f.tcp_rotation is not None:  # the tool frame at the TCP, the desired one at r_d(t)
            fr = np.asarray(f.actual_frames_m, float)
            length = TOOL_AXIS_FRACTION * float(np.sum(np.linalg.norm(np.diff(fr, axis=0), axis=1)))
            out.append(self.axes("tool", fr[-1], f.tcp_rotation, length, 1.0, stamp))
            if f.rd_rotation is not None:
                out.append(self.axes("tool/desired", f.rd_t_m, f.rd_rotation, length, 0.45, stamp))
        return out

    def joint_states(self, stamp, position, velocity) -> Any:
        M = self.M
        pos = [None] * len(self.joint_names) if position is None else np.asarray(position).tolist()
        vel = np.asarray(velocity).tolist()
        return M.JointStates(timestamp=stamp, joints=[
            M.JointState(name=n, position=p, velocity=v)
            for n, p, v in zip(self.joint_names, pos, vel)])


# -- the view ------------------------------------------------------------------------------------
class LogQueue(logging.Handler):
    """A logging handler that only queues records (bounded; the oldest go first), so any thread
    may log; :meth:`FoxgloveView.log_frame` drains the queue onto the Log channel."""

    def __init__(self, maxlen: int = 256, level: int = logging.INFO):
        super().__init__(level)
        self.records: collections.deque = collections.deque(maxlen=maxlen)

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)




_LEVELS = {logging.DEBUG: "Debug", logging.INFO: "Info", logging.WARNING: "Warning",
           logging.ERROR: "Error", logging.CRITICAL: "Fatal"}


@dataclass
class ViewCounters:
    frames: int = 0
    skipped: int = 0  # frames not built: no viewer subscribed and no file
    images: int = 0
    errors: int = 0
    log_lines: int = 0
    last_error: str = ""
    stage_s: dict = field(default_factory=dict)  # last frame: build, live, mcap, image


class _Output:
    """One sink's context with every channel on it: the live server's or the MCAP file's (two
    contexts, so that each one's cost is measured on its own)."""

    def __init__(self, name: str):
        import foxglove
        from foxglove.channels import (CompressedImageChannel, ImageAnnotationsChannel,
                                       JointStatesChannel, LogChannel, SceneUpdateChannel)

        self.name = name
        self.context = ctx = foxglove.Context()
        self.scene = SceneUpdateChannel(V.SCENE, context=ctx)
        self.joints = JointStatesChannel(V.JOINT_STATES, context=ctx)
        self.command = JointStatesChannel(V.JOINT_COMMAND, context=ctx)
        self.log = LogChannel(V.LOG, context=ctx)
        self.image = CompressedImageChannel(V.IMAGE, context=ctx)
        self.surface = ImageAnnotationsChannel(V.IMAGE_SURFACE, context=ctx)
        self.json = {topic: foxglove.Channel(topic, schema=schema, context=ctx)
                     for topic, schema in V.JSON_SCHEMAS.items()}

    def wants_frame(self) -> bool:
        return any(ch.has_sinks() for ch in (self.scene, self.joints, self.command,
                                             *self.json.values()))

    def wants_image(self) -> bool:
        return self.image.has_sinks() or self.surface.has_sinks()


class FoxgloveView:
    """Foxglove channels with a live server and/or an MCAP file (each on a context of its own).

    :param joint_names: the arm's joint names (the JointStates' names).
    :param scene: the static scene (:class:`VizScene`); replace with :meth:`set_scene`.
    :param listen: ``HOST:PORT`` on the loopback for the live server (default
        ``127.0.0.1:8765``; port 0 picks a free one), or None for no server.
    :param mcap_path: a file to record into, or None; ``mcap_compression`` "lz4" or "none".
    :param backlog: messages queued per viewer before the oldest data message is dropped.
    :param static_every_n_frames: the object and path are sent again every N frames (a viewer
        that connects later sees them within N frames), and whenever the scene changes.
    A frame that no viewer has subscribed to and no file records is not built at all.
    Raises ConfigError for a listen address off the loopback or a bad compression, AmsipError if
    the server cannot listen or the file cannot be created.
    """

    def __init__(self, joint_names: Sequence[str], scene: VizScene, *,
                 listen: str | None = DEFAULT_LISTEN, mcap_path: str | None = None,
                 mcap_compression: str = "lz4", name: str = "amsipd", backlog: int = 64,
                 static_every_n_frames: int = 33, allow_overwrite: bool = False):
        import foxglove

        hostport = None if listen is None else loopback_hostport(listen)
        if mcap_compression not in MCAP_COMPRESSIONS:
            raise ConfigError([f"<telemetry.foxglove>: mcap_compression: {mcap_compression!r} "
                               f"(allowed: {', '.join(MCAP_COMPRESSIONS)}; zstd stalls writes)"])
        self.msgs = _Messages(joint_names)
        self.scene = scene
        if scene.planar:
            self.msgs.outlines(scene)  # once, at start-up
        self.static_every = max(1, int(static_every_n_frames))
        self.counters = ViewCounters()
        self.log_queue = LogQueue()
        self._last_error_log = -float("inf")
        self._next_flush = 0.0
        self._static_due = True
        self._static: tuple = (None, [])
        self.closed = False
        self.server = self.mcap = None
        self.outputs: list[_Output] = []
        try:
            if mcap_path is not None:
                out = _Output("mcap")
                self.mcap = foxglove.open_mcap(mcap_path, allow_overwrite=allow_overwrite,
                                               context=out.context,
                                               writer_options=mcap_options(mcap_compression))
                self.outputs.append(out)
            if hostport is not None:
                out = _Output("live")
                CLIENT_ERRORS.install()  # before a client can connect
                self.server = foxglove.start_server(name=name, host=hostport[0], port=hostport[1],
                                                    context=out.context,
                                                    message_backlog_size=int(backlog))
                self.outputs.append(out)
        except Exception as e:
            self.close()
            raise AmsipError(f"foxglove: cannot start ({'listen ' + listen if listen else ''}"
                             f"{' mcap ' + str(mcap_path) if mcap_path else ''}): {e} (is the "
                             f"port taken or the file there? change telemetry.foxglove.listen)") from None

    @property
    def port(self) -> int | None:
        """The live server's port (the one picked when listening on port 0)."""
        return None if self.server is None else self.server.port

    def wants_frame(self) -> bool:
        """Whether a frame would go anywhere (a subscribed viewer or the file)."""
        return any(o.wants_frame() for o in self.outputs)

    def wants_image(self) -> bool:
        return any(o.wants_image() for o in self.outputs)

    def set_scene(self, scene: VizScene) -> None:
        """A new workpiece or path: the static entities go out with the next frame."""
        if scene.planar:
            self.msgs.outlines(scene)
        self.scene = scene
        self._static_due = True

    def _stamp(self, now_ns: int):
        return self.msgs.M.Timestamp(sec=now_ns // 1_000_000_000, nsec=now_ns % 1_000_000_000)

    def log_frame(self, frame: VizFrame, payloads: dict[str, dict] | None = None,
                  log_time_ns: int | None = None) -> None:
        """Log one frame: the scene, both JointStates, the JSON payloads (telemetry topic ->
        payload, as :func:`amsipd.runtime.payloads.frame_payloads` returns) and the queued log
        lines. Never raises."""
        if self.closed:
            return
        self._flush_client_errors()
        try:
            outs = [o for o in self.outputs if o.wants_frame()]
            now = time.time_ns() if log_time_ns is None else int(log_time_ns)
            if not outs:
                self.counters.skipped += 1
                for o in self.outputs:
                    self._drain_log(o, now, keep=True)
                return
            t0 = time.perf_counter()
            stamp = self._stamp(now)
            n = self.counters.frames
            static = self._static_due or n % self.static_every == 0
            entities = list(self._static_entities(stamp)) if static else []
            entities += self.msgs.frame_entities(frame, self.scene.nk, stamp)
            update = self.msgs.M.SceneUpdate(entities=entities)
            joints = self.msgs.joint_states(stamp, frame.q_rad, frame.qdot_rad_s)
            command = self.msgs.joint_states(stamp, frame.q_target_rad, frame.command_rad_s)
            texts = [(V.JSON_TOPIC_OF.get(topic), dumps(payload))
                     for topic, payload in (payloads or {}).items()]
            stage = {"build": time.perf_counter() - t0}
            records = self._take_log()
            for o in outs:
                t1 = time.perf_counter()
                o.scene.log(update, log_time=now)
                o.joints.log(joints, log_time=now)
                o.command.log(command, log_time=now)
                for topic, text in texts:
                    ch = o.json.get(topic)
                    if ch is not None:
                        ch.log(text, log_time=now)
                self._log_records(o, records, now)
                stage[o.name] = time.perf_counter() - t1
            self._static_due = False
            self.counters.frames = n + 1
            self.counters.stage_s = stage
        except Exception as e:
            self._error(f"log_frame: {e}")

    def log_json(self, topic: str, payload: Any, log_time_ns: int | None = None) -> None:
        """One telemetry payload (topic of :data:`amsipd.schema.telemetry.TOPICS`) on its JSON
        channel alone (``amsipd record`` writes them as they arrive). Never raises."""
        if self.closed:
            return
        try:
            now = time.time_ns() if log_time_ns is None else int(log_time_ns)
            text = payload if isinstance(payload, str) else dumps(payload)
            for o in self.outputs:
                ch = o.json.get(V.JSON_TOPIC_OF.get(topic, ""))
                if ch is not None:
                    ch.log(text, log_time=now)
        except Exception as e:
            self._error(f"log_json: {e}")

    def skip(self, log_time_ns: int | None = None) -> None:
        """A frame nobody wants (no subscribed viewer, no file): counted, log lines kept."""
        self._flush_client_errors()
        self.counters.skipped += 1
        now = time.time_ns() if log_time_ns is None else int(log_time_ns)
        for o in self.outputs:
            self._drain_log(o, now)

    def log_image(self, image: np.ndarray, polylines_px=(), width_px: int = 320,
                  log_time_ns: int | None = None, quality: int = 80) -> None:
        """The camera's frame (grey or BGR uint8) as JPEG, downscaled to ``width_px``, and the
        extracted surface (polylines in the image's pixels) as annotations on it. Never raises."""
        if self.closed or not self.wants_image():
            return
        try:
            jpeg, scale = encode_jpeg(image, width_px, quality)
        except Exception as e:
            self._error(f"log_image: {e}")
            return
        self.log_jpeg(jpeg, polylines_px, scale, log_time_ns)

    def log_jpeg(self, jpeg: bytes, polylines_px=(), scale: float = 1.0,
                 log_time_ns: int | None = None) -> None:
        """A JPEG of the camera's frame and the surface (polylines in the full image's pixels,
        drawn at ``scale``, the JPEG's size over the full image's). Never raises."""
        if self.closed:
            return
        try:
            outs = [o for o in self.outputs if o.wants_image()]
            if not outs:
                return
            t0 = time.perf_counter()
            now = time.time_ns() if log_time_ns is None else int(log_time_ns)
            stamp = self._stamp(now)
            M = self.msgs.M
            msg = M.CompressedImage(timestamp=stamp, frame_id=V.CAMERA_FRAME, data=bytes(jpeg),
                                    format="jpeg")
            colour = self.msgs.color(SURFACE_RGBA)
            P2 = M.Point2
            points = [M.PointsAnnotation(
                timestamp=stamp, type=M.PointsAnnotationType.LineStrip,
                points=[P2(x=float(x) * scale, y=float(y) * scale)
                        for x, y in np.asarray(pl, float).reshape(-1, 2).tolist()],
                outline_color=colour, thickness=2.0)
                for pl in polylines_px if len(pl) >= 2]
            ann = M.ImageAnnotations(points=points)
            for o in outs:
                o.image.log(msg, log_time=now)
                o.surface.log(ann, log_time=now)
            self.counters.images += 1
            self.counters.stage_s = dict(self.counters.stage_s, image=time.perf_counter() - t0)
        except Exception as e:
            self._error(f"log_image: {e}")

    def _static_entities(self, stamp) -> list:
        """The object and path entities, built once per scene (their stamp: the first send)."""
        if self._static[0] is not self.scene:
            self._static = (self.scene, self.msgs.static_entities(self.scene, stamp))
        return self._static[1]

    def _take_log(self) -> list:
        q = self.log_queue.records
        out = []
        while q:
            out.append(q.popleft())
        return out

    def _drain_log(self, o: _Output, now_ns: int, keep: bool = False) -> None:
        """Log lines when no frame goes out: to a subscribed Log channel, else kept queued."""
        if o.log.has_sinks():
            self._log_records(o, self._take_log(), now_ns)

    def _log_records(self, o: _Output, records: list, now_ns: int) -> None:
        M = self.msgs.M
        for r in records:
            ns = int(r.created * 1e9)
            o.log.log(M.Log(
                timestamp=M.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
                level=getattr(M.LogLevel, _LEVELS.get(r.levelno, "Unknown")),
                message=r.getMessage(), name=r.name, file=r.pathname or "", line=r.lineno or 0),
                log_time=now_ns)
            self.counters.log_lines += 1

    def _flush_client_errors(self) -> None:
        """The clients' held-back bad messages, reported at most once a second (a dict walk)."""
        if self.server is not None and time.monotonic() >= self._next_flush:
            self._next_flush = time.monotonic() + 1.0
            CLIENT_ERRORS.flush()

    def _error(self, what: str) -> None:
        self.counters.errors += 1
        self.counters.last_error = what
        now = time.monotonic()
        if now - self._last_error_log >= ERROR_LOG_INTERVAL_S:
            log.warning("foxglove: %s; %d errors so far", what, self.counters.errors)
            self._last_error_log = now

    def close(self) -> None:
        """Finish the MCAP file and stop the server; idempotent. The server's stop is waited for
        at most ``SERVER_STOP_S``: after a flood it first works through every message a client
        left queued (measured: 13,000 a second, for seconds), and the stop must not wait for a
        client (the rest ends with the process)."""
        if self.closed:
            return
        self.closed = True
        for what, obj, method in (("mcap", self.mcap, "close"), ("server", self.server, "stop")):
            if obj is None:
                continue
            try:
                if what == "server":
                    _bounded(obj.stop, SERVER_STOP_S, "foxglove: the server did not stop within "
                             f"{SERVER_STOP_S:g} s (clients' queued messages); left to the process's end")
                else:
                    obj.close()
            except Exception as e:
                log.warning("foxglove: closing the %s: %s", what, e)
        if self.server is not None:
            CLIENT_ERRORS.flush(force=True)  # the counts of the last interval
        self.server = self.mcap = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _bounded(call, timeout_s: float, late: str) -> None:
    """``call()`` in a thread of its own, waited for at most ``timeout_s`` (then ``late`` is
    logged and the thread left running: it is a daemon thread)."""
    errors: list = []

    def run() -> None:
        try:
            call()
        except Exception as e:
            errors.append(e)

    th = threading.Thread(target=run, name="foxglove-stop", daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        log.warning("%s", late)
    elif errors:
        raise errors[0]


def encode_jpeg(image: np.ndarray, width_px: int = 320, quality: int = 80) -> tuple[bytes, float]:
    """(JPEG bytes, scale) of a grey or BGR uint8 image downscaled to ``width_px`` (OpenCV,
    which releases the GIL while it works)."""
    import cv2

    img = np.asarray(image)
    scale = min(1.0, float(width_px) / img.shape[1])
    if scale < 1.0:
        img = cv2.resize(img, (int(round(img.shape[1] * scale)), int(round(img.shape[0] * scale))),
                         interpolation=cv2.INTER_AREA)
    ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return jpg.tobytes(), scale
