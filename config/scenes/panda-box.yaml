# The PA10 experiment's task (docs/spec.md section 4, eq. 26) sized for the Franka Panda's reach:
# the hand along a straight line over a box on the floor in front of the arm, with the box's
# potential bands. The PA10's hand runs 0.40 m above its box with 0.30 m of bands, 0.94 m from
# its shoulder at the ends (its reach: 1.0 m); the Panda's runs 0.30 m above the box with 0.24 m
# of bands, 0.62 m from its shoulder (joint 2, 0.333 m up) at the ends (its reach: 0.86 m).
name: panda-box
robot: panda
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
preview_s: 2.0
control:
  # S is of the order of E (about 0.01 here), so one specified point in the outermost band
  # (v3 = -1) makes it negative: keep the body out of all the bands (3 x 0.08 m)
  clearance_m: 0.24
