# amsipd run --config config/pa10_ros2_dds.yaml
# The paper's PA10 experiment (eq. 26) on a ros2_control robot over real rclpy, on the RMW the
# lab runs (RMW_IMPLEMENTATION; Fast DDS when unset, as ROS 2 ships): the ros2_control driver
# streams joint velocities to a JointGroupVelocityController and reads /joint_states as any ROS 2
# node does, no router. Needs rclpy: a sourced ROS 2, or `pip install 'amsipd[ros2-rclpy]'`.
# Discovery on the local host only (LOCALHOST; on Fast DDS the driver's profile
# drivers/ros2_control/fastdds_loopback.xml: UDP on 127.0.0.1, no shared memory). Start in this
# order (drivers/ros2_control/README.md, which says how to set up a real ros2_control robot):
#   amsipd-ros2-robot --config config/pa10_ros2_dds.yaml      # the stand-in robot (rclpy)
#   amsipd run --config config/pa10_ros2_dds.yaml
# ROS_DOMAIN_ID from the environment (0 when unset) for the driver, the stand-in and the
# daemon's own topics /amsip/pa10_ros2_dds/{joint_states,hand_pose,path,job_state}.
robot_id: pa10-ros2-dds
scene: paper-pa10
driver:
  name: ros2_control
  config:
    backend: rclpy                       # real rclpy (zenoh: rmw_zenoh through a router)
    discovery_range: LOCALHOST           # ROS_AUTOMATIC_DISCOVERY_RANGE (the environment's wins)
    joint_states_topic: /joint_states    # the joint_state_broadcaster's; matched by joint name
    command_topic: /forward_velocity_controller/commands
    command_joints: [S1, S2, S3, E1, E2, W1, W2]   # the controller's `joints`, in its order
    state_timeout_s: 0.2                 # an older joint state is a fault (zeros sent)
    configure_timeout_s: 5.0
    sim:                                 # read by amsipd-ros2-robot only
      # the start shape of config/pa10_can_sim.yaml (the best shape at A of a seed-1
      # exploration, the shoulder turned back); a real arm is brought to it before the run
      initial_q_rad: [0.7550880707912315, -0.8861455055565529, 2.822451115901901,
                      0.6148182370643657, 0.6611886128546057, -0.9030738979860758,
                      -3.0041775789053142]
      time_constant_s: 0.01
control:
  # keep the body 1 cm outside the outermost band (n_k dh = 0.30 m, the scene's clearance), as
  # over CAN: the angles come up to one state period old, and a body point held at the band
  # edge flickers into band 3 (S = E - 1) on single frames
  clearance_m: 0.31
camera:
  name: scene_camera          # perception stand-in: the workpiece from the scene
loop:
  frame_rate_hz: 33           # the camera's video rate: one GA generation per frame
  control_rate_hz: 100        # one command on the topic per cycle
  optimizer_stale_s: 0.5      # older optimizer result: hold the shape, keep tracking the hand
  state_stale_s: 0.2          # older arm state: stop the arm (states every 10 ms, a stall of the
                              # robot's process or the router's on this machine up to 80 ms)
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
  servo_time_constant_s: 0.01  # the servo model for the feed-forward: the stand-in's lag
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
  listen: [tcp/127.0.0.1:7448]
  connect: []
  every_n_frames: 1
  ros2:                          # the daemon's own topics, as an rclpy node of its own
    enabled: true
    backend: rclpy
    discovery_range: localhost
