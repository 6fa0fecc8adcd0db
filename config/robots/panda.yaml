# Franka Emika Panda from its kinematic URDF (panda.urdf: where each number comes from).
# The chain panda_link0 (the mounting flange) -> panda_link8 (the arm's flange, the hand point).
# Joint limits: the URDF's (Franka's published ones); override one with
#   limits: {panda_joint4: {position_limits_deg: [-170, -5], velocity_limit_rad_s: 1.0}}
name: panda
kind: urdf
urdf: panda.urdf
base_link: panda_link0
tip_link: panda_link8
# AMSI points: the elbow (joint 4's position, panda_link4) and the wrist (joints 5 and 6 meet
# at panda_link5 = panda_link6); ranks computed at load (docs/spec.md section 1).
amsi_points: [panda_link4, panda_link6]
specified_points:
  per_link: 10
  links:
    - {from_link: panda_link2, to_link: panda_link4}                          # upper arm
    - {from_link: panda_link4, to_link: panda_link6}                          # forearm
    - {from_link: panda_link6, to_link: panda_link8, penetration_only: true}  # hand link
