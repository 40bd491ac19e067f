# A 3-D variant of the paper substrate (not used in the paper): the same layer sizes and links,
# each layer in its own plane z = -1, 0, 1, 2, 3. Inputs sit at the corners of a square; hidden
# layers of 5 form a plus sign, the layer of 3 a line along x. The CPPN is then queried with
# (x1, y1, z1, x2, y2, z2): 6 inputs. 124 potential links, 13 hidden neurons.
name: paper3d
description: "3-D variant of the paper substrate: 4 inputs, hidden 5-3-5, 1 output, one plane per layer"
inputs: [x, y, z, material]
layers:
  - name: input
    neurons: [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [1.0, 1.0, -1.0]]
  - name: hidden_1
    neurons: [[0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]]
  - name: hidden_2
    neurons: [[-1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]
  - name: hidden_3
    neurons: [[0.0, 0.0, 2.0], [-1.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, -1.0, 2.0], [0.0, 1.0, 2.0]]
  - name: output
    neurons: [[0.0, 0.0, 3.0]]
links: all_earlier
