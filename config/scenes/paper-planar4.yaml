# The paper's planar simulation (sections 6.3-6.4), as reconstructed in docs/spec.md section 4.
name: paper-planar4
robot: planar4
object:
  # Overhead workpiece: its underside runs through A and F with a block hanging down B-C-D-E.
  polygon_m:
    - [-0.50, 1.40]
    - [0.85, 1.40]
    - [0.85, 0.65]
    - [1.60, 0.65]
    - [1.60, 1.40]
    - [2.60, 1.40]
    - [2.60, 3.00]
    - [-0.50, 3.00]
potential:
  dh_m: 0.10
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: polyline
  # A, B, C, D, E, F: five straight segments of 0.75 m.
  points_m:
    - [0.10, 1.40]
    - [0.85, 1.40]
    - [0.85, 0.65]
    - [1.60, 0.65]
    - [1.60, 1.40]
    - [2.35, 1.40]
  speed_m_s: 0.075
preview_s: 10.0
# The optimizer block found by amsipd tune (docs/tune.md, "The shipped defaults"): trial 28 of
# the study in docs/tune/study.journal, the one of its best that kept S of the actual arm
# >= 2.5 on the whole path (the study's best, trial 23, did not: 2.43 at t = 23 s); and the
# planner's three best peaks, refined, in the generation of each re-planning frame (the frames
# where the maximum jumped to another peak were 0.96-0.98 of it).
optimizer:
  population: 60
  elite: 3
  tournament: 3
  crossover_rate: 0.75
  blend_alpha: 0.41
  mutation_rate: 0.73
  mutation_sigma_rad: 0.0232
  mutation_sigma_large_rad: 1.67
  large_mutation_fraction: 0.41
  random_immigrants: 5
  actual_immigrant: false
  dls_iters: 4
  selector_min_S: 0.055
  planner_immigrant: true
