"""The CAN safety tests can fail: break each guarded piece of the driver or the simulator once,
run the tests that guard it, expect a failure, restore the file.

    .venv/bin/python tests/can/can_sabotage.py [FIRST_CASE]

Not collected by pytest (it runs pytest itself); exits 1 if a broken piece went unnoticed."""
import subprocess, sys
ROOT = str(__import__("pathlib").Path(__file__).resolve().parents[2])
PY = f"{ROOT}/.venv/bin/python" if __import__("os").path.exists(f"{ROOT}/.venv/bin/python") else sys.executable
D, LI, S = "drivers/pa10_can/driver.py", "drivers/pa10_can/listener.py", "drivers/pa10_can/servos.py"
CASES = [
 ("driver ignores alarms", D, [("alarms = [j for j, w in enumerate(words) if w & p.ST_ALARMS]", "alarms = []")],
  "three_missed or an_alarm or angle_limit"),
 ("driver ignores missing statuses", D, [("        if self._cycles:\n            now, limit =", "        if False:\n            now, limit =")],
  "stops_answering"),
 ("missing status: every sync counts (no on-time rule)", D, [("            if self._sync_on_time[k] and self._sync_t[k] <= due:", "            if True:")],
  "stall_of_the_driver"),
 ("missing status: a sync just sent counts", D, [("self._sync_t[k] <= due:", "self._sync_t[k] <= now:")],
  "stops_answering_faults"),
 ("missing status: late syncs count", D, [("self._sync_on_time[k] = not cycle or t - self._last_sync_t <= ON_TIME_PERIODS * self.period_s", "self._sync_on_time[k] = 1")],
  "stall_of_the_driver"),
 ("driver ignores a second node", D, [("        if text is not None:\n            raise DriverFault", "        if False:\n            raise DriverFault")],
  "second_node"),
 ("listener takes controller frames", LI, [("        if i in CONTROLLER_IDS:", "        if False:")],
  "second_node and (sync or control or commands)"),
 ("listener takes a second status of a sync", LI, [("        if self._answered[e] & bit:", "        if False:")],
  "second_node and statuses"),
 ("listener takes statuses it did not ask for", LI, [("        if not self._asked[e]:", "        if False:")],
  "driver_listener"),
 ("fault without STOP", D, [("                self._send(self._codec.control_frame(p.CTRL_STOP, self.session))\n            self._send_cycle", "                pass\n            self._send_cycle")],
  "three_missed or an_alarm or stops_answering or daemon_on_the_can"),
 ("stop keeps the brake released", D, [("self._send_cycle(p.MODE_HOLD, [0] * p.N_AXES)", "self._send_cycle(p.MODE_RUN, [0] * p.N_AXES)")],
  "an_alarm or deactivate"),
 ("no over-speed fault", D, [("over = np.abs(qdot_rad_s) > VELOCITY_TOLERANCE * self.vmax_rad_s", "over = np.zeros(7, bool)")],
  "lifecycle and virtual"),
 ("no clamp", D, [("p.speed_counts(min(max(v, -m), m))", "p.speed_counts(v)")],
  "independent_client and virtual"),
 ("alive counter stuck", D, [("self._alive = (self._alive + 1) & 0xFF", "self._alive = self._alive")],
  "independent_client and virtual"),
 ("listener keeps stale statuses", LI, [('            return "stale"  #', '            pass  #')],
  "driver_listener"),
 ("listener keeps implausible statuses", LI, [('            return "out_of_range"', '            pass')],
  "driver_listener or malformed_frames_on_a_live_bus"),
 ("driver blind to a dead bus", D, [('            raise DriverFault(self.name, f"bus error: sending', '            return\n            raise DriverFault(self.name, f"bus error: sending'),
                                     (LI, "        if self.error is None:\n            self.error = exc", "        if False:\n            self.error = exc"),
                                     ("        if self._cycles:\n            now, limit =", "        if False:\n            now, limit =")],
  "going_away"),
 ("servo watchdog off", S, [("if self.missed[j] >= self.watchdog_cycles:", "if False:"), ("if (self.armed & late).any():", "if False:")],
  "three_missed or going_away or daemon_on_the_can"),
 ("servo takes stale alive counters", S, [("        if last is not None and not 0 < (alive - last) & 0xFF < 128:", "        if False:")],
  "stale_alive_counter or malformed_frames_on_a_live_bus"),
 ("servo passes its angle limits", S, [("            self.q = np.clip(self.q, self.lower, self.upper)\n", "")],
  "angle_limit or simulator_counts"),
 ("servo takes any session", S, [("        if session != self.session[j]:", "        if False:")],
  "refuses_a_second"),
 ("servo takes two commands in a cycle", S, [("        if self._pending[j] is not None:  # a second command", "        if False:  # a second command")],
  "two_commands"),
 ("servo lets a second controller enter", S, [("        if other or session == 0:", "        if session == 0:")],
  "binds_the_session"),
 ("servo obeys over-speed", S, [("        if abs(speed) > OVER_SPEED * self.vmax[j] * p.SPEED_COUNTS_PER_RAD_S:", "        if False:")],
  "simulator_counts or over_speed"),
]
bad = 0
for name, f, subs, k in CASES[int(sys.argv[1]) if len(sys.argv) > 1 else 0:]:
    broken = {}  # path: its broken text; a substitution (a, b) is in the case's file, (file, a, b) in file
    for sub in subs:
        path = f"{ROOT}/{sub[0] if len(sub) == 3 else f}"
        a, b = sub[-2:]
        s = broken.get(path) or open(path).read()
        assert a in s, (name, a)
        broken[path] = s.replace(a, b)
    origs = {path: open(path).read() for path in broken}
    for path, s in broken.items():
        open(path, "w").write(s)
    try:
        r = subprocess.run([PY, "-m", "pytest", "tests/can/test_pa10_can.py",
                            "tests/can/test_pa10_can_rogue.py", "-q", "-x",
                            "-p", "no:cacheprovider", "-k", k], cwd=ROOT, capture_output=True, text=True, timeout=600)
    finally:
        for path, orig in origs.items():
            open(path, "w").write(orig)
    last = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-200:]
    ok = r.returncode != 0
    bad += not ok
    print(f"{'caught' if ok else 'MISSED'}: {name}: {last}", flush=True)
sys.exit(1 if bad else 0)
