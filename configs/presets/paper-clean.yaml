# The paper preset with self-collision off: shows how much of the published fitness is the
# collision envelope (authors' Voxelyze gives 0.1-0.3 mm here instead of 1-7 mm).
base: paper
name: paper-clean
description: "paper preset with self-collision off"
self_collision: "off"
