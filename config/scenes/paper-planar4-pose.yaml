# The paper's planar scene (sections 6.3-6.4, docs/spec.md section 4) with the hand's angle
# held (issue 28): the hand link held pointing straight up (90 deg from the base's x axis) into
# the workpiece's underside along the path A-B-C-D-E-F. Task pose: the hand's position and angle
# (3 rows), 1 DoF of self-motion left (the wrist, frame 3, is fixed by the hand's pose: its AMSI
# rank is 0).
#
# 90 deg is the one angle whose hand link stays out of the block on both of its vertical faces
# (any lean puts it inside the block on B-C or on D-E), and on the paper's path it would lie ON
# those faces: clearance 0, the first rounding inwards a penetration (S -69999.5 at E on the
# paper's vertices). So B-C and D-E run 0.02 m off the faces (x = 0.83 and 1.62 instead of
# 0.85 and 1.60); the rest is the paper's path (A-B and E-F along the underside, C-D along
# the block's bottom face, extended by the 0.02 m at each end).
#
# Where the margins are (python bench/scene_margins.py --scene paper-planar4-pose --samples 81
# --beam 0; a shape held on the task at 81 points of the path, tracked through the
# self-motion): smallest joint-limit margin 14.6 deg (q1, at t = 14.4 s on B-C), smallest S
# 1.09 (at F), the specified points at least 0.299 m from the workpiece (t = 9.4 s, at B).
name: paper-planar4-pose
robot: planar4
task: pose
object:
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
  points_m:
    - [0.10, 1.40]
    - [0.83, 1.40]
    - [0.83, 0.65]
    - [1.62, 0.65]
    - [1.62, 1.40]
    - [2.35, 1.40]
  speed_m_s: 0.075
  orientation: {angle_deg: 90.0}
preview_s: 10.0
