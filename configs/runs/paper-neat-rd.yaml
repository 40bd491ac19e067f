# The paper's CPPN-NEAT experiment with the RD activation dictionary, one seed:
#   python -m evolution.run --config configs/runs/paper-neat-rd.yaml --seed 0
# NEAT settings are the paper's (evolution/neat/config.py defaults); only the budget is restated.
run:
  algo: neat
  dict: rd
  generations: 200
  sams: authors
  preset: paper
  metric: dz
algorithm:
  pop_size: 50
decoder:
  name: cppn
  options: {inputs: raw, clamp: 6.283185307179586}   # raw indices; output clamped to +-2 pi
