# paper-pa10 with the best optimizer block of amsipd tune (docs/tune.md):
# study amsipd-tune in /tmp/ga/acc-pa10.journal, trial 0 of 1 complete, feasible: yes
# GA / max on this scene: p05 0.9915, mean 1.0043 (105 frames); S of the actual arm min 0.03824 (seed 1)
# measured on paper-pa10, seeds 1-5, the whole path, every 33th frame against the global exploration
# made by: amsipd tune --scene paper-pa10 --seeds 5 --trials 1 --storage /tmp/ga/acc-pa10.journal --out /tmp/ga/acc-pa10 --s-floor paper-pa10=0.02 --cache /tmp/ga/refs
name: paper-pa10
robot: /work/main/config/robots/pa10.yaml
object:
  boxes:
  - min_m:
    - -0.95
    - -0.7
    - 0.0
    max_m:
    - -0.45
    - 0.7
    - 0.3
potential:
  dh_m: 0.1
  v0: -10000
  v:
  - -10
  - -2
  - -1
path:
  kind: line
  start_m:
  - -0.7
  - -0.5
  - 0.7
  velocity_m_s:
  - 0.0
  - 0.05
  - 0.0
  duration_s: 20.0
preview_s: 2.0
control:
  clearance_m: 0.3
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
  niches: 0
  niche_radius_rad: 0.5
  seed_count: 20
  seed_starts: 20000
  planner_immigrant: false
