# paper-planar4 with the best optimizer block of amsipd tune (docs/tune.md):
# study amsipd-tune in docs/tune/study.journal, trial 23 of 33 complete, feasible: yes
# GA / max on this scene: p05 0.9668, mean 0.9971 (105 frames); S of the actual arm min 3.143 (seed 1)
# measured on paper-planar4, paper-pa10, seeds 1-5, 661 frames, every 33th frame against the global exploration
# made by: amsipd tune --scene paper-planar4 --scene paper-pa10 --seeds 5 --frames 661 --trials 33 --storage docs/tune/study.journal --out docs/tune --s-floor paper-planar4=2.5 --s-floor paper-pa10=0.02
name: paper-planar4
robot: /work/wt-tune/config/robots/planar4.yaml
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
