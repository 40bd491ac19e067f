name: grid-clean
task: catheter-bend
preset: paper-clean
preset_overrides: {}
algorithms:
- neat
- hyperneat
- sga
dictionaries:
- fd
- rd
groups:
- nf-clean
- nw-clean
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
