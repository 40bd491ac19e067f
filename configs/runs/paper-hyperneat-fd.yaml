# The paper's HyperNEAT experiment with the FD activation dictionary, one seed:
#   python -m evolution.run --config configs/runs/paper-hyperneat-fd.yaml --seed 0
run:
  algo: hyperneat
  dict: fd
  generations: 200
  sams: authors
  preset: paper
  metric: dz
algorithm:
  pop_size: 50
decoder:
  name: hyperneat
