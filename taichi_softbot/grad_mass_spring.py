"""Reverse-mode gradient and forward-mode directional derivative of a mass_spring run.

One model: every kernel here calls the engine's own physics (engines/mass_spring.py:
`spring_force`, `rest_length`, `MassSpringEngine._node_update`, `_contact_force`, `_drive`).
The engine's step is a Jacobi step (all forces from the start-of-step positions and
velocities), so it splits at the node forces into kernels on time-slot fields x[slot, b, n],
v[slot, b, n], f[slot, b, n] (step j: slot j -> slot j + 1) that never read what they
overwrite, which is what Taichi's reverse mode needs:

* `contacts`, `springs`: the self-collision and spring forces from slot j, added into f[j]
  (each spring once, from a dense (node, direction) table);
* `nodes`: the node update (external forces, drag, floor, symplectic Euler) under f[j].

Run serially on a CPU (one pair, or few threads) they add the forces in the engine's order,
so their states are the engine's bit for bit. The gradient back-propagates each step with
`nodes.grad` then `springs.grad` (and `contacts.grad`); forward mode (`MassSpringJVP`) runs
the same three kernels under ti.ad.FwdMode.

Memory: segment checkpointing. The forward pass is the engine's own run, saving its state at
the start of every K-step segment (K = ceil(sqrt(steps))); the backward pass restarts the
engine from each checkpoint, latest first, keeping the K states and forces of the segment in
the slots (`_advance_record`), and back-propagates the segment step by step. Memory
O(sqrt(steps)) states; time one forward run, one recomputation and one reverse sweep. A run
whose slots fit in ALL_STEPS_BYTES is one segment filled by the forward run itself.

Piecewise parts are held at the branch the run took: floor contact and stick/slip, the sign of
the quadratic drag, contact on/off, the self-collision candidate lists (built at rest).
"""

import math

import numpy as np
import taichi as ti

from .engines.base import (NONFINITE, OK, RUNAWAY, BatchInput, drive_phase, flag_nonfinite,
                           nan_after_failure, sample_times)
from .engines.lattice import BODY_DIRS, EDGE_DIRS, FACE_DIRS, _voxel_springs, spring_constants
from .engines.mass_spring import NP_INV_M, N_NODE_PARAMS, MassSpringEngine, rest_length, \
    spring_force
from .materials import material

ALL_STEPS_BYTES = 256 * 2 ** 20   # one segment (no recomputation) when its slots fit in this
JVP_CHUNK = 1024                  # steps per drive table of the forward-mode pass


def segment_length(steps: int, slot_bytes: int, segment: int | None = None) -> int:
    """K: the whole run when all its slots fit in ALL_STEPS_BYTES, else ceil(sqrt(steps))."""
    if segment:
        return max(1, min(int(segment), steps))
    if (steps + 1) * slot_bytes <= ALL_STEPS_BYTES:
        return steps
    return int(math.ceil(math.sqrt(steps)))


@ti.data_oriented
class LatticeAD:
    """The fields of the AD kernels for the B pairs of one engine: `slots` time slots of the
    state and force, and the dense spring table (k = 0 where a node has no spring in a
    direction). grad: adjoints (reverse mode); dual: tangents (forward mode; a step then
    clears the tangent of what it overwrites, as a forward-mode store adds to it)."""

    def __init__(self, eng: MassSpringEngine, slots: int, tab: int, grad=False, dual=False):
        self.eng = eng
        self.B, self.N = eng.batch_size, eng.N
        self.slots = slots
        self.grad, self.dual = bool(grad), bool(dual)
        self.collide = eng._collide
        nx, ny, nz = eng.canvas
        self.dirs = EDGE_DIRS + FACE_DIRS + (BODY_DIRS if eng.body_diagonals else [])
        self.D = len(self.dirs)
        P, Q = (ny + 1) * (nz + 1), nz + 1
        self.offs = [a * P + b * Q + c for a, b, c in self.dirs]      # flat node offset, > 0
        B, N, D = self.B, self.N, self.D
        kw = dict(needs_grad=self.grad, needs_dual=self.dual)
        self.x = ti.Vector.field(3, float, shape=(slots, B, N), **kw)
        self.v = ti.Vector.field(3, float, shape=(slots, B, N), **kw)
        self.f = ti.Vector.field(3, float, shape=(slots, B, N), **kw)    # total force, N
        self.spk = ti.Vector.field(3, float, shape=(B, N, D))           # k, c, l0
        self.drv = ti.Vector.field(2, float, shape=(B, N, D), **kw)     # l0 A, l0 B
        self.nodep = ti.Vector.field(N_NODE_PARAMS, float, shape=(B, N))
        self.tab = ti.Vector.field(2, float, shape=max(int(tab), 1))   # drive (sin, cos)
        self.status = ti.field(ti.i32, shape=B)                         # stepped while OK
        self.fail_step = ti.field(ti.i32, shape=B)
        U = eng.sv_act.shape[1]
        self.sv_act = ti.Vector.field(2, float, shape=(B, U), **kw)     # contact drive
        self.corner_offsets = eng._corner_offsets
        cfg = ti.lang.impl.current_cfg()
        # on a CPU with few threads (or one pair) a serial task beats contended atomics
        self.serial = cfg.arch in (ti.x64, ti.arm64) and (B <= 2 or cfg.cpu_max_num_threads <= 2)

    def field_bytes(self) -> int:
        """Bytes of these fields (values plus adjoints or tangents)."""
        item = 8 if ti.lang.impl.get_runtime().default_fp == ti.f64 else 4
        B, N, D, S = self.B, self.N, self.D, self.slots
        per = 2 if (self.grad or self.dual) else 1
        n = S * B * N * 9 * per + B * N * D * (3 + 2 * per) + B * N * N_NODE_PARAMS
        n += 2 * self.tab.shape[0] + self.sv_act.shape[1] * B * 2 * per
        return int(n * item + 8 * B)

    # ---- set-up -------------------------------------------------------------------------
    def load(self, lats, preset) -> np.ndarray:
        """Fill the spring table from the engine's lattices (the engine's own values) and copy
        the node parameters; returns the table [B, N, D, 3] (k, c, l0) for the phase map."""
        B, N, D = self.B, self.N, self.D
        spk = np.zeros((B, N, D, 3))
        drv = np.zeros((B, N, D, 2))
        look = np.full(27, -1, dtype=np.int64)          # direction (+1 coded base 3) -> d
        for k, dvec in enumerate(self.dirs):
            look[int(np.dot(np.add(dvec, 1), (9, 3, 1)))] = k
        for b, lat in enumerate(lats):
            i, j = lat.springs[:, 0], lat.springs[:, 1]
            dv = np.rint((lat.x0[j] - lat.x0[i]) / preset.voxel_size).astype(np.int64)
            d = look[(dv + 1) @ np.array([9, 3, 1])]
            spk[b, i, d] = np.stack([lat.k, lat.c, lat.l0], axis=1)
            drv[b, i, d, 0] = lat.l0 * lat.act_sin
            drv[b, i, d, 1] = lat.l0 * lat.act_cos
        fp = np.float32 if preset.precision == "f32" else np.float64
        self.spk.from_numpy(spk.astype(fp))
        self.drv.from_numpy(drv.astype(fp))
        self._copy_params(self.eng.nodep, self.eng.sv_act)
        return spk

    @ti.kernel
    def _copy_params(self, nodep: ti.template(), sv_act: ti.template()):
        for b, i in nodep:
            self.nodep[b, i] = nodep[b, i]
        for b, u in sv_act:
            self.sv_act[b, u] = sv_act[b, u]

    @ti.kernel
    def drive_table(self, n0: ti.i32, count: ti.i32, dt: float, settle: float, omega: float):
        """tab[t] = the drive of step n0 + t (the engine's function: the same bits)."""
        for t in range(count):
            sn, cs = drive_phase(n0 + t, dt, settle, omega)
            self.tab[t] = ti.Vector([sn, cs])

    # ---- the step, split at the force: slot a -> slot c, drive tab[t] ---------------------
    # (serial: one task on a CPU, where Taichi turns the atomic adds into plain ones, about
    # twice as fast as contended ones; the sums then run in the engine's order, bit for bit)
    @ti.kernel
    def clear_force(self, a: ti.i32):
        """f[a] = 0 (and its tangent) before the step's forces are added into it."""
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, self.N):
            self.f[a, b, i] = ti.Vector([0.0, 0.0, 0.0])
            if ti.static(self.dual):
                self.f.dual[a, b, i] = ti.Vector([0.0, 0.0, 0.0])

    @ti.kernel
    def contacts(self, a: ti.i32, t: ti.i32):
        """Self-collision forces from slot a added into f[a], candidate by candidate in the
        engine's order (one serial task per pair, as in the engine)."""
        ti.loop_config(serialize=self.serial)
        for b in range(self.B):
            if self.status[b] == OK:
                dr = self.tab[t]
                for c in range(self.eng.n_cand[b]):
                    uv = self.eng.cand[b, c]
                    n1, n2 = self.eng.sv_node[b, uv[0]], self.eng.sv_node[b, uv[1]]
                    c1 = ti.Vector([0.0, 0.0, 0.0])
                    w1 = ti.Vector([0.0, 0.0, 0.0])
                    c2 = ti.Vector([0.0, 0.0, 0.0])
                    w2 = ti.Vector([0.0, 0.0, 0.0])
                    for k in ti.static(self.corner_offsets):
                        c1 += self.x[a, b, n1 + k]
                        w1 += self.v[a, b, n1 + k]
                        c2 += self.x[a, b, n2 + k]
                        w2 += self.v[a, b, n2 + k]
                    q1, q2 = self.sv_act[b, uv[0]], self.sv_act[b, uv[1]]
                    s1 = 1.0 + q1[0] * dr[0] + q1[1] * dr[1]
                    s2 = 1.0 + q2[0] * dr[0] + q2[1] * dr[1]
                    touch, fv = self.eng._contact_force(c1 / 8, c2 / 8, w1 / 8, w2 / 8,
                                                        s1, s2)
                    if touch:
                        for k in ti.static(self.corner_offsets):
                            self.f[a, b, n1 + k] -= fv
                            self.f[a, b, n2 + k] += fv

    @ti.kernel
    def springs(self, a: ti.i32, t: ti.i32):
        """Every spring once, from slot a: its force added into f[a] at its lower node and
        subtracted at its upper one (node by node, directions in order: the engine's sums)."""
        N = ti.static(self.N)
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, N):
            if self.status[b] == OK:
                dr = self.tab[t]
                for d in ti.static(range(self.D)):
                    o = ti.static(self.offs[d])
                    if i + o < N:
                        kc = self.spk[b, i, d]
                        if kc[0] > 0:
                            ab = self.drv[b, i, d]
                            fv = spring_force(self.x[a, b, i], self.v[a, b, i],
                                              self.x[a, b, i + o], self.v[a, b, i + o],
                                              kc[0], kc[1],
                                              rest_length(kc[2], ab[0], ab[1], dr[0], dr[1]))
                            self.f[a, b, i] += fv
                            self.f[a, b, i + o] -= fv

    @ti.kernel
    def nodes(self, a: ti.i32, c: ti.i32, n: ti.i32, dt: float, g: float, lim2: float,
              mu_s: float, mu_d: float, floor_z: float, check: ti.template()):
        """The engine's node update under the force f[a], slot a -> slot c; check: flag a
        runaway at step n like the engine (the pair then stops). Non-finite states are found
        afterwards (they stay non-finite): forward mode cannot compile the engine's bit test."""
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, self.N):
            if self.status[b] == OK:
                xi = self.x[a, b, i]
                vi = self.v[a, b, i]
                npar = self.nodep[b, i]
                xn = xi
                vn = vi
                if npar[NP_INV_M] > 0:
                    xn, vn = self.eng._node_update(xi, vi, self.f[a, b, i], npar, dt, g,
                                                   mu_s, mu_d, floor_z)
                    if ti.static(check):
                        dx = xn - self.eng.x0[b, i]
                        if dx.dot(dx) > lim2:
                            self.status[b] = RUNAWAY
                            self.fail_step[b] = n + 1
                if ti.static(self.dual):        # a forward-mode store adds to the tangent
                    self.x.dual[c, b, i] = ti.Vector([0.0, 0.0, 0.0])
                    self.v.dual[c, b, i] = ti.Vector([0.0, 0.0, 0.0])
                self.x[c, b, i] = xn
                self.v[c, b, i] = vn
                if ti.static(self.dual):        # two slots: f[c] is the next step's, cleared
                    self.f[c, b, i] = ti.Vector([0.0, 0.0, 0.0])
                    self.f.dual[c, b, i] = ti.Vector([0.0, 0.0, 0.0])

    def step(self, n: int, j: int, args, clear: bool = False) -> int:
        """Step n (drive-table row j) on two slots, n % 2 -> the other: contacts, springs,
        node update (args: dt, g, lim2, mu_s, mu_d, floor_z); clear: zero the used force
        slot afterwards (in forward mode the node kernel clears it). Returns the new slot."""
        a, c = n % 2, 1 - n % 2
        if self.collide:
            self.contacts(a, j)
        self.springs(a, j)
        self.nodes(a, c, n, *args, True)
        if clear:
            self.clear_force(a)
        return c

    # ---- state moves, traces, adjoints --------------------------------------------------
    @ti.kernel
    def start(self):
        """Slot 0 = the engine's state (at rest, or a restored checkpoint)."""
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, self.N):
            self.x[0, b, i] = self.eng.x[b, i]
            self.v[0, b, i] = self.eng.v[b, i]

    @ti.kernel
    def save(self, ck: ti.template(), s: ti.i32):
        """Checkpoint s = the engine's state."""
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, self.N):
            ck.x[s, b, i] = self.eng.x[b, i]
            ck.v[s, b, i] = self.eng.v[b, i]

    @ti.kernel
    def restore(self, ck: ti.template(), s: ti.i32):
        """The engine's state = checkpoint s."""
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, self.N):
            self.eng.x[b, i] = ck.x[s, b, i]
            self.eng.v[b, i] = ck.v[s, b, i]

    @ti.kernel
    def trace(self, a: ti.i32, out: ti.template(), s: ti.i32):
        """out[b, s, :] += sum_n w_n x[a, b, n]: the engine's trace, summed in its order."""
        for b in range(self.B):
            for i in range(self.N):
                w = self.eng.weight[b, i]
                if w != 0:
                    for k in ti.static(range(3)):
                        out[b, s, k] += w * self.x[a, b, i][k]

    @ti.kernel
    def inject(self, a: ti.i32, g: ti.types.ndarray()):
        """Adjoint of a trace sample taken at slot a: x.grad[a] += w_n d loss / d sample."""
        ti.loop_config(serialize=self.serial)
        for b, i in ti.ndrange(self.B, self.N):
            w = self.eng.weight[b, i]
            if w != 0:
                self.x.grad[a, b, i] += w * ti.Vector([g[b, 0], g[b, 1], g[b, 2]])

    @ti.kernel
    def carry_grad(self, a: ti.i32, c: ti.i32):
        """Adjoint of slot a -> slot c (the end of the previous segment), then those of slots
        0 .. c - 1 and of the forces zeroed for the segment's reverse sweep."""
        for b, i in ti.ndrange(self.B, self.N):
            self.x.grad[c, b, i] = self.x.grad[a, b, i]
            self.v.grad[c, b, i] = self.v.grad[a, b, i]
        z = ti.Vector([0.0, 0.0, 0.0])
        for t, b, i in ti.ndrange(c, self.B, self.N):
            self.x.grad[t, b, i] = z
            self.v.grad[t, b, i] = z
            self.f.grad[t, b, i] = z


@ti.data_oriented
class Checkpoints:
    """C saved states [C, B, N]."""

    def __init__(self, count: int, B: int, N: int):
        self.count = max(int(count), 1)
        self.x = ti.Vector.field(3, float, shape=(self.count, B, N))
        self.v = ti.Vector.field(3, float, shape=(self.count, B, N))


# ---- phases <-> the drive terms of the kernels ------------------------------------------------
def _drive_map(spk, batch: BatchInput, preset, b: int, body_diagonals: bool):
    """Pair b's voxels [V, 3], their actuated flags, and for every local spring of a voxel
    (node, direction index, weight l0 k_v / k): l0 A of a spring is sum_v weight a cos(2 pi
    phi_v) over its voxels (l0 B: sin), so d (l0 A) / d (a cos 2 pi phi_v) = weight."""
    nx, ny, nz = batch.canvas
    shape_n = (nx + 1, ny + 1, nz + 1)
    mats = batch.materials[b]
    vox = np.argwhere(mats != 0)
    mids = mats[tuple(vox.T)]
    mat = {int(m): material(int(m)) for m in np.unique(mids)}
    E_v = np.array([mat[int(m)].youngs_modulus if mat[int(m)].youngs_modulus is not None
                    else preset.youngs_modulus for m in mids])
    act = np.array([mat[int(m)].actuated for m in mids], dtype=bool)
    kvals = spring_constants(E_v, preset.voxel_size, body_diagonals)
    local, _ = _voxel_springs(body_diagonals)
    terms = []
    for start, di, kind in local:
        node = np.ravel_multi_index(tuple((vox + start).T), shape_n)
        k = spk[b, node, di, 0]
        w = np.where(k > 0, spk[b, node, di, 2] * kvals[kind] / np.where(k > 0, k, 1.0), 0.0)
        terms.append((node, di, w))
    return vox, act, terms


def _surface_index(vox, batch, sv_node, n_surf, b):
    """Index into pair b's voxel list of every surface voxel (its lowest corner sv_node)."""
    nx, ny, nz = batch.canvas
    index = -np.ones((nx, ny, nz), dtype=np.int64)
    index[tuple(vox.T)] = np.arange(len(vox))
    return index[np.unravel_index(sv_node[b, :n_surf[b]], (nx + 1, ny + 1, nz + 1))]


def phase_grad(spk, batch: BatchInput, preset, g_drv, g_act=None, sv_node=None, n_surf=None,
               body_diagonals=False) -> np.ndarray:
    """d loss / d phase [B, nx, ny, nz] (per cycle) from the adjoints of the spring table's
    drive terms g_drv [B, N, D, 2] and of the contact drive scales g_act [B, U, 2] (a surface
    voxel's (a cos 2 pi phi, a sin 2 pi phi)); 0 on passive and empty cells."""
    out = np.zeros((batch.batch_size,) + tuple(batch.canvas))
    two_pi, amp = 2.0 * np.pi, preset.actuation_amplitude
    for b in range(batch.batch_size):
        vox, act, terms = _drive_map(spk, batch, preset, b, body_diagonals)
        if len(vox) == 0:
            continue
        gc = np.zeros(len(vox))                 # d loss / d (a cos 2 pi phi_v)
        gs = np.zeros(len(vox))                 # d loss / d (a sin 2 pi phi_v)
        for node, di, w in terms:
            gc += w * g_drv[b, node, di, 0]
            gs += w * g_drv[b, node, di, 1]
        if g_act is not None and n_surf[b] > 0:
            m = _surface_index(vox, batch, sv_node, n_surf, b)
            np.add.at(gc, m, g_act[b, :n_surf[b], 0])
            np.add.at(gs, m, g_act[b, :n_surf[b], 1])
        phi = batch.phases[b][tuple(vox.T)]
        dphi = two_pi * amp * (-np.sin(two_pi * phi) * gc + np.cos(two_pi * phi) * gs)
        out[b][tuple(vox.T)] = np.where(act, dphi, 0.0)
    return out


def phase_tangent(spk, batch: BatchInput, preset, direction, sv_node=None, n_surf=None,
                  body_diagonals=False):
    """The forward map of `phase_grad`: a phase direction [B, nx, ny, nz] (cycles) -> the
    tangents of the drive terms [B, N, D, 2] and of the contact drive scales [B, U, 2]."""
    B, N, D = spk.shape[:3]
    t_drv = np.zeros((B, N, D, 2))
    t_act = None if sv_node is None else np.zeros(sv_node.shape + (2,))
    two_pi, amp = 2.0 * np.pi, preset.actuation_amplitude
    for b in range(B):
        vox, act, terms = _drive_map(spk, batch, preset, b, body_diagonals)
        if len(vox) == 0:
            continue
        phi = batch.phases[b][tuple(vox.T)]
        dp = np.where(act, direction[b][tuple(vox.T)], 0.0)
        tc = -two_pi * amp * np.sin(two_pi * phi) * dp       # tangent of a cos 2 pi phi
        ts = two_pi * amp * np.cos(two_pi * phi) * dp        # tangent of a sin 2 pi phi
        for node, di, w in terms:
            np.add.at(t_drv[b, :, di, 0], node, w * tc)
            np.add.at(t_drv[b, :, di, 1], node, w * ts)
        if t_act is not None and n_surf[b] > 0:
            m = _surface_index(vox, batch, sv_node, n_surf, b)
            t_act[b, :n_surf[b], 0] = tc[m]
            t_act[b, :n_surf[b], 1] = ts[m]
    return t_drv, t_act


# ---- runners --------------------------------------------------------------------------------
class _Runner:
    """What the reverse- and forward-mode runners share: the engine (packing, rest state,
    weights, contact lists; for the gradient also the recomputation), the AD fields and the
    step's constants."""

    def __init__(self, preset, batch_size: int, canvas, slots: int, tab: int, grad: bool,
                 dual: bool):
        self.preset = preset
        self.eng = MassSpringEngine(preset, batch_size, tuple(canvas), record_force=grad)
        self.ad = LatticeAD(self.eng, slots, tab, grad=grad, dual=dual)

    def _load(self, batch):
        """Pack the batch (engine at rest, AD fields, every pair live); returns dt, the
        sample steps and the spring table."""
        e, p = self.eng, self.preset
        dt = e.time_step(batch)
        steps, samples = sample_times(dt, p.total_time, p.sample_interval, start=p.settle_time)
        e.dt = dt
        lats = e._pack(batch)
        e.n_done = 0
        spk = self.ad.load(lats, p)
        self.ad.status.fill(OK)
        self.ad.fail_step.fill(-1)
        return dt, steps, samples, spk

    def _args(self, dt):
        p = self.preset
        return (dt, p.gravity, (p.runaway_limit * p.voxel_size) ** 2, p.static_friction,
                p.dynamic_friction, p.floor_height)

    def _drive_table(self, n0, count, dt):
        p = self.preset
        self.ad.drive_table(n0, count, dt, p.settle_time, 2 * math.pi / p.actuation_period)

    def _contact_lists(self):
        if not self.ad.collide:
            return None, None
        return self.eng.sv_node.to_numpy(), self.eng.n_surf.to_numpy()

    @staticmethod
    def _nan_after_failure(trace, samples, status, fstep):
        return nan_after_failure(trace, samples, status, fstep)


class MassSpringGradient(_Runner):
    """Fitness and d fitness / d phase of B pairs of one canvas under one mass_spring preset
    (the runner interface of grad.GRADIENT_RUNNERS)."""

    def __init__(self, preset, batch_size: int, canvas, steps: int, segment: int | None = None):
        nx, ny, nz = canvas
        N = (nx + 1) * (ny + 1) * (nz + 1)
        item = 8 if preset.precision == "f64" else 4
        slot = batch_size * N * 18 * item          # x, v, f and their adjoints
        self.steps = steps
        self.K = segment_length(steps, slot, segment)
        self.n_seg = -(-steps // self.K)
        super().__init__(preset, batch_size, canvas, self.K + 1, self.K, grad=True, dual=False)
        self.ckpt = Checkpoints(self.n_seg, batch_size, N) if self.n_seg > 1 else None

    def field_bytes(self) -> int:
        """Bytes held in Taichi fields for this gradient: the engine's (set-up, state, contact
        lists), the state slots with adjoints, the spring table, the checkpoints."""
        e = self.eng
        item = 8 if self.preset.precision == "f64" else 4
        B, N, S = e.batch_size, e.N, e.S
        real = B * N * (5 * 3 + N_NODE_PARAMS + 2) + B * S * 5 + 9 * B
        real += e.sv_act.shape[1] * B * 9
        ints = B * (N + 1 + S + e.sv_node.shape[1] + 2 * e.cand.shape[1] + 4)
        n = real * item + ints * 4 + self.ad.field_bytes()
        if self.ckpt is not None:
            n += self.ckpt.count * B * N * 6 * item
        return int(n)

    def sweep_steps(self) -> int:
        """Steps simulated per pair by one value_and_grad (for step budgets): the forward run,
        the recomputation of every segment when checkpointed, and the reverse sweep."""
        return (3 if self.n_seg > 1 else 2) * int(self.steps)

    def _fill(self, n0, m, engine_args, sample_at=(), trace=None):
        """The engine's steps n0 .. n0 + m - 1 from its current state into slots 1 .. m (and
        their forces into f[0 .. m-1]), stopping at the given sample steps for the trace."""
        e, ad = self.eng, self.ad
        stops = sorted({n for n in sample_at if n0 < n <= n0 + m} | {n0 + m})
        done = n0
        for n in stops:
            e._advance_record(done, done - n0, n - done, ad.x, ad.v, ad.f, *engine_args)
            done = n
            if trace is not None and n in sample_at:
                trace[:, sample_at[n], 1:] = e.trace_now.to_numpy()
        e.n_done = n0 + m

    def _backward_step(self, j, n, args):
        """The adjoint of step n (slot j -> j + 1): node update, then springs and contacts."""
        ad = self.ad
        ad.nodes.grad(j, j + 1, n, *args, False)
        ad.springs.grad(j, j)
        if ad.collide:
            ad.contacts.grad(j, j)

    def value_and_grad(self, batch: BatchInput, trace_grad):
        """Run the batch, call trace_grad(trace [B, S, 4], ok [B]) -> (fitness [B],
        d fitness / d trace [B, S, 4]) and return (fitness, d fitness / d phase [B, nx, ny, nz]
        in m per cycle, trace, status)."""
        e, ad, p, K = self.eng, self.ad, self.preset, self.K
        dt, steps, samples, spk = self._load(batch)
        assert steps == self.steps, (steps, self.steps)
        args = self._args(dt)
        engine_args = (dt, p.settle_time, 2 * math.pi / p.actuation_period, p.gravity,
                       args[2], p.static_friction, p.dynamic_friction, p.floor_height)
        n_run = samples[-1]                 # the steps after the last sample change nothing
        n_seg = -(-n_run // K)
        sample_at = {n: k for k, n in enumerate(samples)}
        B = batch.batch_size
        trace = np.empty((B, len(samples), 4))
        trace[:, :, 0] = np.array(samples) * dt
        # ---- forward: the engine (one segment: straight into the slots; else saving the
        # state at every segment start) -------------------------------------------------------
        if n_seg == 1:
            ad.start()
            self._fill(0, n_run, engine_args, sample_at, trace)
        else:
            for n in sorted(set(samples) | set(range(0, n_run, K))):
                if n > e.n_done:
                    e.advance(n - e.n_done)
                if n % K == 0 and n < n_run:
                    ad.save(self.ckpt, n // K)
                if n in sample_at:
                    trace[:, sample_at[n], 1:] = e.trace_now.to_numpy()
        status = e.status.to_numpy().astype(np.int64)
        trace = self._nan_after_failure(trace, samples, status, e.fail_step.to_numpy())
        ok = status == OK
        fit, gtr = trace_grad(trace, ok)
        gtr = np.where(ok[:, None, None], gtr, 0.0)
        fp = np.float32 if p.precision == "f32" else np.float64
        live = np.where(ok, OK, NONFINITE).astype(np.int32)     # failed pairs are skipped
        ad.status.from_numpy(live)

        # ---- backward, segment by segment, each recomputed from its checkpoint --------------
        for fld in (ad.x, ad.v, ad.f, ad.drv, ad.sv_act):
            fld.grad.fill(0.0)
        for seg in reversed(range(n_seg)):
            n0, n1 = seg * K, min(n_run, (seg + 1) * K)
            m = n1 - n0
            self._drive_table(n0, m, dt)
            if n_seg > 1:
                ad.restore(self.ckpt, seg)
                e.status.from_numpy(live)
                ad.start()
                self._fill(n0, m, engine_args)
                if seg != n_seg - 1:
                    ad.carry_grad(0, m)
            for k, ns in enumerate(samples):
                if n0 < ns <= n1:
                    ad.inject(ns - n0, np.ascontiguousarray(gtr[:, k, 1:4], dtype=fp))
            for j in range(m - 1, -1, -1):
                self._backward_step(j, n0 + j, args)
        sv, nsurf = self._contact_lists()
        g_act = ad.sv_act.grad.to_numpy() if ad.collide else None
        g = phase_grad(spk, batch, p, ad.drv.grad.to_numpy(), g_act, sv, nsurf,
                       e.body_diagonals)
        g[~ok] = np.nan
        return fit, g, trace, status


class MassSpringJVP(_Runner):
    """Fitness and its directional derivative along a phase direction, by Taichi's forward
    mode (ti.ad.FwdMode) through the split step (contacts, springs, nodes): one pass, two
    state slots (memory independent of the run's length)."""

    def __init__(self, preset, batch_size: int, canvas, steps: int):
        self.steps = steps
        super().__init__(preset, batch_size, canvas, 2, min(JVP_CHUNK, steps), grad=False,
                         dual=True)
        self._seed = ti.field(float, shape=(), needs_dual=True)
        self._tr = None

    def field_bytes(self) -> int:
        return int(self.ad.field_bytes())

    def _trace_field(self, n_samples: int):
        """[B, S, 3] trace samples with tangents (allocated once per sample count)."""
        if self._tr is None or self._tr.shape[1] != n_samples:
            self._tr = ti.field(float, shape=(self.eng.batch_size, n_samples, 3),
                                needs_dual=True)
        return self._tr

    def jvp(self, batch: BatchInput, direction: np.ndarray, trace_grad):
        """(fitness [B], d fitness along direction [B], trace, status); direction
        [B, nx, ny, nz] in cycles; trace_grad as in MassSpringGradient.value_and_grad."""
        e, ad, p = self.eng, self.ad, self.preset
        dt, steps, samples, spk = self._load(batch)
        assert steps == self.steps, (steps, self.steps)
        args = self._args(dt)
        n_run = samples[-1]
        sample_at = {n: k for k, n in enumerate(samples)}
        tr = self._trace_field(len(samples))
        sv, nsurf = self._contact_lists()
        t_drv, t_act = phase_tangent(spk, batch, p, np.asarray(direction, np.float64), sv,
                                     nsurf, e.body_diagonals)
        # tangents zero but for the drive terms', set outside forward mode (Taichi's own copy
        # kernels cannot run inside it)
        fp = np.float32 if p.precision == "f32" else np.float64
        for fld in (ad.x, ad.v, ad.f, tr):
            fld.dual.fill(0.0)
        tr.fill(0.0)
        ad.drv.dual.from_numpy(t_drv.astype(fp))
        ad.sv_act.dual.from_numpy((t_act if t_act is not None
                                   else np.zeros(ad.sv_act.shape + (2,))).astype(fp))
        ad.start()
        cfg = ti.lang.impl.current_cfg()
        scalarize = cfg.force_scalarize_matrix
        try:
            # Taichi 1.7.4's forward mode does not compile local vectors unless matrices are
            # scalarised in the frontend (assertion in UnaryOpStmt); set for these kernels only
            cfg.force_scalarize_matrix = True
            for n0 in range(0, n_run, JVP_CHUNK):
                m = min(JVP_CHUNK, n_run - n0)
                self._drive_table(n0, m, dt)
                with ti.ad.FwdMode(loss=tr, param=self._seed, seed=[0.0],
                                   clear_gradients=False):
                    if n0 == 0:
                        ad.clear_force(0)
                    for j in range(m):
                        n = n0 + j
                        c = ad.step(n, j, args)
                        if n + 1 in sample_at:
                            ad.trace(c, tr, sample_at[n + 1])
        finally:
            cfg.force_scalarize_matrix = scalarize
        trace = np.empty((batch.batch_size, len(samples), 4))
        trace[:, :, 0] = np.array(samples) * dt
        trace[:, :, 1:] = tr.to_numpy()
        status = ad.status.to_numpy().astype(np.int64)
        fstep = ad.fail_step.to_numpy()
        # a non-finite state stays so: it shows in the last state or in the trace
        flag_nonfinite(trace, ad.x.to_numpy()[n_run % 2], samples, status, fstep, n_run)
        trace = self._nan_after_failure(trace, samples, status, fstep)
        ok = status == OK
        fit, gtr = trace_grad(trace, ok)
        dtr = tr.dual.to_numpy()
        d = np.where(ok, (gtr[:, :, 1:4] * dtr).sum(axis=(1, 2)), np.nan)
        return fit, d, trace, status
