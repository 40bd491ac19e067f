name: baselines
task: catheter-bend
preset: paper
preset_overrides: {}
algorithms:
- neat
- random
- uniform-sweep
- cmaes
dictionaries:
- fd
groups:
- authors
seeds: 5
generations: 100000
budget_steps: 26400
pop_size: 20
metric: null
algorithm: {}
out: null
lockstep: true
executor: local
executor_options: {}
arch: cpu
