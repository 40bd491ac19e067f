# A small version of the paper grid that finishes in a few minutes, for trying things out.
name: quick
preset: paper
algorithms: [neat, hyperneat, sga]
dictionaries: [fd, rd]
groups: [nf, nw]
seeds: 2
generations: 4
pop_size: 8
