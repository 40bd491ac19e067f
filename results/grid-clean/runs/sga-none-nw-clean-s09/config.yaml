run:
  task: catheter-bend
  algo: sga
  dict: null
  generations: 50
  budget_steps: null
  seed: 9
  sams: nw-clean
  preset: paper-clean
  metric: dz
  aggregate: mean
  executor: local
  executor_options:
    max_pairs: 2250
  arch: cpu
  threads: null
  out: experiments/grid-clean/runs/sga-none-nw-clean-s09
algorithm:
  pop_size: 50
  crossover_prob: 0.9
  mutation_prob: 0.1
  gene_low: -6.283185307179586
  gene_high: 6.283185307179586
  tournament_size: 2
  generations: null
decoder:
  name: direct
  options:
    clamp: null
preset_overrides: {}
