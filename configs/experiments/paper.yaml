# The paper's grid: 3 algorithms x 2 dictionaries (CPPN optimisers) x 2 SAM groups x 20 seeds
# = 100 runs of 50 x 200 evaluations on 9 morphologies each. Wall time: docs/reproducing.md.
name: paper
preset: paper
algorithms: [neat, hyperneat, sga]
dictionaries: [fd, rd]
groups: [nf, nw]
seeds: 20
generations: 200
pop_size: 50
