run:
  task: catheter-bend
  algo: random
  dict: null
  generations: 100000
  budget_steps: 26400
  seed: 2
  sams: authors
  preset: paper
  metric: dz
  aggregate: mean
  executor: local
  executor_options: {}
  arch: cpu
  threads: null
  out: experiments/baselines/runs/random-none-authors-s02
algorithm:
  pop_size: 20
  low: 0.0
  high: 1.0
decoder:
  name: direct
  options:
    clamp: null
preset_overrides: {}
