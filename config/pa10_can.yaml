# amsipd run --config config/pa10_can.yaml
# The paper's PA10 experiment (eq. 26) on a PA10 behind a CAN bus: SocketCAN vcan0 here (a real
# adapter: change driver.config.bus only, e.g. channel can0). The servo controller (or a gateway
# to its ARCNET link, or pa10-servo-sim on vcan0) answers on the same bus; bring the arm to the
# start shape first (drivers/pa10_can/README.md). Telemetry on tcp/127.0.0.1:7447.
robot_id: pa10-can
scene: paper-pa10
driver:
  name: pa10_can
  config:
    bus: {interface: socketcan, channel: vcan0, bitrate: 1000000}
    load_limit: 0.7                      # 100 Hz: 19.8 % worst case at 1 Mbit/s
    configure_timeout_s: 2.0
    status_missing_cycles: 3
    rx_priority: 50                      # SCHED_FIFO receive thread (realtime.sched_fifo_priority)
    log: null                            # e.g. out/pa10_can.asc: every frame, python-can's writer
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
  servo_time_constant_s: 0.02  # the servo model for the feed-forward: measure the real PA10's (docs/daemon.md, "Tracking")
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
