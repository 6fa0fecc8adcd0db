# panda-box (docs/robots.md) with a tool and its pose held (issue 28): a tool 0.10 m along the
# flange's z axis (the TCP), held pointing straight down at the box (its z axis -z of the base)
# all along the same line, 0.30 m above the box. The yaw about the vertical is the tool's as at
# rpy (180, 0, 0): its x axis along the base's x. Task pose: 6 rows, 1 DoF of self-motion left.
#
# Where the margins are (python bench/scene_margins.py --scene panda-box-pose --beam 0
# --orientation 180,0,0 --orientation 180,0,90 --orientation 180,0,-90; a shape held on the
# pose at 41 points of the line, tracked through the self-motion): smallest joint-limit margin
# 48.7 deg (panda_joint3, mid-line), smallest S 0.342 (at the end; E of the pose task's
# self-motion, U 0), specified points at least 0.325 m from the box, the chain through the
# joint origins at least 0.300 m (the TCP itself). Yaw 90 gives the same margins (48.7 deg,
# S 0.339), yaw -90 only 25.0 deg (panda_joint1 at the start).
name: panda-box-pose
robot: panda
tool: {xyz_m: [0.0, 0.0, 0.10], rpy_deg: [0.0, 0.0, 0.0]}
task: pose
object:
  boxes:
    - {min_m: [0.30, -0.50, 0.00], max_m: [0.70, 0.50, 0.20]}
potential:
  dh_m: 0.08
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: line
  start_m: [0.50, -0.30, 0.50]
  velocity_m_s: [0.0, 0.03, 0.0]
  duration_s: 20.0
  orientation: {rpy_deg: [180.0, 0.0, 0.0]}
preview_s: 2.0
control:
  # S is E (0.3-0.4 here) while no specified point is in a band, and one point in the outermost
  # band (v3 = -1) already makes it negative: keep the body out of all the bands (3 x 0.08 m)
  clearance_m: 0.24
