"""The hand-written reverse sweep of the mass_spring engine (`LatticeReverse`): the adjoint of
a whole segment of steps in one kernel, one serial task per pair, in the engine's own layout.

The engine's step is a Jacobi step: every force from the start-of-step state, node i's springs
going to higher nodes j, node i moved once its force is complete. Its adjoint runs the nodes
the other way, highest first, on one running adjoint (ax, av) of the state:

* node i: the node update's adjoint (`MassSpringEngine._node_update_adjoint`) takes the
  adjoint of i's state after the step to that of its state before it and to gf[i], the
  adjoint of its total force;
* then node i's springs (i, j), j > i: j's force adjoint gf[j] is already known, so each
  spring's adjoint (`spring_force_adjoint`, driven by gf[i] - gf[j]) is added to node j's
  running adjoint in place and node i's in registers; its drive terms' adjoints go to gsp;
* then the self-collision candidates (`_contact_force_adjoint`) and the cells' volumetric
  term (`cell_pressure_adjoint`, volumetric.py), all gf being known.

No atomics (one task per pair); the state of every step comes from the slots the engine's
recording run filled (x, v; the node forces too when the floor needs them).
"""
import taichi as ti

from ..base import OK, drive_phase, pair_loop_spread
from .engine import NP_INV_M, MassSpringEngine
from .spring_pass import spring_force_adjoint
from .volumetric import SIGNS, cell_gradient, cell_pressure_adjoint


@ti.data_oriented
class LatticeReverse:
    """Slots x, v [slots, B, N] (and f when the floor is on) filled by the engine's recording
    run, the running state adjoint ax, av [B, N], the force adjoint gf [B, N], and the drive
    adjoints gsp [B, S] (of each spring's l0 A, l0 B), gsv [B, U] (of each surface voxel's
    a cos 2 pi phi, a sin 2 pi phi) and gsb [B, Cb] (the same of each volumetric cell's)."""

    def __init__(self, eng: MassSpringEngine, slots: int):
        self.eng = eng
        B, N = eng.batch_size, eng.N
        self.B, self.N = B, N
        self.slots = slots
        self.keep_force = eng._floor            # the free update vn is needed on the floor
        self.collide = eng._collide
        self.bulk = eng._bulk
        # a node's values side by side (one place per node): the sweep reads them together
        self.x = ti.Vector.field(3, float)
        self.v = ti.Vector.field(3, float)
        ti.root.dense(ti.ijk, (slots, B, N)).place(self.x, self.v)
        self.f = ti.Vector.field(3, float, shape=(slots if self.keep_force else 1, B, N))
        self.ax = ti.Vector.field(3, float)
        self.av = ti.Vector.field(3, float)
        self.gf = ti.Vector.field(3, float)
        ti.root.dense(ti.ij, (B, N)).place(self.ax, self.av, self.gf)
        self.gsp = ti.Vector.field(2, float, shape=(B, eng.S))
        self.gsv = ti.Vector.field(2, float, shape=eng.sv_act.shape)
        self.gsb = ti.Vector.field(2, float, shape=eng.bulk_node.shape)
        self.live = ti.field(ti.i32, shape=B)
        self._spread = pair_loop_spread()

    def field_bytes(self) -> int:
        item = 8 if ti.lang.impl.get_runtime().default_fp == ti.f64 else 4
        B, N = self.B, self.N
        n = (2 * self.slots + self.f.shape[0]) * B * N * 3 + 9 * B * N
        n += 2 * B * self.eng.S + 2 * self.gsv.shape[0] * self.gsv.shape[1]
        n += 2 * self.gsb.shape[0] * self.gsb.shape[1]
        return int(n * item + 4 * B)

    def zero(self):
        """Every adjoint 0 (before a reverse sweep)."""
        for fld in (self.ax, self.av, self.gf, self.gsp, self.gsv, self.gsb):
            fld.fill(0.0)

    # ---- the engine's state <-> slot 0 and checkpoints ---------------------------------------
    @ti.kernel
    def start(self):
        """Slot 0 = the engine's state."""
        for b, i in ti.ndrange(self.B, self.N):
            self.x[0, b, i] = self.eng.x[b, i]
            self.v[0, b, i] = self.eng.v[b, i]

    @ti.kernel
    def save(self, ck: ti.template(), s: ti.i32):
        """Checkpoint s = the engine's state."""
        for b, i in ti.ndrange(self.B, self.N):
            ck.x[s, b, i] = self.eng.x[b, i]
            ck.v[s, b, i] = self.eng.v[b, i]

    @ti.kernel
    def restore(self, ck: ti.template(), s: ti.i32):
        """The engine's state = checkpoint s."""
        for b, i in ti.ndrange(self.B, self.N):
            self.eng.x[b, i] = ck.x[s, b, i]
            self.eng.v[b, i] = ck.v[s, b, i]

    # ---- the sweep -------------------------------------------------------------------------
    @ti.func
    def state(self, j, b, i):
        """(x, v) of node i of pair b in slot j (the volumetric term's gather)."""
        return self.x[j, b, i], self.v[j, b, i]

    @ti.func
    def _inject(self, b, g):
        """Adjoint of a trace sample (the weighted mean of the nodes): ax += w_n g."""
        for i in range(self.eng.n_nodes[b]):
            w = self.eng.weight[b, i]
            if w != 0:
                self.ax[b, i] = self.ax[b, i] + w * g

    @ti.func
    def _nodes_and_springs(self, b, j, sn, cs, dt, g, floor_z):
        """Adjoint of the node updates and spring forces of the step slot j -> j + 1."""
        nb = self.eng.n_nodes[b]
        for r in range(nb):
            i = nb - 1 - r
            xi = self.x[j, b, i]
            vi = self.v[j, b, i]
            gxi = self.ax[b, i]
            gvi = self.av[b, i]
            gfi = ti.Vector([0.0, 0.0, 0.0])
            npar = self.eng.nodep[b, i]
            if npar[NP_INV_M] > 0:
                fi = ti.Vector([0.0, 0.0, 0.0])
                if ti.static(self.keep_force):
                    fi = self.f[j, b, i]
                gxi, gvi, gfi = self.eng._node_update_adjoint(xi, vi, fi, npar, dt, g,
                                                              floor_z, gxi, gvi)
            self.gf[b, i] = gfi
            for s in range(self.eng.first[b, i], self.eng.first[b, i + 1]):
                n = self.eng.other[b, s]
                q = self.eng.sp[b, s]
                gd, gdv, gr = spring_force_adjoint(xi, vi, self.x[j, b, n], self.v[j, b, n],
                                                   q[0], q[1], q[2] + q[3] * sn + q[4] * cs,
                                                   gfi - self.gf[b, n])
                gxi -= gd
                gvi -= gdv
                self.ax[b, n] = self.ax[b, n] + gd
                self.av[b, n] = self.av[b, n] + gdv
                self.gsp[b, s] = self.gsp[b, s] + gr * ti.Vector([sn, cs])
            self.ax[b, i] = gxi
            self.av[b, i] = gvi

    @ti.func
    def _contacts(self, b, j, sn, cs):
        """Adjoint of the self-collision forces of the step slot j -> j + 1 (gf complete)."""
        for c in range(self.eng.n_cand[b]):
            uv = self.eng.cand[b, c]
            n1, n2 = self.eng.sv_corner[b, uv[0]], self.eng.sv_corner[b, uv[1]]
            c1 = ti.Vector([0.0, 0.0, 0.0])
            w1 = ti.Vector([0.0, 0.0, 0.0])
            c2 = ti.Vector([0.0, 0.0, 0.0])
            w2 = ti.Vector([0.0, 0.0, 0.0])
            for k in ti.static(range(8)):
                c1 += self.x[j, b, n1[k]]
                w1 += self.v[j, b, n1[k]]
                c2 += self.x[j, b, n2[k]]
                w2 += self.v[j, b, n2[k]]
            q1, q2 = self.eng.sv_act[b, uv[0]], self.eng.sv_act[b, uv[1]]
            s1 = 1.0 + q1[0] * sn + q1[1] * cs
            s2 = 1.0 + q2[0] * sn + q2[1] * cs
            touch, _ = self.eng._contact_force(c1 / 8, c2 / 8, w1 / 8, w2 / 8, s1, s2)
            if touch:
                gv = ti.Vector([0.0, 0.0, 0.0])        # d loss / d (force on voxel 2's corners)
                for k in ti.static(range(8)):
                    gv += self.gf[b, n2[k]] - self.gf[b, n1[k]]
                gd, gw, gs = self.eng._contact_force_adjoint(c1 / 8, c2 / 8, w1 / 8, w2 / 8,
                                                             s1, s2, gv)
                for k in ti.static(range(8)):
                    self.ax[b, n1[k]] = self.ax[b, n1[k]] - gd / 8
                    self.ax[b, n2[k]] = self.ax[b, n2[k]] + gd / 8
                    self.av[b, n1[k]] = self.av[b, n1[k]] - gw / 8
                    self.av[b, n2[k]] = self.av[b, n2[k]] + gw / 8
                gq = gs * ti.Vector([sn, cs])
                self.gsv[b, uv[0]] = self.gsv[b, uv[0]] + gq
                self.gsv[b, uv[1]] = self.gsv[b, uv[1]] + gq

    @ti.func
    def _cells(self, b, j, sn, cs):
        """Adjoint of the volumetric forces of the step slot j -> j + 1 (gf complete)."""
        g = ti.static(0.25 / self.eng.L_cell)
        for u in range(self.eng.n_bulk[b]):
            nodes = self.eng.bulk_node[b, u]
            q = self.eng.bulk_p[b, u]
            f0, f1, f2, d0, d1, d2 = cell_gradient(self, j, b, nodes, g)
            h0 = ti.Vector([0.0, 0.0, 0.0])    # columns of sum_c gf_c (x) grad N_c
            h1 = ti.Vector([0.0, 0.0, 0.0])
            h2 = ti.Vector([0.0, 0.0, 0.0])
            for c in ti.static(range(8)):
                gfc = self.gf[b, nodes[c]]
                h0 += SIGNS[c][0] * gfc
                h1 += SIGNS[c][1] * gfc
                h2 += SIGNS[c][2] * gfc
            s1 = 1.0 + q[2] * sn + q[3] * cs
            g0, g1, g2, e0, e1, e2, gjr = cell_pressure_adjoint(
                f0, f1, f2, d0, d1, d2, q[0], q[1], s1 * s1 * s1, h0 * g, h1 * g, h2 * g)
            for c in ti.static(range(8)):
                n = nodes[c]
                self.ax[b, n] = self.ax[b, n] + g * (SIGNS[c][0] * g0 + SIGNS[c][1] * g1 +
                                                     SIGNS[c][2] * g2)
                self.av[b, n] = self.av[b, n] + g * (SIGNS[c][0] * e0 + SIGNS[c][1] * e1 +
                                                     SIGNS[c][2] * e2)
            self.gsb[b, u] = self.gsb[b, u] + 3.0 * s1 * s1 * gjr * ti.Vector([sn, cs])

    @ti.kernel
    def sweep(self, n0: ti.i32, lo: ti.i32, hi: ti.i32, dt: float, settle: float,
              omega: float, g: float, floor_z: float,
              gtr: ti.types.ndarray(), has: ti.types.ndarray()):
        """Adjoint of the steps n0 + hi - 1 .. n0 + lo (slot j -> j + 1 for j = hi - 1 .. lo)
        of every live pair; gtr[j, b]: the adjoint of the trace sample taken at slot j, where
        has[j] != 0. On return ax, av hold the adjoint of slot lo."""
        for k in range(self.B * ti.static(self._spread)):
            if k % ti.static(self._spread) != 0:
                continue
            b = k // ti.static(self._spread)
            if self.live[b] == OK:
                for r in range(hi - lo):
                    j = hi - 1 - r
                    if has[j + 1] != 0:
                        self._inject(b, ti.Vector([gtr[j + 1, b, 0], gtr[j + 1, b, 1],
                                                   gtr[j + 1, b, 2]]))
                    sn, cs = drive_phase(n0 + j, dt, settle, omega)
                    self._nodes_and_springs(b, j, sn, cs, dt, g, floor_z)
                    if ti.static(self.collide):
                        self._contacts(b, j, sn, cs)
                    if ti.static(self.bulk):
                        self._cells(b, j, sn, cs)
