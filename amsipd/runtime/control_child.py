"""The control process itself (``python -m amsipd.runtime.control_process``, started by
:class:`amsipd.runtime.control_process.ControlProcess`, never by hand): the driver, the control
loop (:class:`amsipd.runtime.control_loop.ControlLoop`) at SCHED_FIFO, and an inbox thread that
takes the daemon's new workpiece, path and control law off the shared memory.

Each cycle the loop reads the daemon's inputs (go, stop, hold, the path clock's cap), takes what
the inbox has ready, reads the optimizer's newest result from its result board, commands, and
publishes its sample (the heartbeat). A signal (SIGTERM, SIGINT, the parent's death) or the
lifeline's end stops the arm at the next cycle; the driver's shutdown follows.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time

import numpy as np

from hal import ArmDriver, HalError, Summarized

from . import shm
from .child import StopFlag, child_logging, die_with_parent
from .codec import get_text, put_text, unpack_path_order, unpack_workpiece
from .control_loop import TARGET_LATENCY_ENV
from .control_common import StartError, shutdown_driver, start_driver
from .control_shm import (ARMED, DRIVER_JSON_BYTES, FAILED, INJECT_SILENT_ENV, LIFECYCLES, STARTING,
                          STOPPED, Layout, arm_codec, parse_child_args)
from .exits import Exit
from .realtime import apply_process_settings, freeze_garbage_collector
from .results import ResultBoard
from .timing import GIL_PROBE_ENV, gil_probe

log = logging.getLogger("amsipd")


def child_main(args: list[str]) -> int:
    """The control process's main: its arguments (:func:`control_process.child_argv`), its exit
    code."""
    a = parse_child_args(args)
    die_with_parent(a.parent, signal.SIGTERM)  # the handler stops the arm
    child_logging("%(name)s[control]")
    layout = Layout.parse(a.layout)
    region = shm.SharedRegion.attach(a.fd, a.size)
    slots = {k: layout.slots().slot(region, k) for k in layout.slots().dtypes}
    fd, size = (int(v) for v in a.results.split(","))
    results = ResultBoard.attach(layout.n, fd, size)
    return _Child(a, layout, region, slots, results).main()


class _Child:
    def __init__(self, a, layout: Layout, region, slots: dict, results: ResultBoard):
        self.a, self.layout, self.region, self.slots = a, layout, region, slots
        self.results = results
        self.arm_codec = arm_codec(layout.n)
        self.status_rec = np.zeros(1, slots["status"].dtype)
        self.arm_rec = np.zeros(1, slots["arm"].dtype)
        self.inputs_rec = np.zeros(1, slots["inputs"].dtype)
        self.stop = StopFlag()
        self.signalled: str | None = None
        self.driver: ArmDriver | None = None
        self.loop = None
        self.cycles = 0
        after = os.environ.get(INJECT_SILENT_ENV)  # counted from the first cycle
        self.silent_after = None if not after else float(after)
        self.silent_at: float | None = None
        self.silent_told = False

    def tell(self, state: int, code: int = 0, message: str = "", detected_s: float = 0.0) -> None:
        r = self.status_rec[0]
        r["state"], r["code"], r["detected_s"] = state, code, detected_s
        put_text(r, message)
        self.slots["status"].write(self.status_rec)

    def main(self) -> int:
        from ..core.world import load_world
        from ..schema.daemon import DaemonConfig

        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)  # a reload is the daemon's
        self.tell(STARTING)
        try:
            cfg = DaemonConfig.model_validate_json(self.a.config_json)
            world = load_world(cfg.scene)
        except Exception as e:  # the daemon validated the same: a broken installation
            self.tell(FAILED, Exit.CONFIG, f"control process: {type(e).__name__}: {e}", time.monotonic())
            return Exit.CONFIG
        if not self._start_driver(cfg, world):
            return Exit.DRIVER_START
        try:
            self._build(cfg, world)
            self._wait_for_go()
            if not self.stop.is_set():
                self.loop.run()
        finally:
            self._shutdown(cfg)
        st = self.slots["status"].read(np.zeros(1, self.slots["status"].dtype))
        if st is not None and int(st["state"]) == FAILED:
            return int(st["code"])
        self.tell(STOPPED, 0, f"control process: stopped by {self.signalled}" if self.signalled else "")
        return 0

    def _on_signal(self, signum, _frame) -> None:
        self.signalled = signal.Signals(signum).name
        self.stop.set()  # the control loop's next cycle zeroes the arm

    def _start_driver(self, cfg, world) -> bool:
        try:
            self.driver = start_driver(cfg, world.arm, [float(v) for v in self.a.q_start.split(",")])
        except StartError as e:
            self.driver = e.driver
            self.tell(FAILED, e.code, str(e), time.monotonic())
            return False
        return True

    def _build(self, cfg, world) -> None:
        from ..preview.control import PreviewController
        from .control_loop import ControlLoop

        inbox = _Inbox(self.slots, self.a.wake_fd, self.stop, cfg.realtime)
        inbox.pull()  # the first workpiece (written before the child started)
        first = inbox.take("workpiece")
        scene = world.scene if first is None else world.scene.with_workpiece(first)
        ctl = PreviewController(world.arm, scene, cfg.control or world.config.scene.control)
        stats = self.layout.stats(self.region, 0)
        self.loop = ControlLoop(self.driver, cfg.driver.name, world.scene.path, ctl, cfg.loop,
                                cfg.realtime, cfg.tracking, self.results.targets(),
                                stats, self._fail, self.stop, cpu=True)
        self.loop.hold(True)  # until the daemon's first frame lets it go
        if os.environ.get(TARGET_LATENCY_ENV):
            self.loop.target_latency = self.layout.stats(self.region, 2)
        self.loop.before_cycle = lambda: self._sync(inbox, world)
        self.loop.after_cycle = self._publish
        q = self.driver.read().q_rad
        self.loop.warm(q)  # every kernel the cycle calls, before the first timed one
        apply_process_settings(cfg.realtime)  # the switch interval, mlockall where configured
        if cfg.realtime.gc_freeze:
            freeze_garbage_collector()  # no full collection while the loop runs
        self._publish_state(q)
        inbox.thread.start()
        if os.environ.get(GIL_PROBE_ENV):
            probe = (cfg.realtime, self.layout.stats(self.region, 1), self.stop)
            threading.Thread(target=gil_probe, args=probe, name="gil-probe", daemon=True).start()
        self.tell(ARMED)

    def _wait_for_go(self) -> None:
        """ARMED: the driver is active; cycling starts when the daemon says go."""
        while not self.stop.is_set():
            r = self.slots["inputs"].read(self.inputs_rec)
            if r is not None and (r["stop"] or r["go"]):
                if r["stop"]:
                    self.stop.set()
                return
            self.stop.wait(0.002)

    def _sync(self, inbox: _Inbox, world) -> None:
        """Before each cycle: the daemon's inputs, and a new workpiece, path or control law."""
        r = self.slots["inputs"].read(self.inputs_rec)
        loop = self.loop
        if r is not None:
            if r["stop"]:
                self.stop.set()
            loop.hold_shape = bool(r["hold"])
            loop.clock.cap = float(r["cap"])
        wp = inbox.take("workpiece")
        if wp is not None:
            loop.controller.use_workpiece(wp)
        order = inbox.take("path")
        if order is not None:
            loop.use_path(order.path, order.restart, order.version)
        cc = inbox.take("control")
        if cc is not None:
            from ..preview.control import PreviewController

            loop.controller = PreviewController(world.arm, loop.controller.scene, cc)
            log.info("control process: the reloaded control law is in effect (kp %g /s, kv %g /s)",
                     cc.kp_per_s, cc.kv_per_s)

    def _publish(self) -> None:
        """After each cycle: the sample and the heartbeat, for the frame loop and the supervisor."""
        s = self.loop.sample
        self.cycles += 1
        if self.silent_after is not None:
            if self.silent_at is None:
                self.silent_at = s.t_mono + self.silent_after
            elif s.t_mono >= self.silent_at:
                if not self.silent_told:
                    self.silent_told = True
                    log.info("fault injection: the control process stops updating its arm slot "
                             "at monotonic %.6f s (%s)", s.t_mono, INJECT_SILENT_ENV)
                return
        self.arm_codec.pack(s, self.arm_rec)
        r = self.arm_rec[0]
        r["lifecycle"] = LIFECYCLES.index(self.driver.state)
        r["cycles"] = self.cycles
        self.slots["arm"].write(self.arm_rec)

    def _publish_state(self, q, stopped_at: float = 0.0) -> None:
        r = self.arm_rec[0]
        r["t_mono"], r["q"] = time.monotonic(), q
        r["lifecycle"] = LIFECYCLES.index(self.driver.state)
        r["stopped_at"] = stopped_at
        self.slots["arm"].write(self.arm_rec)

    def _fail(self, code: int, message: str) -> None:
        log.error("%s (detected at monotonic %.6f s)", message, time.monotonic())
        self.tell(FAILED, int(code), message, time.monotonic())
        self.stop.set()

    def _shutdown(self, cfg) -> None:
        """The arm stopped (the loop's last act; again here if it never ran), the stop's time
        published, then the driver's deactivate and shutdown."""
        d = self.driver
        if d is None:
            return
        stopped = self.loop.stopped_at if self.loop is not None else None
        if stopped is None:
            try:
                d.stop()
            except HalError as e:
                log.error("driver %s: stop failed: %s", cfg.driver.name, e)
            stopped = time.monotonic()
        r = self.arm_rec[0]
        r["stopped_at"] = stopped
        r["lifecycle"] = LIFECYCLES.index(d.state)
        self.slots["arm"].write(self.arm_rec)
        shutdown_driver(d, cfg.driver.name)
        if isinstance(d, Summarized):
            self._publish_summary(d, cfg.driver.name)

    def _publish_summary(self, d, name: str) -> None:
        """The driver's own figures into the ``driver`` slot, for the daemon's summary.json."""
        import json

        try:
            text = json.dumps(d.summary(), allow_nan=False)
        except (TypeError, ValueError) as e:
            log.error("driver %s: its summary is not JSON: %s", name, e)
            return
        rec = np.zeros(1, self.slots["driver"].dtype)
        if len(text.encode()) > DRIVER_JSON_BYTES:
            log.error("driver %s: its summary is %d bytes as JSON (at most %d): left out", name,
                      len(text.encode()), DRIVER_JSON_BYTES)
            return
        put_text(rec[0], text, "json")
        self.slots["driver"].write(rec)


class _Inbox:
    """The child's second thread: it sleeps in read() on the wake pipe (holding no lock), and on
    a wake-up copies a new workpiece, path or control configuration into the buffer the control
    thread is not using; the control thread takes it at its next cycle (:meth:`take`). End of
    file on the pipe (the daemon is gone) sets ``stop``."""

    def __init__(self, slots: dict, wake_fd: int, stop: StopFlag, realtime=None):
        self.slots, self.wake_fd, self.stop, self.realtime = slots, wake_fd, stop, realtime
        self.buffers = {k: [np.zeros(1, slots[k].dtype), np.zeros(1, slots[k].dtype)]
                        for k in ("workpiece", "path", "control")}
        self.active = {k: 1 for k in self.buffers}  # the buffer the control thread uses
        self.ready: dict[str, object] = {}  # kind -> the new value, for the control thread
        self.seen = {k: 0 for k in self.buffers}
        self.thread = threading.Thread(target=self._run, name="inbox", daemon=True)

    def _run(self) -> None:
        if self.realtime is not None:
            # SCHED_FIFO below the control thread: under the normal scheduler this thread could be
            # descheduled while it holds the interpreter lock (copying a workpiece), and the
            # control thread would wait for the lock until the kernel ran it again
            from .realtime import sched_fifo

            sched_fifo(self.realtime, "control process inbox", below=2)
        while not self.stop.is_set():
            try:
                data = os.read(self.wake_fd, 4096)
            except OSError:
                data = b""
            if not data:
                log.info("control process: the daemon closed the lifeline: stopping the arm")
                self.stop.set()
                return
            self.pull()

    def pull(self) -> None:
        for kind, make in (("workpiece", _workpiece), ("path", unpack_path_order),
                           ("control", _control_json)):
            if kind in self.ready:  # the control thread has not taken the last one yet
                continue
            slot = self.slots[kind]
            if slot.count == self.seen[kind]:
                continue
            spare = self.buffers[kind][1 - self.active[kind]]
            r = slot.read(spare)
            if r is None:
                continue
            self.seen[kind] = slot.count
            self.ready[kind] = make(r)

    def take(self, kind: str):
        """The new value of ``kind`` (the control thread, once per cycle), or None."""
        value = self.ready.get(kind)
        if value is not None:
            self.active[kind] = 1 - self.active[kind]
            del self.ready[kind]
        return value


def _workpiece(r):
    return unpack_workpiece(r, copy=False)  # views into the inbox's buffer, kept until the next


def _control_json(r):
    from ..schema.robot_scene import ControlConfig

    return ControlConfig.model_validate_json(get_text(r, "json"))
