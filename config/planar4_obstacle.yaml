# amsipd run --config config/planar4_obstacle.yaml
# config/planar4_camera.yaml with an obstacle that appears in the camera's view at t = 45 s
# where the arm's hand link would pass (config/scenes/paper-planar4-obstacle.yaml): the camera
# sees it, the object map takes it, the optimizer and the safety layer avoid it. The report
# judges the arm against the scene file's workpiece and obstacle. Telemetry on tcp/127.0.0.1:7447.
robot_id: planar4-obstacle
scene: paper-planar4-obstacle
driver:
  name: sim_arm
  config:
    time_constant_s: 0.02     # first-order servo lag
    noise_rad: 0.0
camera:
  name: sim_camera            # renders the scene file's workpiece as the camera on the hand sees it
  calibration: cameras/sim_camera.yaml  # amsipd calibrate on cameras/sim_camera_chessboard.png
  config:
    view_w_m: 1.6             # 640 x 480 px over 1.6 x 1.2 m: 2.5 mm per pixel
    height_m: 1.0
    noise_sigma: 3.0          # grey levels
    blur_sigma_px: 0.8
    light_gradient: 0.3       # uneven light
  lookahead_s: 7.0            # the view is centred 7 s of path ahead of the hand: r_d(t*) (10 s)
                              # in view, and the hand (0.53 m back) too, around corners as well
  hold_s: 1.0                 # no usable frame for 1 s: the map is held and the arm slows to a stop
  uniform_level: 130          # a frame with no edge: object if darker than this
  map:                        # what the camera has seen, over the arm's work plane
    origin_m: [-1.0, -0.5]
    size_m: [4.5, 4.0]
    cell_m: 0.005
    margin_m: 0.05
    # What the site knows to be free: the map outside the workpiece's envelope (everything
    # at or above 1.30 m, and the block's box x 0.75..1.70 m down to 0.55 m). Inside the
    # envelope only what the camera has seen is free: the safety layer keeps the arm out of the
    # rest, and the arm stands still while any point of it is there (docs: camera).
    known_free_m:
      - [[-1.0, -0.5], [3.5, -0.5], [3.5, 1.30], [1.70, 1.30], [1.70, 0.55], [0.75, 0.55],
         [0.75, 1.30], [-1.0, 1.30]]
control:
  clearance_margin_m: 0.01    # the map's distances are good to about half a cell (5 mm cells):
  hand_clearance_m: 0.004     # margins for that, on the body and on the hand link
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
