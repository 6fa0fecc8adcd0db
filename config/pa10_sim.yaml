# amsipd run --config config/pa10_sim.yaml
# The paper's PA10 experiment (eq. 26) on the simulated arm, in real time. Telemetry on tcp/127.0.0.1:7447.
robot_id: pa10-sim
scene: paper-pa10
driver:
  name: pa10_sim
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
optimizer:
  isolation: process          # its own GIL: measured in bench/bench_loop.py (README)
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
