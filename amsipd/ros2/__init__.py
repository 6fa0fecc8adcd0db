"""The daemon's ROS 2 stage (:mod:`.stage` opens it as ``telemetry.ros2`` says): the names of its
topics (:mod:`.topics`), Paths taken as jobs and the job state (:mod:`.path_job`), and two
backends with the same calls (:mod:`.base`): rmw_zenoh's wire form on a Zenoh session
(:mod:`.publisher`, on :mod:`ros2_zenoh`) and an rclpy node on the environment's RMW
(:mod:`.rclpy_node`, its environment :mod:`.rclpy_env`). The viewing stage
(:mod:`amsipd.runtime.viewing`) feeds it."""
