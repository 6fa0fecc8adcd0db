"""The ``mujoco_sim`` arm driver: the arm in MuJoCo, stepped in real time on a thread of its own,
whose contacts with the workpiece are the driver's truth.

The physics thread steps the model at ``physics_rate_hz`` on absolute deadlines of the monotonic
clock (a stall is caught up, up to ``max_lag_s``; beyond it the time is dropped and counted).
Each step applies the newest command to the velocity servos, steps, and checks MuJoCo's
contacts between the links and the workpiece (:mod:`drivers.mujoco_sim.model`: no other pair can
touch) and the joints' limits; at ``distance_rate_hz`` it asks MuJoCo the distance between every
link and every workpiece geom (``mj_geomDistance``). ``read()`` returns the newest step's q and
qdot with the monotonic time of that step.

A contact is a fault (``on_contact: fault``: a DriverFault naming the link and the geom, the
arm stopped at once, as a servo faults) or only counted (``count``). The run's figures are
``summary()`` (:class:`hal.Summarized`), which the daemon merges into summary.json as
``"mujoco": {...}``.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import threading
import time
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from amsipd.core import angles
from amsipd.core.world import load_world
from amsipd.errors import ConfigError
from hal import (
    VELOCITY_TOLERANCE,
    STATUS_VELOCITY_LIMIT,
    ArmDescription,
    ArmDriver,
    DriverConfigError,
    DriverFault,
    Lifecycle,
    checked_configuration,
    position_fault,
    velocity_fault,
    check_keys,
)

from .model import PARK_M, ModelError, Servo, build

log = logging.getLogger("amsipd.drivers.mujoco_sim")

COST_KEPT = 1 << 16  # the newest steps' costs kept for the percentiles (about 2 min at 500 Hz)
ON_CONTACT = ("fault", "count")
ALLOWED = {
    "scene": "the daemon's own scene, a scene name or path (e.g. paper-pa10); required",
    "on_contact": "fault | count: a contact between a link and the workpiece stops the arm as a "
                  "driver fault, or is only counted; default fault",
    "radius_m": "a number 0.001 .. 0.5 (m): the links' capsule radius; default 0.04",
    "tool_length_m": "a number 0 .. 1 (m): the end of the hand link that touches the workpiece by "
                     "design (the tool), left out of the collision geometry; default 0",
    "physics_rate_hz": "a number 500 .. 5000 (Hz): physics steps per second; default 500",
    "servo_time_constant_s": "a number 0.001 .. 0.5 (s), at least two physics steps: the "
                             "joints' velocity servo, a first-order lag; default 0.01",
    "distance_rate_hz": "a number 1 .. 1000 (Hz): how often MuJoCo's distance between the links "
                        "and the workpiece is asked; default 33 (the frame rate)",
    "distance_max_m": "a number > 0 (m): distances beyond it are reported as it; default 2",
    "density_kg_m3": "a number > 0 (kg/m^3): the links' density (their masses); default 1000",
    "armature_kg_m2": "a number 0 .. 100 (kg m^2): each joint's reflected motor inertia (a geared "
                      "arm's; it keeps the light wrist joints from being pushed by the heavy ones); "
                      "default 0.05",
    "initial_q_rad": "a list of n numbers (rad) inside the joint limits; default zeros (clipped "
                     "into the limits)",
    "thread_priority": "an integer 1 .. 99: SCHED_FIFO priority of the physics thread where "
                       "permitted (below the control thread's), or null: the scheduler of the "
                       "thread that configures; default null",
    "max_lag_s": "a number 0.01 .. 10 (s): the physics catches up a stall of the machine up to "
                 "this, then drops the time (counted); default 0.25",
    "command_log": "a file path (CSV: monotonic time s, kind, max |qdot| rad/s, one line per "
                   "command, stop, brake and contact), or null; default null",
    "model_out": "a file path: the model as MJCF, written at configure, or null; default null",
}
KINDS = ("write", "stop", "halt", "brake", "contact")
_BADQPOS, _BADQVEL, _BADQACC = (int(getattr(mujoco.mjtWarning, f"mjWARN_BAD{k}"))
                                for k in ("QPOS", "QVEL", "QACC"))
_RESETS = (("positions", _BADQPOS), ("velocities", _BADQVEL), ("accelerations", _BADQACC))


def _mujoco_warning(text: str) -> None:
    """MuJoCo's warnings (a state it reset, ...) as log lines of the driver's logger."""
    log.warning("MuJoCo: %s", text.strip())


class MujocoArm(ArmDriver):
    """An arm of any amsipd description in MuJoCo (``hal.Placeable``, ``hal.Summarized``).

    The physics thread runs from configure() to shutdown(): while not ACTIVE the servos hold the
    arm still (zero velocity command). Faults, like a servo's, brake the arm (zero command) and
    latch: a contact with the workpiece (``on_contact: fault``), a bounded joint at its
    position limit (LimitFault, STATUS_LIMIT_POS/NEG), a command above 1.05 x a velocity limit
    (LimitFault, STATUS_VELOCITY_LIMIT; one below it is clamped to the limit), a state MuJoCo
    had to reset (a position, velocity or acceleration not finite: the sample stays the last
    good one).

    Parameters: ``arm`` (the daemon's arm: it must be the scene's robot), ``config`` (keys in
    :data:`ALLOWED`), ``name``.
    Raises: DriverConfigError naming the key and the allowed values, a scene that does not load
    or is not the arm's, or a model that MuJoCo does not load (naming the file).
    """

    conformance = "drivers.mujoco_sim.conformance:arm_rig"  # its rig for hal.testing

    def __init__(self, arm: ArmDescription, config: Mapping[str, Any] = types.MappingProxyType({}),
                 name: str | None = None):
        super().__init__(arm, config, name or f"mujoco_sim[{getattr(arm, 'name', '?')}]")
        check_keys(self.name, self.config, ALLOWED)
        scene = self.config.get("scene")
        if not isinstance(scene, str) or not scene:
            raise self._bad("scene", scene)
        try:
            self.world = load_world(scene)
        except ConfigError as e:
            raise DriverConfigError(self.name, f"scene: {'; '.join(e.problems)}",
                                    "give the daemon's scene: its name in config/scenes or a path") from None
        mine = self.world.arm
        if tuple(mine.joint_names) != tuple(arm.joint_names) or mine.name != arm.name:
            raise DriverConfigError(self.name, f"scene: {scene!r} is the scene of robot {mine.name} "
                                    f"({', '.join(mine.joint_names)}), the arm driven is {arm.name} "
                                    f"({', '.join(arm.joint_names)})",
                                    "allowed: the daemon's own scene (its top-level scene:)")
        contact = self.config.get("on_contact", "fault")
        if contact not in ON_CONTACT:
            raise self._bad("on_contact", contact)
        self.on_contact = contact
        self.radius_m = self._number("radius_m", 0.04, lo=0.001, hi=0.5)
        self.tool_length_m = self._number("tool_length_m", 0.0, lo=0.0, hi=1.0)
        self.physics_rate_hz = self._number("physics_rate_hz", 500.0, lo=500.0, hi=5000.0)
        self.servo_time_constant_s = self._number("servo_time_constant_s", 0.01, lo=0.001, hi=0.5)
        if self.servo_time_constant_s < 2.0 / self.physics_rate_hz:
            raise self._bad("servo_time_constant_s", self.servo_time_constant_s)
        self.distance_rate_hz = self._number("distance_rate_hz", 33.0, lo=1.0, hi=1000.0)
        self.distance_max_m = self._number("distance_max_m", 2.0, lo=1e-6, hi=1e6)
        density = self._number("density_kg_m3", 1000.0, lo=1e-6, hi=1e6)
        armature = self._number("armature_kg_m2", 0.05, lo=0.0, hi=100.0)
        self.max_lag_s = self._number("max_lag_s", 0.25, lo=0.01, hi=10.0)
        prio = self.config.get("thread_priority")
        if prio is not None and (isinstance(prio, bool) or not isinstance(prio, int) or not 1 <= prio <= 99):
            raise self._bad("thread_priority", prio)
        self.thread_priority = prio
        for key in ("command_log", "model_out"):
            v = self.config.get(key)
            if v is not None and (not isinstance(v, str) or not v):
                raise self._bad(key, v)
        self._log_path = self.config.get("command_log")
        self._model_out = self.config.get("model_out")
        try:
            self.built = build(self.world, radius_m=self.radius_m, tool_length_m=self.tool_length_m,
                               physics_rate_hz=self.physics_rate_hz, density_kg_m3=density,
                               armature_kg_m2=armature)
        except ModelError as e:
            raise DriverConfigError(self.name, f"the model does not load: {e}",
                                    "fix the robot's file, or the radius_m and tool_length_m") from None
        self.model = self.built.model
        self.data = mujoco.MjData(self.model)
        n = arm.n
        self._cont = angles.continuous(arm.lower_rad, arm.upper_rad)
        default_q = np.clip(np.zeros(n), arm.lower_rad, arm.upper_rad)
        self._q0 = self._checked_q(self.config.get("initial_q_rad", default_q), "initial_q_rad")
        self._place(self._q0)
        # the shared state (under the base class's lock): the command, the newest sample
        self._cmd = np.zeros(n)
        self._q = self._q0.copy()
        self._qdot = np.zeros(n)
        self._t_sample = 0.0
        self._alarm = 0
        self._halt = False
        self._thread: threading.Thread | None = None
        self._t_first_cmd: float | None = None  # the obstacles' time starts at the first command
        self._log = None
        self.servo = Servo(self.built, self.servo_time_constant_s)
        # the figures (summary())
        self.steps = 0
        self.contacts = 0  # contact onsets: a link and a scene geom that begin to touch
        self.contact_steps = 0  # steps with at least one contact
        self.first_contact: str | None = None
        self.deepest_m = 0.0  # the deepest penetration seen (m)
        self._touching: set[tuple[int, int]] = set()
        self.min_distance_m = math.inf
        self.min_distance_at: str | None = None
        self.link_min_m = {label: math.inf for _, label in self.built.arm_geoms}
        self.distance_queries = 0
        self._fromto = np.zeros(6)
        self._dist_every = max(1, int(round(self.physics_rate_hz / self.distance_rate_hz)))
        self._costs = np.zeros(COST_KEPT)
        self._timing_from(None)

    def _timing_from(self, t_s: float | None) -> None:
        """The timing figures count from ``t_s`` (monotonic s): from configure, then again from
        the first command, so that the daemon's start-up (its kernels loading in the process
        that holds the interpreter lock) is not the physics' real time."""
        self._timed = 0  # steps timed
        self._cost_sum = 0.0
        self._cost_max = 0.0
        self._lag_max = 0.0
        self.late_steps = 0  # steps that began more than one period after their deadline
        self.dropped_s = 0.0
        self._t_begin = t_s  # monotonic time the timing counts from
        self._sim_begin = self.data.time

    # ------------------------------------------------------------------ capabilities

    def set_initial(self, q_rad) -> None:
        """The arm at rest at ``q_rad`` (n,), the physics too (hal.Placeable); while
        UNCONFIGURED or INACTIVE, else a DriverFault (a bad q: DriverConfigError)."""
        with self._lock:
            self._require_placeable()
            q = self._checked_q(q_rad, "initial_q_rad")
            self._q0 = q
            self._place(q)
            self._cmd[:] = 0.0
            self._q[:] = q
            self._qdot[:] = 0.0

    def summary(self) -> dict:
        """The run's figures for summary.json: ``{"mujoco": {...}}``: contacts (onsets), the
        steps with a contact and the first one, MuJoCo's minimum distance between the links and
        the workpiece (overall and per link), steps; and from the first command on (the run
        proper, after the daemon's start-up): the real-time factor, the CPU time of a step, the
        physics thread's late steps, its worst lateness and the time it dropped."""
        with self._lock:
            k = min(self._timed, COST_KEPT)
            costs = self._costs[:k] if k else np.zeros(1)
            wall = (self._t_sample - self._t_begin) if self._t_begin is not None else 0.0
            sim = self.data.time - self._sim_begin
            finite = (lambda v: None if not math.isfinite(v) else float(v))
            return {"mujoco": {
                "contacts": self.contacts, "contact_steps": self.contact_steps,
                "first_contact": self.first_contact, "deepest_penetration_m": float(self.deepest_m),
                "on_contact": self.on_contact,
                "min_distance_m": finite(self.min_distance_m),
                "min_distance_at": self.min_distance_at,
                "min_distance_by_link_m": {k_: finite(v) for k_, v in self.link_min_m.items()},
                "distance_queries": self.distance_queries,
                "steps": self.steps, "physics_rate_hz": self.physics_rate_hz,
                "sim_time_s": float(sim), "wall_time_s": float(wall),
                "realtime_factor": float(sim / wall) if wall > 0 else None,
                "timed_from": "the first command" if self._t_first_cmd is not None else "configure",
                "step_cost_us_mean": 1e6 * self._cost_sum / max(self._timed, 1),
                "step_cost_us_p99": float(1e6 * np.percentile(costs, 99)),
                "step_cost_us_max": 1e6 * self._cost_max,
                "late_steps": self.late_steps, "lateness_max_ms": 1e3 * self._lag_max,
                "dropped_s": self.dropped_s,
                "servo_time_constant_s": self.servo_time_constant_s,
                "radius_m": self.radius_m, "tool_length_m": self.tool_length_m,
                "model": self.built.source, "mujoco_version": mujoco.__version__,
            }}

    # ------------------------------------------------------------------ hooks

    def _on_configure(self) -> None:
        if mujoco.get_mju_user_warning() is None:  # not MuJoCo's own: a MUJOCO_LOG.TXT in the cwd
            mujoco.set_mju_user_warning(_mujoco_warning)
        if self._model_out:
            try:
                Path(self._model_out).write_text(self.built.xml)
            except OSError as e:
                raise DriverConfigError(self.name, f"model_out: cannot write {self._model_out}: "
                                        f"{e.strerror or e}", "give a writable file or null") from None
        if self._log_path:
            try:
                self._log = open(self._log_path, "a", buffering=1, encoding="utf-8")
            except OSError as e:
                raise DriverConfigError(self.name, f"command_log: cannot open {self._log_path}: "
                                        f"{e.strerror or e}", "give a writable file or null") from None
        self._place(self._q0)
        self._t_sample = time.monotonic()
        self._timing_from(self._t_sample)
        self._halt = False
        self._thread = threading.Thread(target=self._run, name="mujoco physics", daemon=True)
        self._thread.start()

    def _on_activate(self) -> None:
        self._cmd[:] = 0.0

    def _read(self):
        q = self._q
        if self._cont.any():
            q = np.where(self._cont, angles.wrap(q), q)
        return self._t_sample, q, self._qdot, self._alarm

    def _write(self, qdot_rad_s: np.ndarray) -> None:
        fault = velocity_fault(self.name, self.arm, qdot_rad_s, VELOCITY_TOLERANCE)
        if fault is not None:
            self._alarm |= STATUS_VELOCITY_LIMIT
            raise fault
        np.clip(qdot_rad_s, -self.arm.vmax_rad_s, self.arm.vmax_rad_s, out=self._cmd)  # as a servo
        if self._t_first_cmd is None:
            self._t_first_cmd = time.monotonic()
            self._timing_from(self._t_sample)
        self._record("write", qdot_rad_s)

    def _stop(self) -> None:
        self._cmd[:] = 0.0
        self._record("stop" if self.explicit_stop else "halt", self._cmd)

    def _on_shutdown(self) -> None:
        self._halt = True
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(1.0)  # the thread waits for the lock at most 20 ms at a time
            if t.is_alive():
                log.error("%s: the physics thread did not end within 1 s", self.name)
        self._thread = None
        if self._log is not None:
            try:
                self._log.close()
            except OSError:
                pass
            self._log = None

    # ------------------------------------------------------------------ the physics thread

    def _run(self) -> None:
        self._realtime()
        dt = self.model.opt.timestep
        lock = self._lock  # never waited for without a timeout: shutdown() holds it to join us
        t_next = self._t_sample + dt
        while not self._halt:
            now = time.monotonic()
            if t_next > now:
                time.sleep(t_next - now)
            else:
                late = now - t_next
                if late > self._lag_max:
                    self._lag_max = late
                if late > dt:
                    self.late_steps += 1
                if late > self.max_lag_s:  # a stall too long to catch up: drop the time
                    self.dropped_s += late
                    t_next = now
            if not lock.acquire(timeout=0.02):
                continue
            try:
                if self._halt:
                    break
                c0 = time.thread_time()  # the step's CPU time: preemption is not its cost
                self._step(t_next)
                cost = time.thread_time() - c0
            except Exception as e:  # noqa: BLE001 - MuJoCo's own error: a fault, never a dead thread
                self._fault(str(DriverFault(self.name, f"the physics step failed: {type(e).__name__}: "
                                            f"{e}; the arm was stopped")))
                cost = 0.0
            finally:
                lock.release()
            self._costs[self._timed % COST_KEPT] = cost
            self._timed += 1
            self._cost_sum += cost
            if cost > self._cost_max:
                self._cost_max = cost
            t_next += dt

    def _step(self, t_s: float) -> None:
        """One physics step ending at monotonic ``t_s`` (under the lock)."""
        m, d, b = self.model, self.data, self.built
        self.servo.set(self._cmd)
        self.servo.apply(d)
        if b.obstacles:
            self._move_obstacles(t_s)
        mujoco.mj_step(m, d)
        self.steps += 1
        w = d.warning
        if (w[_BADQACC].number or w[_BADQVEL].number or w[_BADQPOS].number) and self._diverged():
            return  # the reset state is not the arm's: the sample stays the last good one
        self._q[:] = d.qpos[b.qpos_adr]
        self._qdot[:] = d.qvel[b.dof_adr]
        self._t_sample = t_s
        if d.ncon:
            self._contacts(t_s)
        elif self._touching:
            self._touching.clear()
        if d.nl and self._state is Lifecycle.ACTIVE:
            self._limits()
        if self.steps % self._dist_every == 0:
            self._distances()

    def _contacts(self, t_s: float) -> None:
        """MuJoCo's contacts of this step: only a link and a scene geom can touch."""
        d, b = self.data, self.built
        now: set[tuple[int, int]] = set()
        deepest = None
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            pair = (g1, g2) if g1 < g2 else (g2, g1)
            now.add(pair)
            if deepest is None or c.dist < deepest[0]:
                deepest = (float(c.dist), pair)
        onsets = now - self._touching
        self._touching = now
        self.contact_steps += 1
        self.contacts += len(onsets)
        depth, (ga, gb) = deepest
        self.deepest_m = max(self.deepest_m, -depth)
        arm_ids = {g for g, _ in b.arm_geoms}
        link, geom = (ga, gb) if ga in arm_ids else (gb, ga)
        text = (f"contact between {b.label(link)} and {b.label(geom)} at monotonic {t_s:.6f} s "
                f"(penetration {-1e3 * depth:.1f} mm; MuJoCo's contacts, driver.config.on_contact: "
                f"{self.on_contact})")
        if self.first_contact is None:
            self.first_contact = text
        if onsets:
            self._record("contact", self._cmd)
        if self.on_contact == "fault" and self._state not in (Lifecycle.ERROR, Lifecycle.FINALIZED):
            self._cmd[:] = 0.0
            self._record("brake", self._cmd)
            self._fault(str(DriverFault(self.name, f"{text}; the arm was stopped",
                                        "keep the arm off the workpiece, or set on_contact: count "
                                        "to count contacts only")))

    def _limits(self) -> None:
        """A bounded joint at its position limit (MuJoCo's limit constraint is active)."""
        q, bounded = self._q, ~self._cont
        fault = position_fault(self.name, self.arm, bounded & (q >= self.arm.upper_rad),
                               bounded & (q <= self.arm.lower_rad))
        if fault is None:
            return
        self._alarm |= fault.status
        self._cmd[:] = 0.0
        self._record("brake", self._cmd)
        self._fault(str(fault))

    def _distances(self) -> None:
        """MuJoCo's distance between every link and every workpiece geom (mj_geomDistance)."""
        m, d, b = self.model, self.data, self.built
        dmax = self.distance_max_m
        parked = self._parked_geoms()
        for ga, label in b.arm_geoms:
            best = self.link_min_m[label]
            for gs, slabel in b.scene_geoms:
                if gs in parked:
                    continue
                dist = mujoco.mj_geomDistance(m, d, ga, gs, dmax, self._fromto)
                if dist < best:
                    best = dist
                if dist < self.min_distance_m:
                    self.min_distance_m = dist
                    self.min_distance_at = f"{label} to {slabel}"
            self.link_min_m[label] = best
        self.distance_queries += 1

    def _diverged(self) -> bool:
        """MuJoCo reset its state this step (a position, velocity or acceleration not finite or
        huge): a fault, before the reset state is taken for the arm's."""
        w = self.data.warning
        bad = {what: w[k].number for what, k in _RESETS if w[k].number}
        if not bad:
            return False
        if self._state not in (Lifecycle.ERROR, Lifecycle.FINALIZED):
            self._cmd[:] = 0.0
            self._fault(str(DriverFault(self.name, "the physics diverged (MuJoCo reset the state: "
                                        + ", ".join(f"bad {k}, {v} times" for k, v in bad.items())
                                        + "); the arm was stopped",
                                        "raise physics_rate_hz or servo_time_constant_s")))
        return True

    def _parked_geoms(self) -> set[int]:
        if not self.built.obstacles:
            return set()
        m = self.model
        out = set()
        for ob in self.built.obstacles:
            if self.data.mocap_pos[ob.mocap][2] <= PARK_M[2] / 2:
                body = int(np.flatnonzero(m.body_mocapid == ob.mocap)[0])
                out.update(int(g) for g in np.flatnonzero(m.geom_bodyid == body))
        return out

    def _move_obstacles(self, t_s: float) -> None:
        """The timed obstacles on the driver's clock: path time = time since the first command
        (the daemon's first control cycle, where its path clock starts)."""
        t = -1.0 if self._t_first_cmd is None else t_s - self._t_first_cmd
        for ob in self.built.obstacles:
            self.data.mocap_pos[ob.mocap] = PARK_M if t < ob.appear_at_s else \
                ob.velocity_m_s * (t - ob.appear_at_s)

    def _realtime(self) -> None:
        """SCHED_FIFO at thread_priority where permitted, and a 1 us timer slack (Linux)."""
        try:
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK: sleeps end on time
        except (OSError, AttributeError):
            pass
        if self.thread_priority is None:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.thread_priority))
        except (PermissionError, OSError) as e:
            log.warning("%s: SCHED_FIFO priority %d not permitted for the physics thread (%s): it "
                        "runs under the normal scheduler", self.name, self.thread_priority, e)

    # ------------------------------------------------------------------ helpers

    def _place(self, q: np.ndarray) -> None:
        d = self.data
        d.qpos[self.built.qpos_adr] = q
        d.qvel[:] = 0.0
        d.qfrc_applied[:] = 0.0
        mujoco.mj_forward(self.model, d)

    def _record(self, kind: str, qdot: np.ndarray) -> None:
        if self._log is None:
            return
        try:
            self._log.write(f"{time.monotonic():.6f},{kind},"
                            f"{float(np.max(np.abs(qdot))) if qdot.size else 0.0:.6g}\n")
        except OSError as e:  # a full disk: the commands still reach the arm, the log stops
            log.error("output stopped: %s: %s: the command_log ends there, the arm goes on",
                      self._log_path, e.strerror or e)
            self._log = None

    def _bad(self, key: str, value) -> DriverConfigError:
        return DriverConfigError(self.name, f"{key}: {value!r} is not valid (allowed: {ALLOWED[key]})")

    def _number(self, key: str, default: float, lo: float, hi: float) -> float:
        v = self.config.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not lo <= v <= hi:
            raise self._bad(key, v)
        return float(v)

    def _checked_q(self, q, key: str) -> np.ndarray:
        q = checked_configuration(self.name, self.arm, q, key, ALLOWED[key], ~self._cont)
        return np.where(self._cont, angles.wrap(q), q)
