# The paper's 2-D HyperNEAT substrate (Alcaraz et al.; the authors' client/hyperneat code):
# 4 inputs at y = -1, hidden layers of 5, 3 and 5 neurons at y = 0, 1, 2 (x spaced by 1 and
# centred on 0), one output at (0, 3). Every layer links from all earlier layers:
# 4*5 + (4+5)*3 + (4+5+3)*5 + (4+13)*1 = 124 potential links, 13 hidden neurons.
name: paper
description: "Paper substrate: 4 inputs, hidden 5-3-5, 1 output; each layer fed by all earlier ones"
inputs: [x, y, z, material]    # the voxel's values fed to the input neurons, left to right
layers:
  - name: input
    neurons: [[-1.0, -1.0], [-0.5, -1.0], [0.5, -1.0], [1.0, -1.0]]
  - name: hidden_1
    neurons: [[-2.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
  - name: hidden_2
    neurons: [[-1.0, 1.0], [0.0, 1.0], [1.0, 1.0]]
  - name: hidden_3
    neurons: [[-2.0, 2.0], [-1.0, 2.0], [0.0, 2.0], [1.0, 2.0], [2.0, 2.0]]
  - name: output
    neurons: [[0.0, 3.0]]
links: all_earlier
