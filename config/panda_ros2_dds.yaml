# amsipd run --config config/panda_ros2_dds.yaml
# The panda-box-pose scene (the tool 0.10 m along the flange, held pointing straight down at the
# box: task pose) on a ros2_control Panda over real rclpy (RMW_IMPLEMENTATION; Fast DDS when
# unset): the franka_ros2 / ros2_control joint names (panda_joint1..7, the URDF's), a
# JointGroupVelocityController on /forward_velocity_controller/commands, /joint_states from the
# joint_state_broadcaster. Needs rclpy (a sourced ROS 2, or amsipd[ros2-rclpy]). LOCALHOST
# discovery. Start in this order (drivers/ros2_control/README.md):
#   amsipd-ros2-robot --config config/panda_ros2_dds.yaml --robot config/robots/panda.yaml
#   amsipd run --config config/panda_ros2_dds.yaml
robot_id: panda-ros2-dds
scene: panda-box-pose
driver:
  name: ros2_control
  config:
    backend: rclpy
    discovery_range: LOCALHOST           # ROS_AUTOMATIC_DISCOVERY_RANGE (the environment's wins)
    joint_states_topic: /joint_states
    command_topic: /forward_velocity_controller/commands
    command_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
                     panda_joint6, panda_joint7]
    state_timeout_s: 0.2                 # an older joint state is a fault (zeros sent)
    configure_timeout_s: 5.0
    sim:                                 # read by amsipd-ros2-robot only
      # the daemon's start shape of panda-box-pose (start_configuration, seed 0); a real arm is
      # brought to it before the run
      initial_q_rad: [-1.764697721513414, 0.5060262423176375, 1.5905402923682952,
                      -1.5077027678020485, -0.5070818477437615, 1.5060508480892403,
                      -0.2072571519561831]
      time_constant_s: 0.02
camera:
  name: scene_camera          # perception stand-in: the workpiece from the scene
loop:
  frame_rate_hz: 33           # the camera's video rate: one GA generation per frame
  control_rate_hz: 100
  optimizer_stale_s: 0.5      # older optimizer result: hold the shape, keep tracking the hand
  state_stale_s: 0.2          # older arm state: stop the arm (states every 10 ms over DDS)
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
  ros2:                       # the daemon's own topics, as an rclpy node of its own
    enabled: true
    backend: rclpy
    discovery_range: localhost
