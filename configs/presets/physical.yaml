# The regime the paper's text and future work describe: a tissue-scale actuator in water.
# Sources of every value: docs/physics.md ("The physical preset").
name: physical
description: "1 cm voxels, tissue density, gravity, water-like drag; 0.1 s settle then 2 cycles at 4 Hz"
engine: mass_spring
precision: f64
voxel_size: 0.01           # m (actuator 20 x 8 x 8 cm)
density: 1000.0            # kg/m^3, soft tissue / hydrogel
youngs_modulus: 5.0e6      # Pa, the authors' material
poisson_ratio: 0.35        # material value; the central-force lattice itself has 0.25
static_friction: 1.0
dynamic_friction: 0.5
actuation_amplitude: 0.144714
actuation_period: 0.25     # s, 4 Hz
settle_time: 0.1           # s, drive off: sag under gravity settles (first mode ~24 Hz)
duration: 0.5              # s, two full 4 Hz cycles
sample_interval: 0.005     # s
dt: null                   # from the stiffest spring
dt_fraction: 0.9
bond_damping: 1.0
global_damping: 0.01
collision_damping: 0.8
gravity: 9.81              # m/s^2
viscosity: 1.0e-3          # Pa s, water at 20 C
fluid_density: 1000.0      # kg/m^3, water
drag_coefficient: 1.0      # quadratic drag of a flat face
floor: false
self_collision: "off"
free_end: x_face           # centroid of the x = 19 face
metric: dz
