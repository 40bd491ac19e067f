"""The lattice step split at the node force, on time-slot fields (`LatticeAD`): the step of
the GPU node layout (node_layout.py), of the reverse-mode adjoint and of the forward-mode
derivative (adjoint.py). No gradient code is imported here.

The engine's step is a Jacobi step (all forces from the start-of-step positions and
velocities), so it splits at the node forces into kernels on time-slot fields x[slot, b, n],
v[slot, b, n], f[slot, b, n] (step j: slot j -> slot j + 1) that never read what they
overwrite, which is what Taichi's reverse mode needs:

* `contacts`: the self-collision forces from slot j, added into f[j];
* `cell_pass` (cell_pass.py): with volumetric_stiffness, the cells' volumetric forces from
  slot j, added into f[j];
* `spring_pass` (spring_pass.py): the spring forces from slot j, added into f[j] (each spring
  once, from the lattice's spring list: its two nodes, whatever the node layout);
* `nodes`: the node update (external forces, drag, floor, symplectic Euler) under f[j].

Run serially on a CPU (one pair, or few threads) they add the forces in the engine's order,
so their states are the engine's bit for bit.
"""
import numpy as np
import taichi as ti

from ..base import drive_phase
from .engine import N_NODE_PARAMS, MassSpringEngine
from .cell_pass import cell_pass
from .contact_pass import contact_pass
from .node_pass import node_pass
from .spring_pass import spring_pass


def spring_table(lats, S: int):
    """The lattices' springs as per-pair lists in the lattice's storage order (by lower node,
    then direction): ends [B, S, 2] (node i < node j), spk [B, S, 3] (k, c, l0), drv [B, S, 2]
    (l0 A, l0 B), zero past a pair's springs (k = 0: no force), and the spring counts [B].
    c is the spring's whole dashpot: its bond dashpot plus the material's Kelvin-Voigt one
    (tau k), both along the spring, as in the engine's own step."""
    B = len(lats)
    ends = np.zeros((B, S, 2), dtype=np.int32)
    spk = np.zeros((B, S, 3))
    drv = np.zeros((B, S, 2))
    count = np.zeros(B, dtype=np.int32)
    for b, lat in enumerate(lats):
        n = count[b] = len(lat.k)
        ends[b, :n] = lat.springs
        spk[b, :n] = np.stack([lat.k, lat.c + lat.c_mat, lat.l0], axis=1)
        drv[b, :n, 0] = lat.l0 * lat.act_sin
        drv[b, :n, 1] = lat.l0 * lat.act_cos
    return ends, spk, drv, count


@ti.data_oriented
class LatticeAD:
    """The fields of the AD kernels for the B pairs of one engine: `slots` time slots of the
    state and force, and the spring list (the engine's spring capacity per pair; k = 0 past a
    pair's springs). grad: adjoints (reverse mode); dual: tangents (forward mode; a step then
    clears the tangent of what it overwrites, as a forward-mode store adds to it)."""

    def __init__(self, eng: MassSpringEngine, slots: int, tab: int, grad=False, dual=False):
        self.eng = eng
        self.B, self.N, self.S = eng.batch_size, eng.N, eng.S
        self.slots = slots
        self.grad, self.dual = bool(grad), bool(dual)
        self.collide = eng._collide
        self.bulk = eng._bulk
        self.Cb = eng.bulk_node.shape[1]
        B, N, S = self.B, self.N, self.S
        kw = dict(needs_grad=self.grad, needs_dual=self.dual)
        self.x = ti.Vector.field(3, float, shape=(slots, B, N), **kw)
        self.v = ti.Vector.field(3, float, shape=(slots, B, N), **kw)
        self.f = ti.Vector.field(3, float, shape=(slots, B, N), **kw)    # total force, N
        self.ends = ti.Vector.field(2, ti.i32, shape=(B, S))            # nodes i < j
        self.n_springs = ti.field(ti.i32, shape=B)
        self.spk = ti.Vector.field(3, float, shape=(B, S))              # k, c, l0
        self.drv = ti.Vector.field(2, float, shape=(B, S), **kw)        # l0 A, l0 B
        # material (Kelvin-Voigt) dashpots tau k, N s/m; the pass runs only when there are any
        self.nodep = ti.Vector.field(N_NODE_PARAMS, float, shape=(B, N))
        self.tab = ti.Vector.field(2, float, shape=max(int(tab), 1))   # drive (sin, cos)
        self.status = ti.field(ti.i32, shape=B)                         # stepped while OK
        self.fail_step = ti.field(ti.i32, shape=B)
        U = eng.sv_act.shape[1]
        self.sv_act = ti.Vector.field(2, float, shape=(B, U), **kw)     # contact drive
        # the cells' drive (a cos 2 pi phi, a sin 2 pi phi) of the volumetric term
        self.bulk_q = ti.Vector.field(2, float, shape=(B, self.Cb), **kw)
        cfg = ti.lang.impl.current_cfg()
        # on a CPU with few threads (or one pair) a serial task beats contended atomics
        self.serial = cfg.arch in (ti.x64, ti.arm64) and (B <= 2 or cfg.cpu_max_num_threads <= 2)

    def field_bytes(self) -> int:
        """Bytes of these fields (values plus adjoints or tangents)."""
        item = 8 if ti.lang.impl.get_runtime().default_fp == ti.f64 else 4
        B, N, S, T = self.B, self.N, self.S, self.slots
        per = 2 if (self.grad or self.dual) else 1
        n = T * B * N * 9 * per + B * S * (3 + 2 * per) + B * N * N_NODE_PARAMS
        n += 2 * self.tab.shape[0] + (self.sv_act.shape[1] + self.Cb) * B * 2 * per
        return int(n * item + 8 * B * S + 12 * B)

    # ---- set-up -------------------------------------------------------------------------
    def load(self, lats, preset) -> None:
        """Fill the spring list from the engine's lattices (the engine's own values) and copy
        the node parameters."""
        ends, spk, drv, count = spring_table(lats, self.S)
        fp = np.float32 if preset.precision == "f32" else np.float64
        self.ends.from_numpy(ends)
        self.n_springs.from_numpy(count)
        self.spk.from_numpy(spk.astype(fp))
        self.drv.from_numpy(drv.astype(fp))
        self._copy_params(self.eng.nodep, self.eng.sv_act, self.eng.bulk_p)

    @ti.kernel
    def _copy_params(self, nodep: ti.template(), sv_act: ti.template(), bulk_p: ti.template()):
        for b, i in nodep:
            self.nodep[b, i] = nodep[b, i]
        for b, u in sv_act:
            self.sv_act[b, u] = sv_act[b, u]
        for b, u in bulk_p:
            self.bulk_q[b, u] = ti.Vector([bulk_p[b, u][2], bulk_p[b, u][3]])

    @ti.kernel
    def drive_table(self, n0: ti.i32, count: ti.i32, dt: float, settle: float, omega: float):
        """tab[t] = the drive of step n0 + t (the engine's function: the same bits)."""
        for t in range(count):
            sn, cs = drive_phase(n0 + t, dt, settle, omega)
            self.tab[t] = ti.Vector([sn, cs])

    @ti.func
    def state(self, a, b, i):
        """(x, v) of node i of pair b in slot a (the volumetric term's gather)."""
        return self.x[a, b, i], self.v[a, b, i]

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

    def step(self, n: int, j: int, args, clear: bool = False) -> int:
        """Step n (drive-table row j) on two slots, n % 2 -> the other: contacts, volumetric
        term, springs, node update (args: dt, g, lim2, floor_z); clear: zero the used force
        slot afterwards (in forward mode the node kernel clears it). Returns the new slot."""
        a, c = n % 2, 1 - n % 2
        if self.collide:
            contact_pass(self, a, j)
        if self.bulk:
            cell_pass(self, a, j)
        spring_pass(self, a, j)
        node_pass(self, a, c, n, *args, True)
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
