# A mid-sized grid (about 25 minutes per preset on a 2-core machine): enough seeds for the
# statistics to say something, used in docs/reproducing.md to compare paper and paper-clean.
name: medium
preset: paper
algorithms: [neat, hyperneat, sga]
dictionaries: [fd, rd]
groups: [nf]
seeds: 5
generations: 30
pop_size: 20
