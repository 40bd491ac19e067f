# The authors' Voxelyze setup (VoxCAD-era Voxelyze, branch biomeld_dev2), as read from their code
# and checked by running it; see docs/physics.md and shared paper-notes. Default preset.
name: paper
description: "Authors' Voxelyze setup: 5 cm voxels, density 1e6, 22 steps of 3.2e-3 s, self-collision envelope on"
engine: voxel_body
precision: f64
voxel_size: 0.05           # m (actuator 1.0 x 0.4 x 0.4 m)
density: 1.0e6             # kg/m^3, the authors' 1000x mass scaling of tissue
youngs_modulus: 5.0e6      # Pa
poisson_ratio: 0.35        # enters the voxel-body model only through torsion (G)
static_friction: 1.0
dynamic_friction: 0.5
actuation_amplitude: 0.144714  # CTE 0.01 x temperature amplitude 14.4714: volume +50% / -37.4%
actuation_period: 0.25     # s, 4 Hz
settle_time: 0.0
duration: 0.07             # s -> 22 steps
sample_interval: 0.01      # s -> samples after steps 1, 5, 9, 13, 17, 21
dt: null                   # Voxelyze's rule: 0.9 / (2 pi sqrt(E L / (rho L^3))) = 3.20293e-3 s
dt_fraction: 0.9
bond_damping: 1.0          # Voxelyze BondDampingZ
global_damping: 0.01       # Voxelyze SlowDampingZ
collision_damping: 0.8     # Voxelyze ColDampingZ (floor only in Voxelyze)
gravity: 0.0
viscosity: 0.0
fluid_density: 0.0
floor: false
self_collision: envelope   # Voxelyze's 1.5 L sphere envelope: dominates the published fitness
free_end: corner           # voxel (19, 7, 7), the highest index
metric: dz
