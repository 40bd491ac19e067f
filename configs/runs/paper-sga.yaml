# The paper's baseline GA on a flat vector of 1280 phase offsets (decoder 'direct'), one seed,
# with the same 50 x 200 evaluation budget as NEAT (set algorithm.generations: 15 for the
# authors' own, shorter, SGA runs):
#   python -m evolution.run --config configs/runs/paper-sga.yaml --seed 0
run:
  algo: sga
  generations: 200
  sams: authors
  preset: paper
  metric: dz
algorithm:
  pop_size: 50
decoder:
  name: direct
