# The paper's planar simulation (sections 6.3-6.4), as reconstructed in docs/spec.md section 4.
name: paper-planar4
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
