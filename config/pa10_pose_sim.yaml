# amsipd run --config config/pa10_pose_sim.yaml
# The paper-pa10-pose scene (the PA10 experiment, eq. 26, with the hand orientation held: task
# pose) on the simulated arm, in real time. Telemetry on tcp/127.0.0.1:7447.
robot_id: pa10-pose-sim
scene: paper-pa10-pose
driver:
  name: sim_arm
  config:
    time_constant_s: 0.02     # first-order servo lag
    noise_rad: 0.0
camera:
  name: scene_camera          # perception stand-in: the workpiece from the scene
loop:
  frame_rate_hz: 33           # the camera's video rate: one GA generation per frame
  control_rate_hz: 100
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
  servo_time_constant_s: 0.02 # the servo model for the feed-forward: the simulated servo's lag
  servo_lead_gain: 0.5        # half the deadbeat lead: 0.2 mm at the corners, noise x1.8
  target_filter_s: 0.1        # the optimizer's target followed smoothly
  corner_accel_m_s2: 0.2      # the hand slows into corners and at the ends ...
  corner_speed_fraction: 0.02 # ... to 2 % of the path speed; the geometry is unchanged
  slow_error_m: 0.002         # the path clock slows above 2 mm of tracking error ...
  stop_error_m: 0.02          # ... and the arm is stopped at 20 mm (the path tolerance)
  slow_error_deg: 1.0         # the same for the TCP's orientation error: slower above 1 deg ...
  stop_error_deg: 10.0        # ... stopped at 10 deg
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
