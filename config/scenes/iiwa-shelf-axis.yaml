# iiwa-shelf (docs/robots.md) with the tool axis held (issue 28): the tool flange's z axis held
# horizontal, pointing into the shelf (+x of the base) along the same line 7 cm inside the
# shelf's front, between the cabinet top and the board above, past the box on the cabinet top.
# Task axis: the TCP's position and its z axis (5 rows); the roll about the axis is free, so 2
# DoF of self-motion are left. The hand comes in level, the wrist stays in front of the shelf.
#
# Where the margins are (python bench/scene_margins.py --scene iiwa-shelf-axis --beam 0; a
# shape held on the task at 41 points of the line, tracked through the self-motion): smallest
# joint-limit margin 22.1 deg (joint_a4, mid-line), smallest S 0.415 (at the end; E of the
# axis task's self-motion, U 0), specified points at least 0.204 m from the boxes (at the
# start; clearance 0.18), the chain through the joint origins at least 0.148 m (the TCP itself,
# 0.08 m in front of and 0.125 m above the box on the cabinet top as it passes it).
name: iiwa-shelf-axis
robot: iiwa14
task: axis
object:
  boxes:
    - {min_m: [0.55, -0.70, 0.00], max_m: [0.95, 0.70, 0.30]}   # the cabinet below
    - {min_m: [0.55, -0.70, 0.85], max_m: [0.95, 0.70, 0.90]}   # the board above
    - {min_m: [0.95, -0.70, 0.00], max_m: [1.00, 0.70, 0.90]}   # the back
    - {min_m: [0.70, -0.12, 0.30], max_m: [0.95, 0.12, 0.45]}   # a box on the cabinet top
potential:
  dh_m: 0.06
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: line
  start_m: [0.62, -0.35, 0.575]
  velocity_m_s: [0.0, 0.035, 0.0]
  duration_s: 20.0
  axis: [1.0, 0.0, 0.0]
preview_s: 2.0
control:
  clearance_m: 0.18
