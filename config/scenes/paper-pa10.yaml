# The paper's PA10 experiment (section 7, eq. 26), as reconstructed in docs/spec.md section 4.
name: paper-pa10
robot: pa10
object:
  boxes:
    - {min_m: [-0.95, -0.70, 0.00], max_m: [-0.45, 0.70, 0.30]}
potential:
  dh_m: 0.10
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: line
  start_m: [-0.70, -0.50, 0.70]
  velocity_m_s: [0.0, 0.05, 0.0]
  duration_s: 20.0
preview_s: 2.0
control:
  # S of the PA10 is only ~0.05-0.08, so one specified point in the outermost band (v3 = -1)
  # already makes S negative: keep the body out of all the bands, not only the nearest one.
  clearance_m: 0.30
