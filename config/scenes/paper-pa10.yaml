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
# The optimizer block found by amsipd tune (docs/tune.md, "The shipped defaults"): trial 23 of
# the study in docs/tune/study.journal, the best feasible of 33 on both paper scenes; the first
# population from the 20 best shapes of a 20,000-start exploration (the reference's own size):
# the first frame was 0.87-0.96 of the maximum on four seeds of five.
optimizer:
  population: 100
  elite: 7
  tournament: 2
  crossover_rate: 0.33
  blend_alpha: 0.43
  mutation_rate: 0.77
  mutation_sigma_rad: 0.0473
  mutation_sigma_large_rad: 1.04
  large_mutation_fraction: 0.12
  random_immigrants: 31
  actual_immigrant: false
  dls_iters: 4
  selector_min_S: 0.055
  seed_count: 20
  seed_starts: 20000
