# The paper's planar scene (paper-planar4) with an obstacle that appears suddenly mid-path (paper,
# section 1: "once there appears an obstacle suddenly in the scene of camera, the manipulator must
# change its shape as quickly as possible"). The obstacle is ground truth like the workpiece: the
# simulated camera renders it, the report judges the arm against it.
name: paper-planar4-obstacle
robot: planar4
object:
  # Overhead workpiece: its underside runs through A and F with a block hanging down B-C-D-E.
  polygon_m:
    - [-0.50, 1.40]
    - [0.85, 1.40]
    - [0.85, 0.65]
    - [1.60, 0.65]
    - [1.60, 1.40]
    - [2.60, 1.40]
    - [2.60, 3.00]
    - [-0.50, 3.00]
potential:
  dh_m: 0.10
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: polyline
  # A, B, C, D, E, F: five straight segments of 0.75 m.
  points_m:
    - [0.10, 1.40]
    - [0.85, 1.40]
    - [0.85, 0.65]
    - [1.60, 0.65]
    - [1.60, 1.40]
    - [2.35, 1.40]
  speed_m_s: 0.075
preview_s: 10.0
obstacles:
  # A 0.1 m square 0.45 m under the workpiece's underside near the path's end F, from t = 45 s:
  # the hand at 1.98 m on E-F, its link passing 0.15 m to the left of the square, the camera's
  # view (centred 7 s of path ahead) over it. Without the obstacle the arm's hand link sweeps
  # into the square from about t = 47 s (the run of config/planar4_camera.yaml): the arm must
  # change its shape and pass the square on its left to finish the path. (An obstacle that the
  # hand passes over on the way would leave no way round: the hand link hangs from the hand.)
  - polygon_m:
      - [2.25, 0.85]
      - [2.35, 0.85]
      - [2.35, 0.95]
      - [2.25, 0.95]
    appear_at_s: 45.0
