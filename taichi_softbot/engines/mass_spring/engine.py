"""Corner-node mass-spring lattice engine (`mass_spring`), the engine of the `physical` preset.

Nodes at voxel corners carry the voxels' mass; springs along voxel edges and face diagonals
(optionally body diagonals) are calibrated to the material's Young's modulus (lattice Poisson
ratio 1/4). Explicit symplectic Euler. Physics, calibration and speed: docs/engine-mass-spring.md.

Parallel layout (CPU): one pair of the batch per task, its steps run serially inside the kernel
(the time loop is inside the parallel loop over pairs), so each spring is evaluated once and
scattered to both nodes without atomics and in a fixed order: results are bit-identical for
identical inputs and independent of the rest of the batch.
"""
import math

import numpy as np
import taichi as ti

from ...errors import SimulationError
from .. import ENGINES
from ..base import (NONFINITE, OK, RUNAWAY, BatchInput, SteppedEngine, drive_phase,
                   pair_loop_spread)
from .joins import check_joins, extra_node_capacity, extra_spring_capacity
from .volumetric import cell_gradient, cell_pressure, corner_push, rest_volume
from .lattice import (BODY_DIRS, EDGE_DIRS, FACE_DIRS, build_lattice, cell_size,
                      contact_candidates, stable_dt)

# per-node parameters (rates per unit mass; see _pack): 1/m, ground + linear drag rate,
# quadratic drag for +x,+y,+z and -x,-y,-z facing area, floor stiffness and dashpot rates,
# static and dynamic floor friction coefficients (of the node's materials)
NP_INV_M, NP_GAMMA, NP_QPOS, NP_QNEG, NP_KC, NP_CC, NP_MUS, NP_MUD = 0, 1, 2, 5, 8, 9, 10, 11
N_NODE_PARAMS = 12
COLLISION_RADIUS = 2.5   # voxel edges: rest centre distance of the listed collision candidates


@ti.func
def rest_length(l0, ra, rb, sn, cs):
    """Driven rest length l0 + l0 A sin(w t') + l0 B cos(w t') (ra = l0 A, rb = l0 B), m."""
    return l0 + ra * sn + rb * cs


@ti.func
def spring_force(xi, vi, xj, vj, k, c, rest):
    """Force on node i of the spring i-j (stiffness k N/m, dashpot c N s/m, rest length m):
    tension (k stretch + c stretch rate) / length times (x_j - x_i); node j gets minus it.
    Shared by the forward step and the gradient's kernels (lattice_step.py and its passes)."""
    d = xj - xi
    dv = vj - vi
    l2 = d.dot(d)
    inv_l = 1.0 / ti.sqrt(l2)
    fs = (k * (l2 * inv_l - rest) + c * dv.dot(d) * inv_l) * inv_l
    return fs * d


@ti.func
def _planar_speed(v):
    """|(v_x, v_y)|; the square root is taken of 1 where the speed is 0 and then discarded, so
    that its derivative has no 0/0 (the value is the norm's, bit for bit)."""
    s2 = v[0] * v[0] + v[1] * v[1]
    return ti.select(s2 > 0, ti.sqrt(ti.select(s2 > 0, s2, 1.0)), 0.0)


@ENGINES.register("mass_spring")
@ti.data_oriented
class MassSpringEngine(SteppedEngine):
    """B lattices of one canvas in one set of Taichi fields, sized for the full canvas."""

    name = "mass_spring"
    records_frames = True
    gpu_engine = "mass_spring_nodes"   # the same model in a (pair, node) layout, for GPUs
    # capabilities.FEATURES it models: free bodies (its floor holds them), per-voxel E (palette
    # or <Stiffness>), density, signed drive strain and per-node friction; the lattice's
    # Poisson ratio is 1/4 whatever the material's, the material's with volumetric_stiffness
    supports = frozenset({"free_body", "several_ctes", "palette", "per_voxel_stiffness"})

    def __init__(self, preset, batch_size: int, canvas, body_diagonals: bool = False,
                 record_force: bool = False):
        super().__init__(preset, batch_size, canvas)
        if preset.self_collision not in ("off", "contact", "envelope"):
            raise SimulationError(f"engine mass_spring: unknown self_collision "
                                  f"'{preset.self_collision}'; known: off, contact, envelope")
        self.body_diagonals = body_diagonals
        # the node lattice is that of the sub-cell canvas (nodes_per_edge cells per voxel edge)
        self.n_sub = int(preset.nodes_per_edge)
        self.L_cell = cell_size(preset)
        self.lattice_canvas = tuple(self.n_sub * int(c) for c in canvas)
        if self.n_sub > 1 and preset.self_collision != "off":
            raise SimulationError(f"engine mass_spring: self_collision "
                                  f"'{preset.self_collision}' needs nodes_per_edge 1, got "
                                  f"{self.n_sub}")
        nx, ny, nz = self.lattice_canvas
        # nodes: the grid's (one per lattice point), then room for the further node copies
        # that face joins give voxels touching along an edge or at a corner (joins.py): the
        # most any morphology of the canvas can need, so every one fits; each pair's steps
        # run over its own nodes only (n_nodes)
        self.joins = check_joins(preset.joins)
        self.N_grid = (nx + 1) * (ny + 1) * (nz + 1)
        self.N = self.N_grid + extra_node_capacity(self.lattice_canvas, self.joins)
        n_dirs = len(EDGE_DIRS) + len(FACE_DIRS) + (len(BODY_DIRS) if body_diagonals else 0)
        # upper bound of springs per pair: one per (grid node, direction), plus a second edge
        # spring where two voxels meet along an edge only (face joins)
        self.S = self.N_grid * n_dirs + extra_spring_capacity(self.lattice_canvas, self.joins)
        B, N, S = batch_size, self.N, self.S
        self.n_nodes = ti.field(ti.i32, shape=B)
        self.x = ti.Vector.field(3, float, shape=(B, N))
        self.v = ti.Vector.field(3, float, shape=(B, N))
        self.f = ti.Vector.field(3, float, shape=(B, N))
        # record_force (the gradient's engine): every step also keeps each node's total force
        self._record_force = bool(record_force)
        self.f_rec = ti.Vector.field(3, float, shape=(B, N) if record_force else (1, 1))
        self.x0 = ti.Vector.field(3, float, shape=(B, N))
        self.nodep = ti.Vector.field(N_NODE_PARAMS, float, shape=(B, N))
        self.mass = ti.field(float, shape=(B, N))
        self.weight = ti.field(float, shape=(B, N))
        # springs sorted by their lower node i (always i < j): node i owns springs
        # first[b, i] .. first[b, i + 1] - 1, spring s joins i to other[b, s]
        self.first = ti.field(ti.i32, shape=(B, N + 1))
        self.other = ti.field(ti.i32, shape=(B, S))
        # spring parameters: k, c, l0, l0 * act_sin, l0 * act_cos
        self.sp = ti.Vector.field(5, float, shape=(B, S))
        # volumetric term (volumetric_stiffness): per pair the cells that carry it, their 8
        # corner nodes and (k, c, a cos 2 pi phi, a sin 2 pi phi) (volumetric.py)
        self._bulk = bool(preset.volumetric_stiffness)
        Cb = nx * ny * nz if self._bulk else 1
        self.n_bulk = ti.field(ti.i32, shape=B)
        self.bulk_node = ti.Vector.field(8, ti.i32, shape=(B, Cb))
        self.bulk_p = ti.Vector.field(4, float, shape=(B, Cb))
        self.status = ti.field(ti.i32, shape=B)
        self.fail_step = ti.field(ti.i32, shape=B)
        self.trace_now = ti.Vector.field(3, float, shape=B)
        self.energies = ti.Vector.field(3, float, shape=B)   # kinetic, elastic, gravity
        # self-collision: surface voxels (lowest corner grid node, their 8 corner nodes, drive
        # coefficients a cos, a sin of 2 pi phi) and candidate pairs of them, listed at rest
        # (see contact_candidates)
        self._collide = preset.self_collision != "off"
        nvox = nx * ny * nz
        U = nvox if self._collide else 1
        r = int(np.ceil(COLLISION_RADIUS))
        offs = np.stack(np.meshgrid(*[np.arange(-r, r + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
        per_voxel = int(((offs ** 2).sum(1) < COLLISION_RADIUS ** 2).sum() - 1) // 2
        C = nvox * per_voxel if self._collide else 1
        self.sv_node = ti.field(ti.i32, shape=(B, U))
        self.sv_corner = ti.Vector.field(8, ti.i32, shape=(B, U))
        self.sv_act = ti.Vector.field(2, float, shape=(B, U))
        self.cand = ti.Vector.field(2, ti.i32, shape=(B, C))
        self.n_surf = ti.field(ti.i32, shape=B)
        self.n_cand = ti.field(ti.i32, shape=B)
        self.cen = ti.Vector.field(3, float, shape=(B, U))
        self.cvel = ti.Vector.field(3, float, shape=(B, U))
        self.csc = ti.field(float, shape=(B, U))
        p = preset
        self._envelope = p.self_collision == "envelope"
        self._c_reach = (0.75 if self._envelope else 0.5) * p.voxel_size  # times (s_i + s_j)
        self._c_k = p.youngs_modulus * p.voxel_size                      # N/m, Voxelyze's E L
        # contact dashpot: ratio collision_damping of critical for two voxels (reduced mass m/2)
        self._c_damp = 2 * p.collision_damping * math.sqrt(0.5 * p.voxel_mass * self._c_k)
        # compile-time switches of the step kernel
        self._floor = bool(p.floor)
        self._quad_drag = p.fluid_density > 0 and p.drag_coefficient > 0
        self._spread = pair_loop_spread()
        self.dt = None
        self.n_done = 0
        self._lats, self._packs = None, 0

    # -- set-up ------------------------------------------------------------------------------
    def time_step(self, batch: BatchInput) -> float:
        props = batch.voxel_properties(self.preset)
        filled = batch.materials != 0
        return stable_dt(self.preset, props.youngs_modulus[filled], props.density[filled],
                         self.body_diagonals, props.poisson_ratio[filled])

    def _pack(self, batch: BatchInput):
        """Build every pair's lattice in numpy and upload it (fields keep their shapes);
        returns the lattices (the gradient runner lays its spring table out from them)."""
        p = self.preset
        B, N, S = self.batch_size, self.N, self.S
        if batch.batch_size != B or tuple(batch.canvas) != tuple(self.canvas):
            raise SimulationError(f"engine sized for {B} pairs of {self.canvas}, got "
                                  f"{batch.batch_size} of {batch.canvas}")
        props = batch.voxel_properties(p)
        lats = [build_lattice(batch.materials[b], batch.fixed[b], batch.phases[b],
                              batch.free_end[b], p, self.body_diagonals, props[b])
                for b in range(B)]
        nodep = np.zeros((B, N, N_NODE_PARAMS))
        first = np.zeros((B, N + 1), dtype=np.int32)
        other = np.zeros((B, S), dtype=np.int32)
        sp = np.zeros((B, S, 5))
        n_nodes = np.zeros(B, dtype=np.int32)
        x0 = np.zeros((B, N, 3))
        Cb = self.bulk_node.shape[1]
        n_bulk = np.zeros(B, dtype=np.int32)
        bulk_node = np.zeros((B, Cb, 8), dtype=np.int32)
        bulk_p = np.zeros((B, Cb, 4))
        mass = np.zeros((B, N))
        weight = np.zeros((B, N))
        L, Lc = p.voxel_size, self.L_cell
        for b, lat in enumerate(lats):
            nb = n_nodes[b] = len(lat.mass)      # the pair's nodes; the slots after are unused
            m = lat.mass
            movable = (m > 0) & ~lat.fixed
            inv_m = np.where(movable, 1.0 / np.where(m > 0, m, 1.0), 0.0)
            # linear (Stokes-like) drag: 3 mu / L per unit exposed area (a sphere of
            # diameter L, 3 pi mu L, spread over its area pi L^2; L the voxel edge whatever
            # the refinement), plus the ground dashpot
            area = lat.area_pos.sum(1) + lat.area_neg.sum(1)
            nodep[b, :nb, NP_INV_M] = inv_m
            nodep[b, :nb, NP_GAMMA] = (lat.ground_c + 3 * p.viscosity / L * area) * inv_m
            # quadratic form drag 0.5 rho_f C_d A v^2 on faces moving along their outward normal
            q = 0.5 * p.fluid_density * p.drag_coefficient
            nodep[b, :nb, NP_QPOS:NP_QPOS + 3] = q * lat.area_pos * inv_m[:, None]
            nodep[b, :nb, NP_QNEG:NP_QNEG + 3] = q * lat.area_neg * inv_m[:, None]
            # floor penalty: stiffness E L per voxel split over its corners like the mass
            # (rate k/m = E / (rho L^2), preset E and density), dashpot ratio collision_damping
            kc_rate = p.youngs_modulus / (p.density * Lc * Lc)
            nodep[b, :nb, NP_KC] = np.where(movable, kc_rate, 0.0)
            cc_rate = 2 * p.collision_damping * math.sqrt(kc_rate)
            nodep[b, :nb, NP_CC] = np.where(movable, cc_rate, 0.0)
            # Coulomb friction against the floor, from the materials of the node's voxels
            nodep[b, :nb, NP_MUS] = lat.mu_s
            nodep[b, :nb, NP_MUD] = lat.mu_d
            n = len(lat.k)
            first[b, 1:] = np.cumsum(np.bincount(lat.springs[:, 0], minlength=N))
            other[b, :n] = lat.springs[:, 1]
            sp[b, :n, 0] = lat.k
            # the material's Kelvin-Voigt dashpot acts along each spring like the bond one:
            # the step adds the two coefficients (so does the split step's spring table)
            sp[b, :n, 1] = lat.c + lat.c_mat
            sp[b, :n, 2] = lat.l0
            sp[b, :n, 3] = lat.l0 * lat.act_sin
            sp[b, :n, 4] = lat.l0 * lat.act_cos
            x0[b, :nb] = lat.x0
            if self._bulk:
                nc = n_bulk[b] = len(lat.bulk_cell)
                bulk_node[b, :nc] = lat.corner_ids[lat.bulk_cell]
                bulk_p[b, :nc] = np.column_stack([lat.bulk_k, lat.bulk_c, lat.bulk_act])
            mass[b, :nb] = m
            weight[b, :nb] = lat.weight
        if self._collide:
            self._pack_collisions(batch, props, lats)
        fp = np.float32 if self.preset.precision == "f32" else np.float64
        self.nodep.from_numpy(nodep.astype(fp))
        self.first.from_numpy(first)
        self.other.from_numpy(other)
        self.sp.from_numpy(sp.astype(fp))
        self.x0.from_numpy(x0.astype(fp))
        self.x.from_numpy(x0.astype(fp))
        self.mass.from_numpy(mass.astype(fp))
        self.weight.from_numpy(weight.astype(fp))
        self.n_nodes.from_numpy(n_nodes)
        self.n_bulk.from_numpy(n_bulk)
        self.bulk_node.from_numpy(bulk_node)
        self.bulk_p.from_numpy(bulk_p.astype(fp))
        self._reset()
        self._lats = lats                 # node layout of each pair (voxel_centres reads it)
        self._packs += 1
        return lats

    def _pack_collisions(self, batch: BatchInput, props, lats):
        """Surface voxels and candidate pairs of every pair, listed once at rest; a surface
        voxel's contact size swings with its own signed drive strain. A voxel's centre is
        the mean of its own 8 corner nodes (lattice corner_ids; self-collision runs at
        nodes_per_edge 1, so cells are voxels)."""
        B = self.batch_size
        nx, ny, nz = self.canvas
        U, C = self.sv_node.shape[1], self.cand.shape[1]
        sv_node = np.zeros((B, U), dtype=np.int32)
        sv_corner = np.zeros((B, U, 8), dtype=np.int32)
        sv_act = np.zeros((B, U, 2))
        cand = np.zeros((B, C, 2), dtype=np.int32)
        n_surf = np.zeros(B, dtype=np.int32)
        n_cand = np.zeros(B, dtype=np.int32)
        for b in range(B):
            surf, pairs = contact_candidates(batch.materials[b] != 0, self.preset.self_collision,
                                             COLLISION_RADIUS, lats[b])
            n_surf[b], n_cand[b] = len(surf), len(pairs)
            sv_node[b, :len(surf)] = (surf[:, 0] * (ny + 1) + surf[:, 1]) * (nz + 1) + surf[:, 2]
            row = -np.ones((nx, ny, nz), dtype=np.int64)
            row[tuple(lats[b].cells.T)] = np.arange(len(lats[b].cells))
            sv_corner[b, :len(surf)] = lats[b].corner_ids[row[tuple(surf.T)]]
            a = props.amplitude[b][tuple(surf.T)]
            phi = batch.phases[b][tuple(surf.T)]
            sv_act[b, :len(surf), 0] = np.where(a != 0, a * np.cos(2 * np.pi * phi), 0.0)
            sv_act[b, :len(surf), 1] = np.where(a != 0, a * np.sin(2 * np.pi * phi), 0.0)
            cand[b, :len(pairs)] = pairs
        self.sv_node.from_numpy(sv_node)
        self.sv_corner.from_numpy(sv_corner)
        self.sv_act.from_numpy(sv_act.astype(np.float32 if self.preset.precision == "f32"
                                             else np.float64))
        self.cand.from_numpy(cand)
        self.n_surf.from_numpy(n_surf)
        self.n_cand.from_numpy(n_cand)

    def reset(self, batch: BatchInput) -> float:
        """Load a batch at rest (t = 0) for stepping by hand with `advance`; returns dt."""
        self.dt = self.time_step(batch)
        self._pack(batch)
        self.n_done = 0
        return self.dt

    @ti.kernel
    def _reset(self):
        for b, i in self.x:
            self.x[b, i] = self.x0[b, i]
            self.v[b, i] = ti.Vector([0.0, 0.0, 0.0])
            self.f[b, i] = ti.Vector([0.0, 0.0, 0.0])
        for b in self.status:
            self.status[b] = OK
            self.fail_step[b] = -1

    # -- the step ----------------------------------------------------------------------------
    @ti.func
    def _is_nonfinite(self, a):
        """NaN/inf test on the bit pattern (immune to fast-math folding of NaN compares)."""
        out = False
        if ti.static(ti.lang.impl.get_runtime().default_fp == ti.f64):
            exp = ti.u64(0x7FF0000000000000)
            out = (ti.bit_cast(a, ti.u64) & exp) == exp
        else:
            out = (ti.bit_cast(a, ti.u32) & ti.u32(0x7F800000)) == ti.u32(0x7F800000)
        return out

    @ti.func
    def _contact_force(self, c0, c1, w0, w1, s0, s1):
        """(touching, force on each corner of voxel 1) between two surface voxels with centres
        c0, c1, centre velocities w0, w1 and drive scales s0, s1 (voxel 0's corners get minus
        it). Shared by the forward step and the gradient's kernels."""
        reach, k, cdamp = ti.static(self._c_reach, self._c_k, self._c_damp)
        d = c1 - c0
        dist = d.norm()
        thr = reach * (s0 + s1)
        touch = dist < thr
        fv = ti.Vector([0.0, 0.0, 0.0])
        if touch:
            nrm = d / dist
            fn = k * (thr - dist)
            if ti.static(not self._envelope):
                closing = (w1 - w0).dot(nrm)
                fn = ti.max(fn - cdamp * closing, 0.0)
            fv = fn / 8 * nrm
        return touch, fv

    @ti.func
    def _contact_force_adjoint(self, c0, c1, w0, w1, s0, s1, g):
        """Adjoint of `_contact_force` for two touching voxels: g = d loss / d (force on each
        corner of voxel 1) -> d loss / d (c1 - c0), d loss / d (w1 - w0), d loss / d s0 (= that
        of s1). The contact-mode clamp at zero is held as taken."""
        reach, k, cdamp = ti.static(self._c_reach, self._c_k, self._c_damp)
        d = c1 - c0
        dist = d.norm()
        nrm = d / dist
        fn = k * (reach * (s0 + s1) - dist)
        g_fn = g.dot(nrm) / 8                  # fv = fn / 8 nrm
        g_w = ti.Vector([0.0, 0.0, 0.0])
        g_nrm = fn / 8 * g
        if ti.static(not self._envelope):
            dw = w1 - w0
            raw = fn - cdamp * dw.dot(nrm)
            g_fn = ti.select(raw > 0, g_fn, 0.0)
            g_nrm = ti.max(raw, 0.0) / 8 * g - cdamp * g_fn * dw
            g_w = -cdamp * g_fn * nrm
        # nrm = d / |d|: its adjoint projected off nrm, over |d|; fn's dist term along nrm
        g_d = (g_nrm - g_nrm.dot(nrm) * nrm) / dist - k * g_fn * nrm
        return g_d, g_w, reach * k * g_fn

    @ti.func
    def _collisions(self, b, sn, cs):
        """Penalty forces between candidate surface voxels, from the voxel centres (mean of the
        8 corners) at the start of the step, each spread equally over the voxel's 8 corners.
        envelope: Voxelyze's spheres, contact when the centre distance < 0.75 (s_i + s_j),
        stiffness E L, undamped; contact: touching, distance < 0.5 (s_i + s_j), stiffness E L,
        dashpot ratio collision_damping on the approach speed (never pulling)."""
        for u in range(self.n_surf[b]):
            nodes = self.sv_corner[b, u]
            c = ti.Vector([0.0, 0.0, 0.0])
            w = ti.Vector([0.0, 0.0, 0.0])
            for a in ti.static(range(8)):
                c += self.x[b, nodes[a]]
                w += self.v[b, nodes[a]]
            self.cen[b, u] = c / 8
            self.cvel[b, u] = w / 8
            q = self.sv_act[b, u]
            self.csc[b, u] = 1.0 + q[0] * sn + q[1] * cs
        for c in range(self.n_cand[b]):
            uv = self.cand[b, c]
            touch, fv = self._contact_force(self.cen[b, uv[0]], self.cen[b, uv[1]],
                                            self.cvel[b, uv[0]], self.cvel[b, uv[1]],
                                            self.csc[b, uv[0]], self.csc[b, uv[1]])
            if touch:
                n1, n2 = self.sv_corner[b, uv[0]], self.sv_corner[b, uv[1]]
                for a in ti.static(range(8)):
                    self.f[b, n1[a]] = self.f[b, n1[a]] - fv
                    self.f[b, n2[a]] = self.f[b, n2[a]] + fv

    @ti.func
    def state(self, a, b, i):
        """(x, v) of node i of pair b now (a: unused; the split step's fields have slots)."""
        return self.x[b, i], self.v[b, i]

    @ti.func
    def _bulk_forces(self, b, sn, cs):
        """The volumetric term's forces from the start-of-step state, added into f at every
        corner of every cell that carries it (volumetric.py), cell by cell."""
        g = ti.static(0.25 / self.L_cell)
        for u in range(self.n_bulk[b]):
            nodes = self.bulk_node[b, u]
            q = self.bulk_p[b, u]
            f0, f1, f2, d0, d1, d2 = cell_gradient(self, 0, b, nodes, g)
            p, c0, c1, c2 = cell_pressure(f0, f1, f2, d0, d1, d2, q[0], q[1],
                                          rest_volume(q[2], q[3], sn, cs))
            pg = p * g
            for c in ti.static(range(8)):
                self.f[b, nodes[c]] = self.f[b, nodes[c]] - corner_push(c, c0, c1, c2, pg)

    @ti.func
    def _node_update(self, xi, vi, fi, npar, dt, g, floor_z):
        """New (x, v) of a movable node from its start-of-step state and total spring (and
        contact) force fi: external forces (gravity, drag, floor), then symplectic Euler.
        Shared by the forward step and the gradient's kernels (lattice_step.py and its passes)."""
        # external forces, then symplectic Euler (velocity first). Vectors are built whole
        # (no component stores into a local: Taichi's reverse mode mishandles those)
        a = fi * npar[NP_INV_M] - npar[NP_GAMMA] * vi - ti.Vector([0.0, 0.0, g])
        if ti.static(self._quad_drag):
            # quadratic drag on the area facing the motion (+ faces when moving along +k)
            qv = ti.Vector([ti.select(vi[k] > 0, npar[NP_QPOS + k], npar[NP_QNEG + k])
                            for k in ti.static(range(3))])
            a = a - qv * ti.abs(vi) * vi
        vn = vi + a * dt
        if ti.static(self._floor):
            # penalty normal acceleration, never pulling, where the node is below the floor;
            # Coulomb friction on the tangential velocity: stick if the friction impulse of
            # this step can stop it (static coefficient when it was at rest), else slide
            # against it with the dynamic one. Branches are selects whose unused side stays
            # finite (the same values; no 0/0 in the derivative at rest).
            mu_s, mu_d = npar[NP_MUS], npar[NP_MUD]
            pen = floor_z - xi[2]
            an = ti.max(npar[NP_KC] * pen - npar[NP_CC] * vi[2], 0.0)
            speed = _planar_speed(vn)
            mu = ti.select(_planar_speed(vi) <= mu_s * an * dt, mu_s, mu_d)
            jf = mu * an * dt
            slide = speed > jf
            scale = ti.select(slide, 1.0 - jf / ti.select(slide, speed, 1.0), 0.0)
            vf = ti.Vector([vn[0] * scale, vn[1] * scale, vn[2] + an * dt])
            vn = ti.select(pen > 0, vf, vn)
        xn = xi + vn * dt
        return xn, vn

    @ti.func
    def _node_update_adjoint(self, xi, vi, fi, npar, dt, g, floor_z, gx, gv):
        """Adjoint of `_node_update` for a movable node: (gx, gv) = d loss / d (xn, vn) ->
        d loss / d (xi, vi, fi). Branches held as taken: the drag's sign, floor contact, the
        clamp of the normal push, stick or slip and the friction coefficient."""
        gvn = gv + gx * dt                     # xn = xi + vn dt
        gxi = gx
        gvi = ti.Vector([0.0, 0.0, 0.0])
        qv = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(self._quad_drag):
            qv = ti.Vector([ti.select(vi[k] > 0, npar[NP_QPOS + k], npar[NP_QNEG + k])
                            for k in ti.static(range(3))])
        if ti.static(self._floor):
            pen = floor_z - xi[2]
            mu_s, mu_d = npar[NP_MUS], npar[NP_MUD]
            if pen > 0:
                # the free update vn, recomputed, then the floor's map vn -> vf
                a = fi * npar[NP_INV_M] - npar[NP_GAMMA] * vi - ti.Vector([0.0, 0.0, g])
                if ti.static(self._quad_drag):
                    a = a - qv * ti.abs(vi) * vi
                vn = vi + a * dt
                raw = npar[NP_KC] * pen - npar[NP_CC] * vi[2]
                an = ti.max(raw, 0.0)
                speed = _planar_speed(vn)
                mu = ti.select(_planar_speed(vi) <= mu_s * an * dt, mu_s, mu_d)
                jf = mu * an * dt
                slide = speed > jf
                scale = ti.select(slide, 1.0 - jf / ti.select(slide, speed, 1.0), 0.0)
                g_scale = gvn[0] * vn[0] + gvn[1] * vn[1]
                g_an = gvn[2] * dt
                g_h = ti.Vector([gvn[0] * scale, gvn[1] * scale, gvn[2]])
                if slide:                      # scale = 1 - jf / speed, speed > jf >= 0
                    g_an += -g_scale / speed * mu * dt
                    gs = g_scale * jf / (speed * speed * speed)
                    g_h += ti.Vector([gs * vn[0], gs * vn[1], 0.0])
                if raw > 0:                    # an = KC pen - CC v_z, pen = floor_z - x_z
                    gxi -= ti.Vector([0.0, 0.0, g_an * npar[NP_KC]])
                    gvi -= ti.Vector([0.0, 0.0, g_an * npar[NP_CC]])
                gvn = g_h
        ga = gvn * dt                          # vn = vi + a dt
        gvi += gvn - npar[NP_GAMMA] * ga
        if ti.static(self._quad_drag):         # d (q |v| v) / dv = 2 q |v|
            gvi -= 2.0 * qv * ti.abs(vi) * ga
        return gxi, gvi, ga * npar[NP_INV_M]

    @ti.func
    def _step(self, b, n, dt, settle, omega, g, lim2, floor_z):
        # drive: rest length l0 (1 + sum_v w_v a sin(w t' + 2 pi phi_v)) = l0 + rs sin + rc cos
        sn, cs = drive_phase(n, dt, settle, omega)
        if ti.static(self._collide):
            self._collisions(b, sn, cs)
        if ti.static(self._bulk):
            self._bulk_forces(b, sn, cs)
        # One pass over the nodes in index order. Node i's springs go to higher nodes j, so when
        # i is reached every spring to a lower node has already scattered its force into f[i];
        # after i's own springs f[i] is complete and i can move at once: no spring of this step
        # reads it again. Each spring is evaluated once, with no atomics, in a fixed order.
        # (So every force uses start-of-step positions and velocities: a Jacobi step.)
        for i in range(self.n_nodes[b]):
            xi = self.x[b, i]
            vi = self.v[b, i]
            fi = self.f[b, i]
            for s in range(self.first[b, i], self.first[b, i + 1]):
                j = self.other[b, s]
                q = self.sp[b, s]
                fv = spring_force(xi, vi, self.x[b, j], self.v[b, j], q[0], q[1],
                                  rest_length(q[2], q[3], q[4], sn, cs))
                fi += fv
                self.f[b, j] = self.f[b, j] - fv
            self.f[b, i] = ti.Vector([0.0, 0.0, 0.0])
            if ti.static(self._record_force):
                self.f_rec[b, i] = fi
            npar = self.nodep[b, i]
            if npar[NP_INV_M] > 0:
                xn, vn = self._node_update(xi, vi, fi, npar, dt, g, floor_z)
                dx = xn - self.x0[b, i]
                d2 = dx.dot(dx)
                if self._is_nonfinite(d2):
                    self.status[b] = NONFINITE
                    self.fail_step[b] = n + 1
                elif d2 > lim2:
                    self.status[b] = RUNAWAY
                    self.fail_step[b] = n + 1
                self.v[b, i] = vn
                self.x[b, i] = xn

    @ti.func
    def _trace_pair(self, b):
        """trace_now[b] = the free end: the trace-weighted mean of pair b's nodes now."""
        tr = ti.Vector([0.0, 0.0, 0.0])
        for i in range(self.n_nodes[b]):
            w = self.weight[b, i]
            if w != 0:
                tr += w * self.x[b, i]
        self.trace_now[b] = tr

    @ti.kernel
    def _advance(self, n0: ti.i32, n1: ti.i32, dt: float, settle: float, omega: float, g: float,
                 lim2: float, floor_z: float):
        # one task per pair (see base.pair_loop_spread); its steps n0..n1-1 run serially inside
        for k in range(self.batch_size * ti.static(self._spread)):
            if k % ti.static(self._spread) != 0:
                continue
            b = k // ti.static(self._spread)
            for n in range(n0, n1):
                if self.status[b] == OK:
                    self._step(b, n, dt, settle, omega, g, lim2, floor_z)
            self._trace_pair(b)

    @ti.kernel
    def _advance_record(self, n0: ti.i32, j0: ti.i32, count: ti.i32, xs: ti.template(),
                        vs: ti.template(), fs: ti.template(), dt: float, settle: float,
                        omega: float, g: float, lim2: float, floor_z: float):
        """Steps n0 .. n0 + count - 1 of every live pair, as `_advance`, keeping after step
        n0 + k its state in slot j0 + k + 1 of xs, vs and, with record_force, the step's node
        forces in slot j0 + k of fs: the gradient's recomputation (adjoint.py)."""
        for k in range(self.batch_size * ti.static(self._spread)):
            if k % ti.static(self._spread) != 0:
                continue
            b = k // ti.static(self._spread)
            for q in range(count):
                if self.status[b] == OK:
                    self._step(b, n0 + q, dt, settle, omega, g, lim2, floor_z)
                for i in range(self.n_nodes[b]):
                    xs[j0 + q + 1, b, i] = self.x[b, i]
                    vs[j0 + q + 1, b, i] = self.v[b, i]
                    if ti.static(self._record_force):
                        fs[j0 + q, b, i] = self.f_rec[b, i]
            self._trace_pair(b)

    def advance(self, n_steps: int) -> None:
        """Advance every live pair by n_steps steps (after `reset` or `run`)."""
        p = self.preset
        self._advance(self.n_done, self.n_done + n_steps, self.dt, p.settle_time,
                      2 * math.pi / p.actuation_period, p.gravity,
                      (p.runaway_limit * p.voxel_size) ** 2, p.floor_height)
        self.n_done += n_steps

    # -- diagnostics -------------------------------------------------------------------------
    @ti.kernel
    def _energy(self, t: float, omega: float, g: float):
        for b in range(self.batch_size):
            sn, cs = 0.0, 0.0
            if t >= 0:
                sn = ti.sin(omega * t)
                cs = ti.cos(omega * t)
            ek, ee, eg = 0.0, 0.0, 0.0
            for i in range(self.n_nodes[b]):
                m = self.mass[b, i]
                ek += 0.5 * m * self.v[b, i].dot(self.v[b, i])
                eg += m * g * self.x[b, i][2]
            for i in range(self.n_nodes[b]):
                for s in range(self.first[b, i], self.first[b, i + 1]):
                    q = self.sp[b, s]
                    ext = (self.x[b, self.other[b, s]] - self.x[b, i]).norm() - (
                        q[2] + q[3] * sn + q[4] * cs)
                    ee += 0.5 * q[0] * ext * ext
            if ti.static(self._bulk):
                for u in range(self.n_bulk[b]):
                    q = self.bulk_p[b, u]
                    f0, f1, f2, _, _, _ = cell_gradient(self, 0, b, self.bulk_node[b, u],
                                                        ti.static(0.25 / self.L_cell))
                    dj = f0.dot(f1.cross(f2)) - rest_volume(q[2], q[3], sn, cs)
                    ee += 0.5 * q[0] * dj * dj
            self.energies[b] = ti.Vector([ek, ee, eg])

    def energy(self) -> np.ndarray:
        """[B, 3]: kinetic, elastic (springs and volumetric term) and gravitational energy (J,
        gravity from z = 0) now."""
        p = self.preset
        self._energy(self.n_done * self.dt - p.settle_time, 2 * math.pi / p.actuation_period,
                     p.gravity)
        return self.energies.to_numpy()

    def free_end(self) -> np.ndarray:
        """[B, 3] the traced free end (weighted mean voxel centre) after the last advance."""
        return self.trace_now.to_numpy()

    def positions(self) -> np.ndarray:
        """[B, N, 3] node positions now (m), in the engine's node slots like x0, v and mass:
        the grid's first, node n = (i * (ny+1) + j) * (nz+1) + k for n < N_grid (the first
        copy where a face-joined lattice has several), then the further node copies
        (joins.py; slots past a pair's n_nodes are unused and stay at 0)."""
        return self.x.to_numpy()

    # -- per-voxel records -------------------------------------------------------------------
    def voxel_centres(self, voxels, V: int) -> np.ndarray:
        """[B, V, 3] the centres (m) of each pair's voxels `voxels[b]` ([V_b, 3] canvas
        indices) now: the mean of the voxel's own 8 corner nodes (with refinement, the
        corners of its corner cells, n cells apart; with face joins, its own copies); NaN
        past V_b. Fields sized [B, V] on first use."""
        key = (V, self._packs, [v.tobytes() for v in voxels])
        if getattr(self, "_rec_key", None) != key:
            if getattr(self, "_rec_node", None) is None or self._rec_node.shape[1] != V:
                self._rec_node = ti.Vector.field(8, ti.i32, shape=(self.batch_size, V))
                self._rec_pos = ti.Vector.field(3, float, shape=(self.batch_size, V))
            n = self.n_sub
            node = -np.ones((self.batch_size, V, 8), dtype=np.int32)
            corners = np.array([(a, e, d) for a in (0, 1) for e in (0, 1) for d in (0, 1)])
            for b, vox in enumerate(voxels):
                lat = self._lats[b]
                row = -np.ones(self.lattice_canvas, dtype=np.int64)
                row[tuple(lat.cells.T)] = np.arange(len(lat.cells))
                for q, c in enumerate(corners):
                    cell = n * vox + (n - 1) * c      # the voxel's cell at its corner c
                    node[b, :len(vox), q] = lat.corner_ids[row[tuple(cell.T)], q]
            self._rec_node.from_numpy(node)
            self._rec_key = key
        self._centres()
        out = self._rec_pos.to_numpy()
        for b, vox in enumerate(voxels):
            out[b, len(vox):] = np.nan
        return out

    @ti.kernel
    def _centres(self):
        for b, v in self._rec_node:
            nodes = self._rec_node[b, v]
            c = ti.Vector([0.0, 0.0, 0.0])
            if nodes[0] >= 0:
                for a in ti.static(range(8)):
                    c += self.x[b, nodes[a]]
            self._rec_pos[b, v] = c / 8


def throughput(batch_sizes=(1, 50, 450), precision="f64", steps=1000, repeats=3,
               morphology=None, seed=0):
    """Voxel-steps per second of the physical preset for each batch size: {B: (per wall-clock
    second, per CPU-second of this process)}, filled voxels x steps over the stepping time
    (median of `repeats`; set-up and compile not included). On a shared machine the second
    figure shows what the code does per core it actually got."""
    import time

    from ... import Simulator, load_preset
    from ...morphology import Morphology

    p = load_preset("physical").replace(precision=precision)
    sim = Simulator(p)
    m = morphology or Morphology.with_shell(name="full")   # 1280 voxels, 1152 of them active
    rng = np.random.default_rng(seed)
    out = {}
    for B in batch_sizes:
        batch = sim.prepare([m] * B, rng.uniform(0, 1, (B,) + m.shape))
        eng = sim.engine_for(B, m.shape)
        eng.reset(batch)
        eng.advance(2)                                      # compile (or load from cache)
        wall, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            eng.advance(steps)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        work = B * m.n_voxels * steps
        out[B] = (work / float(np.median(wall)), work / float(np.median(cpu)))
    return out

