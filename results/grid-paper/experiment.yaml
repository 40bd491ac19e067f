name: grid-paper
task: catheter-bend
preset: paper
preset_overrides: {}
algorithms:
- neat
- hyperneat
- sga
dictionaries:
- fd
- rd
groups:
- nf-paper
- nw-paper
seeds: 10
generations: 50
budget_steps: null
pop_size: 50
metric: null
algorithm: {}
out: null
lockstep: true
executor: local
executor_options:
  max_pairs: 2250
arch: cpu
