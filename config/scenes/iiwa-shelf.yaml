# The LBR iiwa 14 R820 reaching into a shelf of boxes: the hand along a line 7 cm inside the
# shelf's front, between the cabinet top below it and the board above it, past a box that
# stands on the cabinet top behind the middle of the path. The forearm comes in between the
# boards, and the elbow and wrist have to keep out of the boards' and the box's bands: the
# shape that suits the ends of the path does not suit its middle (without the safety layer the
# arm is dragged into the box's bands there: docs/robots.md).
name: iiwa-shelf
robot: iiwa14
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
preview_s: 2.0
control:
  clearance_m: 0.18  # out of all the bands (3 x 0.06 m): S is about E (0.13-0.15) at best
