# The optimizer block shipped before issue 21's study (the schema's defaults then): what
# bench/bench_ga.py times the new block against (--block before=docs/tune/ga-before.yaml).
optimizer:
  population: 200
  elite: 4
  tournament: 2
  crossover_rate: 0.7
  blend_alpha: 0.25
  mutation_rate: 0.5
  mutation_sigma_rad: 0.02
  mutation_sigma_large_rad: 0.5
  large_mutation_fraction: 0.2
  random_immigrants: 20
  actual_immigrant: true
  dls_iters: 4
  selector_min_S: 0.0  # the chain selector's floor: not a field before issue 21 (0 is how it behaved)
