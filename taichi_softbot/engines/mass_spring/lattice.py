"""Numpy set-up of the corner-node spring lattice of one voxel morphology (no Taichi here).

Nodes sit at voxel corners, node (i, j, k) at L * (i, j, k), flat index
n = (i * (ny + 1) + j) * (nz + 1) + k; with `preset.joins` "face" (the default) voxels that
touch only along an edge or at a corner get their own copies of the nodes there, numbered
after the grid's (joins.py). Every filled voxel adds springs along its 12 edges and
12 face diagonals (optionally its 4 body diagonals); springs shared by neighbouring voxels add
their stiffness. Each voxel's mass (and its share of the ground dashpot) is split equally over
its 8 corners. See docs/engine-mass-spring.md for the calibration to Young's modulus.

Refinement (`preset.nodes_per_edge` = n): every voxel is split into n^3 sub-cells of edge L / n
with the voxel's material, phase and clamp, and the lattice is that of the sub-cell canvas:
the spring constants (E times the cell edge) keep the continuum E, the voxel's mass is spread
over its sub-cells, every sub-cell of an active voxel is driven, and the traced point is the
mean of the sub-cell centres (the voxel centre at rest).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ...errors import SimulationError
from ...materials import voxel_properties
from .joins import corner_nodes

# Spring directions stored at their lower node: 3 edges, 6 face diagonals, 4 body diagonals.
EDGE_DIRS = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
FACE_DIRS = [(1, 1, 0), (1, -1, 0), (1, 0, 1), (1, 0, -1), (0, 1, 1), (0, 1, -1)]
BODY_DIRS = [(1, 1, 1), (1, 1, -1), (1, -1, 1), (1, -1, -1)]
CORNERS = np.array(list(itertools.product((0, 1), repeat=3)))  # local corner offsets of a voxel


def spring_constants(E, L, body_diagonals: bool = False):
    """Per-voxel spring stiffness (k_edge, k_face, k_body) in N/m, so that the full lattice has
    Young's modulus E: summed bonds K_e = 4 k_e, K_f = 2 k_f, K_b = k_b obey K_e = K_f + 8 K_b / 3
    (isotropy) and E = 2.5 (K_f + 4 K_b / 3) / L; Poisson's ratio is then 1/4."""
    E = np.asarray(E, dtype=np.float64)
    if body_diagonals:
        # choice: K_b = 3 K_f / 8, so K_e = 2 K_f and a voxel's 24 edge and face springs are equal
        kf_sum = E * L / 3.75
        return kf_sum / 2, kf_sum / 2, 3 * kf_sum / 8
    k_sum = 0.4 * E * L  # K_e = K_f = K, E = 2.5 K / L
    return k_sum / 4, k_sum / 2, np.zeros_like(E)


def lame(E, nu):
    """(mu, lambda) of an isotropic material of Young's modulus E (Pa) and Poisson ratio nu."""
    E, nu = np.asarray(E, dtype=np.float64), np.asarray(nu, dtype=np.float64)
    return E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))


def spring_modulus(E, nu, volumetric: bool):
    """The modulus the springs are calibrated to (spring_constants), Pa: E itself (the
    lattice then has nu = 1/4), or with the volumetric term 2.5 mu = 1.25 E / (1 + nu), so
    that the springs carry the material's shear modulus mu and the cells' volumetric
    stiffness (lambda - mu) the rest of lambda (the springs give lambda = mu)."""
    E = np.asarray(E, dtype=np.float64)
    return 1.25 * E / (1 + np.asarray(nu, dtype=np.float64)) if volumetric else E


def volumetric_modulus(E, nu):
    """lambda - mu (Pa): the cells' volumetric stiffness per unit volume (0 at nu = 1/4)."""
    mu, lam = lame(E, nu)
    return lam - mu


def bulk_modulus_ratio(nu, volumetric: bool):
    """The lattice's bulk modulus over that of the springs alone at the same E:
    (E / (3 (1 - 2 nu))) / (2 E / 3) = 1 / (2 (1 - 2 nu)) with the volumetric term (1.67 at
    nu = 0.35, 5 at 0.45), else 1. It is the factor on a lone cell's stiffest mode (its
    breathing mode is pure dilatation), which binds the time step (stable_dt)."""
    nu = np.asarray(nu, dtype=np.float64)
    return 0.5 / (1 - 2 * nu) if volumetric else np.ones_like(nu)


def max_spring_stiffness(E_max: float, L: float, body_diagonals: bool = False) -> float:
    """The stiffest spring voxels of modulus E_max can build: an edge shared by 4 voxels."""
    ke, kf, kb = spring_constants(E_max, L, body_diagonals)
    return float(max(4 * ke, 2 * kf, kb))


def _voxel_springs(body_diagonals: bool):
    """Local (corner a, direction d) of a voxel's springs, d in the stored (positive) half.

    Returns a list of (corner offset [3], direction index, kind) with kind 0 edge, 1 face, 2 body.
    """
    dirs = EDGE_DIRS + FACE_DIRS + (BODY_DIRS if body_diagonals else [])
    kinds = [0] * 3 + [1] * 6 + [2] * (4 if body_diagonals else 0)
    out = []
    for a, b in itertools.combinations(range(8), 2):
        d = tuple(int(v) for v in CORNERS[b] - CORNERS[a])
        start = CORNERS[a]
        if d not in dirs:
            d = tuple(-v for v in d)
            start = CORNERS[b]
            if d not in dirs:
                continue
        di = dirs.index(d)
        out.append((start, di, kinds[di]))
    return out, dirs


@dataclass
class Lattice:
    """Arrays of one morphology's lattice: the grid's nodes over the whole canvas (massless
    outside it), then the further node copies of a face-joined lattice (joins.py)."""
    x0: np.ndarray          # [N, 3] rest positions, m
    mass: np.ndarray        # [N] kg (0: no voxel touches this node)
    fixed: np.ndarray       # [N] bool, clamped nodes (corners of fixed voxels)
    ground_c: np.ndarray    # [N] N s/m, dashpot to ground (global damping)
    area_pos: np.ndarray    # [N, 3] exposed face area with outward normal +x, +y, +z, m^2
    area_neg: np.ndarray    # [N, 3] exposed face area with outward normal -x, -y, -z, m^2
    weight: np.ndarray      # [N] trace weight (free_end weights of voxels, / 8 per corner)
    mu_s: np.ndarray        # [N] static floor friction coefficient (see node_friction)
    mu_d: np.ndarray        # [N] dynamic floor friction coefficient
    springs: np.ndarray     # [S, 2] int32 node pairs (i < j in storage order)
    k: np.ndarray           # [S] stiffness N/m
    c: np.ndarray           # [S] dashpot N s/m
    l0: np.ndarray          # [S] nominal rest length, m
    act_sin: np.ndarray     # [S] rest factor of sin(w t'): sum k_v a cos(2 pi phi) / k
    act_cos: np.ndarray     # [S] rest factor of cos(w t'): sum k_v a sin(2 pi phi) / k
    k_node_max: float       # largest spring stiffness
    n_voxels: int
    c_mat: np.ndarray = None  # [S] Kelvin-Voigt dashpot of the material, N s/m (tau k)
    # volumetric term (preset volumetric_stiffness; empty without): the cells that carry it
    # (rows of cells / corner_ids), their stiffness (lambda - mu) V (N m), its Kelvin-Voigt
    # dashpot tau (lambda - mu) V (N m s) and their drive coefficients (a cos 2 pi phi,
    # a sin 2 pi phi): the cell's rest volume ratio is (1 + a sin(w t' + 2 pi phi))^3
    bulk_cell: np.ndarray = None    # [C] int
    bulk_k: np.ndarray = None       # [C]
    bulk_c: np.ndarray = None       # [C]
    bulk_act: np.ndarray = None     # [C, 2]
    cells: np.ndarray = None        # [V, 3] the filled cells (np.argwhere order)
    corner_ids: np.ndarray = None   # [V, 8] the node at each corner of each cell (CORNERS order)
    n_grid: int = 0                 # grid nodes (one per lattice point); further copies after
    voxel_spring: np.ndarray = None  # [V, n_local] spring of each cell's local spring (-1: none)


def refine(materials, fixed, phases, free_end, n: int, props=None):
    """The sub-cell canvas of n^3 sub-cells per voxel: material, clamp, phase and material
    values repeated, the trace weight of a voxel shared equally by its sub-cells."""
    if n == 1:
        return materials, fixed, phases, free_end, props
    rep = lambda a: np.repeat(np.repeat(np.repeat(a, n, 0), n, 1), n, 2)  # noqa: E731
    return (rep(materials), rep(fixed), rep(phases), rep(free_end) / n ** 3,
            None if props is None else props.map(rep))


def node_friction(corner_ids, m_v, mu_v, N: int) -> np.ndarray:
    """[N] a node's floor friction coefficient: the mean of its voxels' coefficients weighted
    by their share of its mass. The floor's normal push on a node is proportional to the
    node's mass (a rate per unit mass), so each voxel's corner bears that share of it and
    the Coulomb force sum_v mu_v N_v is this mean times the node's push. A node whose voxels
    agree gets their coefficient exactly (no rounding of a weighted mean)."""
    w = np.repeat(m_v / 8, 8)
    ids = corner_ids.ravel()
    num, den = np.zeros(N), np.zeros(N)
    np.add.at(num, ids, w * np.repeat(mu_v, 8))
    np.add.at(den, ids, w)
    lo, hi = np.full(N, np.inf), np.full(N, -np.inf)
    np.minimum.at(lo, ids, np.repeat(mu_v, 8))
    np.maximum.at(hi, ids, np.repeat(mu_v, 8))
    mean = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    return np.where(lo == hi, lo, mean)


def cell_size(preset) -> float:
    """Edge of a lattice cell, m: the voxel edge over the nodes per voxel edge."""
    return preset.voxel_size / int(preset.nodes_per_edge)


def kelvin_voigt_time(E, preset):
    """Retardation time tau = eta / E (s) of the Kelvin-Voigt material: stress
    C : (strain + tau strain rate), so every spring's dashpot is tau times its stiffness."""
    return preset.material_viscosity / np.asarray(E, dtype=np.float64)


def build_lattice(materials: np.ndarray, fixed: np.ndarray, phases: np.ndarray,
                  free_end: np.ndarray, preset, body_diagonals: bool = False,
                  props=None) -> Lattice:
    """The lattice of one (morphology, phases) pair under `preset` (vectorised over voxels);
    with nodes_per_edge n > 1 that of its sub-cell canvas (see `refine`). props: the pair's
    per-voxel material values (materials.VoxelProperties [nx, ny, nz]; None: the global
    table's under the preset): each voxel's E, density and signed drive strain."""
    if props is None:
        props = voxel_properties(materials, None, preset)
    materials, fixed, phases, free_end, props = refine(materials, fixed, phases, free_end,
                                                       int(preset.nodes_per_edge), props)
    nx, ny, nz = materials.shape
    L = cell_size(preset)
    shape_n = (nx + 1, ny + 1, nz + 1)
    n_grid = int(np.prod(shape_n))
    filled = materials != 0
    # the node of every corner of every cell: one per lattice point (joins "all"), or one per
    # face-joined group of cells around it (joins "face", see joins.py)
    vox, corner_ids, point = corner_nodes(filled, preset.joins)
    N = len(point)
    # per-voxel material values: E (Pa), Poisson ratio, density, signed drive strain. The
    # springs alone give nu = 1/4 (see spring_constants); with the volumetric term they carry
    # the shear modulus and each cell the rest of the material's lambda
    volumetric = bool(preset.volumetric_stiffness)
    E_v = props.youngs_modulus[filled]
    nu_v = props.poisson_ratio[filled]
    if volumetric and len(nu_v) and not (np.all(nu_v >= 0.25) and np.all(nu_v < 0.5)):
        bad = nu_v[(nu_v < 0.25) | (nu_v >= 0.5)][0]
        raise SimulationError(f"volumetric_stiffness needs every material's Poisson ratio in "
                              f"[0.25, 0.5), got {bad:g}")
    rho_v = props.density[filled]
    m_v = rho_v * L ** 3
    amp_v = props.amplitude[filled]
    phi_v = phases[filled]

    mass = np.zeros(N)
    np.add.at(mass, corner_ids.ravel(), np.repeat(m_v / 8, 8))
    fixed_n = np.zeros(N, dtype=bool)
    fixed_n[corner_ids[fixed[filled]].ravel()] = True
    # ground dashpot: each voxel's 2 zeta sqrt(m E L) (Voxelyze's global damping) over its corners
    c_v = 2 * preset.global_damping * np.sqrt(m_v * E_v * L)
    ground_c = np.zeros(N)
    np.add.at(ground_c, corner_ids.ravel(), np.repeat(c_v / 8, 8))
    w = np.zeros(N)
    np.add.at(w, corner_ids.ravel(), np.repeat(free_end[filled] / 8, 8))
    mu_s = node_friction(corner_ids, m_v, props.static_friction[filled], N)
    mu_d = node_friction(corner_ids, m_v, props.dynamic_friction[filled], N)

    # exposed faces: a face whose neighbour voxel is empty or off the canvas
    pad = np.pad(filled, 1)
    area_pos = np.zeros((N, 3))
    area_neg = np.zeros((N, 3))
    for axis in range(3):
        for sign, area in ((1, area_pos), (-1, area_neg)):
            off = np.zeros(3, dtype=int)
            off[axis] = sign
            nb = pad[tuple(vox[:, a] + 1 + off[a] for a in range(3))]
            # the face's 4 corners: corners with local coordinate along axis = 1 (+) or 0 (-)
            sel = np.flatnonzero(CORNERS[:, axis] == (1 if sign > 0 else 0))
            ids = corner_ids[~nb][:, sel].ravel()
            np.add.at(area[:, axis], ids, L * L / 4)

    # springs: per-voxel contributions accumulated on their pair of nodes. Every spring
    # lies inside the voxels that hold it (an edge or face diagonal), never across two: one
    # on a face or edge shared by voxels of different E is their contributions in parallel
    # (k = sum k_v), the right rule for a bond in the interface, whose two sides stretch
    # together (equal strain). Across an interface the voxels' springs meet at shared nodes
    # and combine in series by themselves (compliance L_a / E_a + L_b / E_b along a load
    # path; tests/test_materials.py checks a two-material bar against it). Voxelyze's
    # harmonic mean 2 E_a E_b / (E_a + E_b) is the rule of a beam that spans two voxels
    # (voxel_body), not of this lattice. Two voxels meeting only along an edge share no
    # node under face joins, so each keeps its own spring on that edge.
    local, dirs = _voxel_springs(body_diagonals)
    ke, kf, kb = spring_constants(spring_modulus(E_v, nu_v, volumetric), L, body_diagonals)
    kvals = [ke, kf, kb]
    tau_v = kelvin_voigt_time(E_v, preset) if len(E_v) else np.zeros(0)
    # the voxel's signed strain amplitude a_v (CTE times the temperature swing): a shared
    # spring's rest length follows the stiffness-weighted mean of its voxels' strains
    cphi = np.where(amp_v != 0, amp_v * np.cos(2 * np.pi * phi_v), 0.0)
    sphi = np.where(amp_v != 0, amp_v * np.sin(2 * np.pi * phi_v), 0.0)
    V = len(vox)
    # every (voxel, local spring) contribution, local springs outer and voxels inner: the
    # order the sums below add them in
    ca = np.repeat([_corner_index(start) for start, _, _ in local], V)
    cb = np.repeat([_corner_index(np.add(start, dirs[di])) for start, di, _ in local], V)
    di_c = np.repeat([di for _, di, _ in local], V)
    v_c = np.tile(np.arange(V), len(local))
    kv_c = np.concatenate([kvals[kind] for _, _, kind in local]) if V else np.zeros(0)
    na, nb_ = corner_ids[v_c, ca], corner_ids[v_c, cb]
    lo, hi = np.minimum(na, nb_), np.maximum(na, nb_)
    # one spring per (lower node, direction, upper node), sorted by lower node then direction
    # (with one node per point: the corner lattice's order, by node then direction)
    key = (lo * len(dirs) + di_c) * N + hi
    uniq, inv = np.unique(key, return_inverse=True)
    S_all = len(uniq)
    K = np.zeros(S_all)
    KS = np.zeros(S_all)    # sum k_v a cos(2 pi phi) over active contributors
    KC = np.zeros(S_all)    # sum k_v a sin(2 pi phi)
    CM = np.zeros(S_all)    # sum tau_v k_v: the material's Kelvin-Voigt dashpots
    np.add.at(K, inv, kv_c)
    np.add.at(KS, inv, kv_c * cphi[v_c])
    np.add.at(KC, inv, kv_c * sphi[v_c])
    np.add.at(CM, inv, kv_c * tau_v[v_c])
    node_i = (uniq // N) // len(dirs)
    node_j = uniq % N
    dvec = np.array(dirs)[(uniq // N) % len(dirs)].reshape(-1, 3)
    # springs between two clamped nodes never move anything: leave them out
    keep = (K > 0) & ~(fixed_n[node_i] & fixed_n[node_j])
    index = np.where(keep, np.cumsum(keep) - 1, -1)     # kept spring of each unique one
    node_i, node_j, dvec, k = node_i[keep], node_j[keep], dvec[keep], K[keep]
    act_sin = KS[keep] / k
    act_cos = KC[keep] / k
    l0 = L * np.sqrt((dvec ** 2).sum(axis=1))
    # bond dashpot: ratio bond_damping of the critical damping of the spring's two nodes
    mu = mass[node_i] * mass[node_j] / (mass[node_i] + mass[node_j])
    c = 2 * preset.bond_damping * np.sqrt(mu * k)
    c_mat = CM[keep]
    x0 = L * np.stack(np.unravel_index(point, shape_n), axis=1).astype(np.float64)
    # the volumetric term of every cell that can move (not all 8 corners clamped) and is
    # stiffer than the springs alone (nu > 1/4)
    kb_v = volumetric_modulus(E_v, nu_v) * L ** 3 if volumetric else np.zeros(V)
    bulk = np.flatnonzero((kb_v > 0) & ~fixed_n[corner_ids].all(axis=1)) if V else \
        np.zeros(0, dtype=np.int64)
    return Lattice(x0=x0, mass=mass, fixed=fixed_n, ground_c=ground_c, area_pos=area_pos,
                   area_neg=area_neg, weight=w, mu_s=mu_s, mu_d=mu_d,
                   springs=np.stack([node_i, node_j], axis=1).astype(np.int32), k=k, c=c, l0=l0,
                   act_sin=act_sin, act_cos=act_cos,
                   k_node_max=float(K.max()) if K.size else 0.0, n_voxels=int(V),
                   c_mat=c_mat, cells=vox, corner_ids=corner_ids, n_grid=n_grid,
                   bulk_cell=bulk, bulk_k=kb_v[bulk], bulk_c=(tau_v * kb_v)[bulk],
                   bulk_act=np.stack([cphi[bulk], sphi[bulk]], axis=1),
                   voxel_spring=index[inv].reshape(len(local), V).T if V else
                   np.zeros((0, len(local)), dtype=np.int64))


def _corner_index(offset) -> int:
    """Index in CORNERS of a local corner offset (a, b, c) in {0, 1}^3."""
    return int(4 * offset[0] + 2 * offset[1] + offset[2])


def stable_dt(preset, youngs_moduli, densities, body_diagonals: bool = False,
              poisson_ratios=None) -> float:
    """dt_fraction / (2 pi sqrt(k_max / m_min)): the stiffest spring the batch's voxels can
    build (an edge shared by 4 cells of the largest E) against the lightest node (a lone cell
    corner of the smallest density, m / 8); with a Kelvin-Voigt material also
    dt_fraction / (KV_RATE tau k_max / m_min), the explicit limit of its dashpots (their
    fastest rate grows as 1 / cell^2: dt ~ 1/n^2 where it binds). With the volumetric term
    k_max grows by the bulk modulus ratio (bulk_modulus_ratio: 1.67 at nu = 0.35; dt falls
    as 1 / (1 - 2 nu) where the dashpots bind, without bound towards incompressibility).
    youngs_moduli, densities, poisson_ratios: the values of the batch's filled voxels (Pa,
    kg/m^3, -; None: the preset's ratio)."""
    if preset.dt is not None:
        return float(preset.dt)
    Es = np.asarray(youngs_moduli, dtype=np.float64).ravel()
    rhos = np.asarray(densities, dtype=np.float64).ravel()
    nus = np.broadcast_to(preset.poisson_ratio if poisson_ratios is None else
                          np.asarray(poisson_ratios, dtype=np.float64).ravel(), Es.shape)
    L = cell_size(preset)
    ratio = bulk_modulus_ratio(nus, bool(preset.volumetric_stiffness))
    k_max = max_spring_stiffness(float(Es.max()), L, body_diagonals) * float(ratio.max())
    m_min = float(rhos.min()) * L ** 3 / 8
    dt = preset.dt_fraction / (2 * math.pi * math.sqrt(k_max / m_min))
    tau = float(np.max(kelvin_voigt_time(Es, preset)))
    if tau > 0:
        dt = min(dt, preset.dt_fraction / (KV_RATE * tau * k_max / m_min))
    return dt


# Explicit limit of the Kelvin-Voigt dashpots: dt <= dt_fraction / (KV_RATE tau k_max / m_min).
# The lightest, least supported nodes bind: a lone voxel (8 nodes of m / 8, joined to the body
# by nothing, as face joins leave a piece held only at an edge or a corner; n = 1,
# tau = 6.8e-4 s, 8000 steps) is stable at 0.765 / (tau k_max / m_min) and unstable at 0.81 /
# (the clamped 20x8x8 block: stable at 1.125 /, unstable at 1.35 /). KV_RATE 1.3 keeps
# dt_fraction = 0.9 of the lone voxel's 0.77 /. With the volumetric term a lone voxel's
# stiffest mode (its breathing mode, pure dilatation) stiffens by bulk_modulus_ratio, which
# k_max carries: the lone voxel's linearised step is then unstable at 1.15 times the rule's dt
# for every nu in [0.35, 0.49], as without it (tests/test_volumetric.py).
KV_RATE = 1.3


def surface_voxels(filled: np.ndarray) -> np.ndarray:
    """[U, 3] voxels with fewer than 6 filled face neighbours (Voxelyze's collision candidates)."""
    pad = np.pad(filled, 1)
    nb = sum(np.roll(pad, s, axis=a) for a in range(3) for s in (1, -1))[1:-1, 1:-1, 1:-1]
    return np.argwhere(filled & (nb < 6))


def contact_candidates(filled: np.ndarray, mode: str, radius: float = 2.5, lat=None):
    """Surface voxels and the pairs (indices into them) that may collide: rest centre distance
    below `radius` voxel edges and, for "envelope", more than 3 face-bond hops apart (Voxelyze),
    for "contact", sharing no node (those are already joined by springs): with one node per
    lattice point no corner; given the voxels' lattice `lat` (nodes_per_edge 1), no node of
    its corner_ids (with face joins voxels touching along an edge or at a corner only have
    their own nodes there)."""
    from scipy import sparse
    from scipy.spatial import cKDTree

    surf = surface_voxels(filled)
    if len(surf) < 2:
        return surf, np.zeros((0, 2), dtype=np.int32)
    pairs = cKDTree(surf.astype(float)).query_pairs(radius - 1e-9, output_type="ndarray")
    if len(pairs) == 0:
        return surf, np.zeros((0, 2), dtype=np.int32)
    if mode == "contact" and lat is not None:
        row = -np.ones(filled.shape, dtype=np.int64)
        row[tuple(lat.cells.T)] = np.arange(len(lat.cells))
        c = lat.corner_ids[row[tuple(surf.T)]]                  # [U, 8]
        a, b = c[pairs[:, 0]], c[pairs[:, 1]]
        keep = ~(a[:, :, None] == b[:, None, :]).any(axis=(1, 2))
    elif mode == "contact":
        keep = np.abs(surf[pairs[:, 0]] - surf[pairs[:, 1]]).max(axis=1) >= 2
    else:
        vox = np.argwhere(filled)
        index = -np.ones(filled.shape, dtype=np.int64)
        index[tuple(vox.T)] = np.arange(len(vox))
        rows, cols = [], []
        for a in range(3):
            off = np.zeros(3, dtype=int)
            off[a] = 1
            nbr = vox + off
            ok = nbr[:, a] < filled.shape[a]
            ok[ok] = filled[tuple(nbr[ok].T)]
            rows.append(index[tuple(vox[ok].T)])
            cols.append(index[tuple(nbr[ok].T)])
        r, c = np.concatenate(rows), np.concatenate(cols)
        adj = sparse.coo_matrix((np.ones(len(r)), (r, c)), shape=(len(vox),) * 2).tocsr()
        step = adj + adj.T + sparse.identity(len(vox), format="csr")
        near = step @ step @ step                       # within 3 hops
        su = index[tuple(surf.T)]
        near = near[su][:, su].tocsr()
        keep = np.asarray(near[pairs[:, 0], pairs[:, 1]]).ravel() == 0
    return surf, pairs[keep].astype(np.int32)
