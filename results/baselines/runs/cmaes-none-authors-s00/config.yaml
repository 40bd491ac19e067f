run:
  task: catheter-bend
  algo: cmaes
  dict: null
  generations: 100000
  budget_steps: 26400
  seed: 0
  sams: authors
  preset: paper
  metric: dz
  aggregate: mean
  executor: local
  executor_options: {}
  arch: cpu
  threads: null
  out: experiments/baselines/runs/cmaes-none-authors-s00
algorithm:
  pop_size: 20
  sigma0: 0.25
  x0: null
  diagonal: true
decoder:
  name: direct
  options:
    clamp: null
preset_overrides: {}
