# Planar 4-link arm of the paper's simulation (section 6.3; docs/spec.md section 4).
# Frame k is the end of link k; frame 4 is the hand.
name: planar4
kind: planar
links_m: [1.0, 1.0, 1.0, 1.0]
joints:
  - {name: q1, position_limits_deg: [-180, 180], velocity_limit_rad_s: 1.0}
  - {name: q2, position_limits_deg: [-180, 180], velocity_limit_rad_s: 1.0}
  - {name: q3, position_limits_deg: [-180, 180], velocity_limit_rad_s: 1.0}
  - {name: q4, position_limits_deg: [-180, 180], velocity_limit_rad_s: 1.0}
# AMSI points: the ends of links 1..n-1 (structural ranks (1, 2, 1)).
amsi_points: [1, 2, 3]
# Specified points s_ij: per_link points at fractions (j - 0.5)/per_link along each link.
# The hand link only counts penetration (docs/spec.md section 1).
specified_points:
  per_link: 10
  links:
    - {from_frame: 0, to_frame: 1}
    - {from_frame: 1, to_frame: 2}
    - {from_frame: 2, to_frame: 3}
    - {from_frame: 3, to_frame: 4, penetration_only: true}
