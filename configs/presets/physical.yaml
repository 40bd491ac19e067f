# The regime the paper's text and future work describe: a tissue-scale actuator in water.
# Sources of every value: docs/physics.md ("The physical preset").
name: physical
description: "1 cm voxels, tissue density, gravity, Kelvin-Voigt material damping, water form drag; 0.1 s settle then 2 cycles at 4 Hz"
engine: mass_spring
precision: f64
voxel_size: 0.01           # m (actuator 20 x 8 x 8 cm)
density: 1000.0            # kg/m^3, soft tissue / hydrogel
youngs_modulus: 5.0e6      # Pa, the authors' material
poisson_ratio: 0.35        # material value; the central-force lattice itself has 0.25
volumetric_stiffness: false # true: the lattice gets this nu (2x the cost; docs/physics.md)
static_friction: 1.0
dynamic_friction: 0.5
actuation_amplitude: 0.144714
actuation_period: 0.25     # s, 4 Hz
settle_time: 0.1           # s, drive off: sag under gravity settles (first mode ~24 Hz)
duration: 0.5              # s, two full 4 Hz cycles
sample_interval: 0.005     # s
dt: null                   # from the stiffest spring
dt_fraction: 0.9
nodes_per_edge: 1          # lattice nodes per voxel edge (docs/physics.md, convergence)
joins: face                # voxels share nodes only across faces (edge/corner contacts: no joint)
# Damping (sources: docs/physics.md, "Damping"): no per-voxel dashpots; a Kelvin-Voigt material
# with loss factor 0.1 (damping ratio 0.05, rubber) at the first bending mode (~23.5 Hz):
# eta = E tan(delta) / omega = 5e6 * 0.1 / (2 pi 23.5) = 3.4e3 Pa s
bond_damping: 0.0
global_damping: 0.0
material_viscosity: 3400.0 # Pa s
# measured first-mode damping ratio (free vibration, log decrement; 20x8x8 passive beam,
# 22.96 Hz, n = 1, with the water drag below): 0.050
collision_damping: 0.8
gravity: 9.81              # m/s^2
viscosity: 0.0            # Pa s: no linear (Stokes) drag, Re ~ 1e3 (form drag dominates)
fluid_density: 998.2       # kg/m^3, water at 20 C
drag_coefficient: 1.18     # square flat plate normal to the flow
floor: false
self_collision: "off"
free_end: x_face           # centroid of the x = 19 face
metric: z_amplitude        # peak-to-peak free-end z over the last full cycle
