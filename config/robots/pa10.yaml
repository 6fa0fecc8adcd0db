# Mitsubishi PA10-7C, standard DH (docs/spec.md section 4). Hand = origin of frame 7.
# Velocity limits are not published reliably: conservative defaults (docs/spec.md section 5).
name: pa10
kind: dh
dh:
  - {alpha_deg: -90, a_m: 0.0, d_m: 0.317}
  - {alpha_deg:  90, a_m: 0.0, d_m: 0.0}
  - {alpha_deg: -90, a_m: 0.0, d_m: 0.45}
  - {alpha_deg:  90, a_m: 0.0, d_m: 0.0}
  - {alpha_deg: -90, a_m: 0.0, d_m: 0.48}
  - {alpha_deg:  90, a_m: 0.0, d_m: 0.0}
  - {alpha_deg:   0, a_m: 0.0, d_m: 0.07}
joints:
  - {name: S1, position_limits_deg: [-177, 177], velocity_limit_rad_s: 1.0}
  - {name: S2, position_limits_deg: [-91, 91], velocity_limit_rad_s: 1.0}
  - {name: S3, position_limits_deg: [-174, 174], velocity_limit_rad_s: 1.0}
  - {name: E1, position_limits_deg: [-137, 137], velocity_limit_rad_s: 1.0}
  - {name: E2, position_limits_deg: [-255, 255], velocity_limit_rad_s: 2.0}
  - {name: W1, position_limits_deg: [-165, 165], velocity_limit_rad_s: 2.0}
  - {name: W2, position_limits_deg: [-255, 255], velocity_limit_rad_s: 2.0}
# AMSI points: the elbow (origin of frame 3) and the wrist (origin of frame 5); ranks (2, 2).
amsi_points: [3, 5]
specified_points:
  per_link: 10
  links:
    - {from_frame: 1, to_frame: 3}                          # upper arm
    - {from_frame: 3, to_frame: 5}                          # forearm
    - {from_frame: 5, to_frame: 7, penetration_only: true}  # hand link
