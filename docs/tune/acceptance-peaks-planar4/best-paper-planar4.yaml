# paper-planar4 with the best optimizer block of amsipd tune (docs/tune.md):
# study amsipd-tune in /tmp/ga/acc-p4.journal, trial 0 of 1 complete, feasible: yes
# GA / max on this scene: p05 0.9997, mean 1.0018 (255 frames); S of the actual arm min 2.74 (seed 2)
# measured on paper-planar4, seeds 1-5, the whole path, every 33th frame against the global exploration
# made by: amsipd tune --scene paper-planar4 --seeds 5 --trials 1 --storage /tmp/ga/acc-p4.journal --out /tmp/ga/acc-p4 --s-floor paper-planar4=2.5 --cache /tmp/ga/refs
name: paper-planar4
robot: /work/main/config/robots/planar4.yaml
object:
  polygon_m:
  - - -0.5
    - 1.4
  - - 0.85
    - 1.4
  - - 0.85
    - 0.65
  - - 1.6
    - 0.65
  - - 1.6
    - 1.4
  - - 2.6
    - 1.4
  - - 2.6
    - 3.0
  - - -0.5
    - 3.0
potential:
  dh_m: 0.1
  v0: -10000
  v:
  - -10
  - -2
  - -1
path:
  kind: polyline
  points_m:
  - - 0.1
    - 1.4
  - - 0.85
    - 1.4
  - - 0.85
    - 0.65
  - - 1.6
    - 0.65
  - - 1.6
    - 1.4
  - - 2.35
    - 1.4
  speed_m_s: 0.075
preview_s: 10.0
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
  niches: 0
  niche_radius_rad: 0.5
  seed_count: 1
  seed_starts: null
  planner_immigrant: true
