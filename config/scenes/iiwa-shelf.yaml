# The LBR iiwa 14 R820 reaching into a shelf: the hand along a line 7 cm inside the shelf's
# front, between a cabinet top below it and a board above it, so that the forearm comes in
# between them and the elbow has to keep out of both boards' bands.
name: iiwa-shelf
robot: iiwa14
object:
  boxes:
    - {min_m: [0.55, -0.70, 0.00], max_m: [0.95, 0.70, 0.30]}   # the cabinet below
    - {min_m: [0.55, -0.70, 0.85], max_m: [0.95, 0.70, 0.90]}   # the board above
    - {min_m: [0.95, -0.70, 0.00], max_m: [1.00, 0.70, 0.90]}   # the back
potential:
  dh_m: 0.06
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: line
  start_m: [0.62, -0.35, 0.575]
  velocity_m_s: [0.0, 0.035, 0.0]
  duration_s: 20.0
preview_s: 2.0
control:
  clearance_m: 0.18
