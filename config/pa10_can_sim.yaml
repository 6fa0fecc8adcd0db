# amsipd run --config config/pa10_can_sim.yaml
# The paper's PA10 experiment (eq. 26) over CAN, with no hardware: the pa10_can driver on a
# python-can-remote hub on the loopback, and the servo simulator on the same hub, each in its own
# process. Start them in this order (drivers/pa10_can/README.md; the hub, can_remote's virtual bus
# on the channel's port, and the simulator run at SCHED_FIFO 59 and 60, above the daemon's threads):
#   python -m drivers.pa10_can.hub --config config/pa10_can_sim.yaml
#   pa10-servo-sim --config config/pa10_can_sim.yaml
#   amsipd run --config config/pa10_can_sim.yaml
# Telemetry on tcp/127.0.0.1:7447.
robot_id: pa10-can-sim
scene: paper-pa10
driver:
  name: pa10_can
  config:
    bus: {interface: remote, channel: "ws://127.0.0.1:54701/", bitrate: 1000000}
    load_limit: 0.7                      # 100 Hz: 19.8 % worst case at 1 Mbit/s
    configure_timeout_s: 2.0
    status_missing_cycles: 3
    rx_priority: 50                      # SCHED_FIFO receive thread (realtime.sched_fifo_priority)
    log: null                            # e.g. out/pa10_can.asc: every frame, python-can's writer
    sim:                                 # read by pa10-servo-sim only
      # the start shape: the best shape at A of a seed-1 exploration, the shoulder turned back
      # (S1 +43 deg), from which the hand follows the whole path (the daemon places only a
      # simulated arm itself). A real arm is brought to such a shape before the run;
      # tests/can/test_pa10_can.py checks that this one is on the path.
      initial_q_rad: [0.7550880707912315, -0.8861455055565529, 2.822451115901901,
                      0.6148182370643657, 0.6611886128546057, -0.9030738979860758,
                      -3.0041775789053142]
      time_constant_s: 0.01
control:
  # keep the body 1 cm outside the outermost band (n_k dh = 0.30 m, the scene's clearance): the
  # angles come quantized to PA10 counts and one cycle old, and a body point held at the band
  # edge flickers into band 3 (S = E - 1) on single frames
  clearance_m: 0.31
camera:
  name: scene_camera          # perception stand-in: the workpiece from the scene
loop:
  frame_rate_hz: 33           # the camera's video rate: one GA generation per frame
  control_rate_hz: 100        # the PA10 driver paces its bus by it (hal.Clocked: the daemon tells it)
  optimizer_stale_s: 0.5      # older optimizer result: hold the shape, keep tracking the hand
  state_stale_s: 0.1          # older arm state: stop the arm
  stats_interval_s: 10
  control_isolation: process  # the control loop and the driver in a process of their own (docs: daemon)
supervisor:                   # how long a part may show no life before the arm is stopped (s)
  control_s: 0.2
  frames_s: 0.3
  optimizer_s: 0.3
  camera_s: 0.3
  telemetry_s: 0.4
  start_timeout_s: 120        # the optimizer loading (or, on a cold numba cache, compiling) its kernels
tracking:                     # keeping the hand on the path (docs/daemon.md, "Tracking")
  servo_time_constant_s: 0.01  # the servo model for the feed-forward: the servo simulator's lag
  servo_lead_gain: 0.5        # half the deadbeat lead
  target_filter_s: 0.1        # the optimizer's target followed smoothly
  corner_accel_m_s2: 0.2      # the hand slows into corners and at the ends ...
  corner_speed_fraction: 0.02 # ... to 2 % of the path speed; the geometry is unchanged
  slow_error_m: 0.002         # the path clock slows above 2 mm of tracking error ...
  stop_error_m: 0.02          # ... and the arm is stopped at 20 mm (the path tolerance)
  held_limit_s: 2.0           # ... or when the clock has waited 2 s
optimizer:
  isolation: process          # its own GIL: measured in bench/bench_loop.py (docs/notes.md)
realtime:
  sched_fifo_priority: 50     # control thread (frame loop one below); a warning where not permitted
  mlockall: false
  gc_freeze: true
  switch_interval_s: 0.0001   # GIL hand-over to a waking loop within 0.1 ms
telemetry:
  mode: peer
  listen: [tcp/127.0.0.1:7447]
  connect: []
  every_n_frames: 1
