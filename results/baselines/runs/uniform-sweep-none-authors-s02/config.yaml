run:
  task: catheter-bend
  algo: uniform-sweep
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
  out: experiments/baselines/runs/uniform-sweep-none-authors-s02
algorithm:
  pop_size: 20
  grid_points: 50
  refine_points: 10
  refine_rounds: null
  min_spacing: 1.0e-06
decoder:
  name: direct
  options:
    clamp: null
preset_overrides: {}
