# KUKA LBR iiwa 14 R820 from its kinematic URDF (iiwa14.urdf: where each number comes from).
# The chain base_link (the mounting flange) -> tool0 (the tool flange, the hand point).
# Joint limits: the URDF's (KUKA's data sheet); override one with
#   limits: {joint_a4: {position_limits_deg: [-110, 110]}}
name: iiwa14
kind: urdf
urdf: iiwa14.urdf
base_link: base_link
tip_link: tool0
# AMSI points: the elbow (A4, link_4) and the wrist (A6, link_6); ranks computed at load.
amsi_points: [link_4, link_6]
specified_points:
  per_link: 10
  links:
    - {from_link: link_2, to_link: link_4}                          # upper arm (A2 -> A4)
    - {from_link: link_4, to_link: link_6}                          # forearm (A4 -> A6)
    - {from_link: link_6, to_link: tool0, penetration_only: true}   # hand link (A6 -> flange)
