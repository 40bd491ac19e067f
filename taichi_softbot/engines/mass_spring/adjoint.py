"""Reverse-mode gradient and forward-mode directional derivative of a mass_spring run.

One model: every kernel here calls the engine's own physics (engine.py: `spring_force`,
`rest_length`, `MassSpringEngine._node_update`, `_contact_force`, `drive_phase`, the
volumetric term's `cell_pressure`) or its derivative written beside it
(`spring_force_adjoint` in spring_pass.py, `_node_update_adjoint`, `_contact_force_adjoint`,
`cell_pressure_adjoint` in volumetric.py).

* `MassSpringAdjoint` (the registered gradient): the forward pass is the engine's own run,
  recording every step's state x, v (and node forces when the floor is on) into time slots;
  the reverse sweep (reverse_sweep.py, `LatticeReverse`) is the hand-written adjoint of a
  whole segment in one kernel, one serial task per pair, nodes in the reverse of the engine's
  order, each spring's adjoint computed once in registers and scattered without atomics.
* `GeneratedMassSpringAdjoint`: the same gradient from Taichi's generated adjoints
  (kernel.grad) of the split step (lattice_step.py: `contact_pass`, `cell_pass`,
  `spring_pass`, `node_pass`), step by step on slots with adjoints; the reference the
  hand-written sweep is tested against (tests/test_mass_spring_adjoint.py).
* `MassSpringJVP`: forward mode (ti.ad.FwdMode) through the split step.

Memory: segment checkpointing by the shared driver (engines/adjoint.py). A run whose slots
fit in ALL_STEPS_BYTES is one segment filled by the forward run itself; longer runs save the
engine's state at the start of every K-step segment (K = ceil(sqrt(steps))) and recompute
each segment from it (`_advance_record`) before its reverse sweep.

Piecewise parts are held at the branch the run took: floor contact and stick/slip, the sign of
the quadratic drag, contact on/off, the self-collision candidate lists (built at rest).
"""

import math

import numpy as np
import taichi as ti

from ..adjoint import SegmentedAdjoint
from ..base import NONFINITE, OK, BatchInput, flag_nonfinite, nan_after_failure, sample_times
from .cell_pass import cell_pass
from .contact_pass import contact_pass
from .engine import N_NODE_PARAMS, MassSpringEngine
from .lattice import _voxel_springs, cell_size, spring_constants, spring_modulus
from .joins import check_joins, extra_node_capacity
from .lattice_step import LatticeAD
from .node_pass import node_pass
from .reverse_sweep import LatticeReverse
from .spring_pass import spring_pass

ALL_STEPS_BYTES = 256 * 2 ** 20   # one segment (no recomputation) when its slots fit in this
JVP_CHUNK = 1024                  # steps per drive table of the forward-mode pass


# ---- phases <-> the drive terms of the kernels ------------------------------------------------
def _cells(batch: BatchInput, preset) -> BatchInput:
    """The batch on its sub-cell canvas (nodes_per_edge cells per voxel edge; phases and
    material values repeated), its material values resolved."""
    n = int(preset.nodes_per_edge)
    props = batch.voxel_properties(preset)
    if n == 1:
        return BatchInput(batch.materials, batch.fixed, batch.phases, batch.free_end, props)
    rep = lambda a: np.repeat(np.repeat(np.repeat(a, n, 1), n, 2), n, 3)  # noqa: E731
    return BatchInput(materials=rep(batch.materials), fixed=rep(batch.fixed),
                      phases=rep(batch.phases), free_end=rep(batch.free_end) / n ** 3,
                      properties=props.map(rep))


def _pool(a: np.ndarray, n: int) -> np.ndarray:
    """[B, n nx, n ny, n nz] per cell -> [B, nx, ny, nz] summed over each voxel's cells."""
    if n == 1:
        return a
    B, X, Y, Z = a.shape
    return a.reshape(B, X // n, n, Y // n, n, Z // n, n).sum(axis=(2, 4, 6))


def _drive_map(lat, batch: BatchInput, preset, b: int, body_diagonals: bool):
    """Pair b's cells [V, 3], their signed drive strains a_v (0: passive), and for every
    local spring of a cell (spring index into the lattice's list, -1 where it has none;
    weight l0 k_v / k): l0 A of a spring is sum_v weight a_v cos(2 pi phi_v) over its cells
    (l0 B: sin), so d (l0 A) / d (a_v cos 2 pi phi_v) = weight. `lat` is the pair's lattice,
    `batch` the batch on the cell canvas with its properties (`_cells`)."""
    vox = lat.cells
    E_v = batch.properties.youngs_modulus[b][tuple(vox.T)]
    nu_v = batch.properties.poisson_ratio[b][tuple(vox.T)]
    amp_v = batch.properties.amplitude[b][tuple(vox.T)]
    kvals = spring_constants(spring_modulus(E_v, nu_v, bool(preset.volumetric_stiffness)),
                             cell_size(preset), body_diagonals)
    local, _ = _voxel_springs(body_diagonals)
    terms = []
    for q, (_, _, kind) in enumerate(local):
        s = lat.voxel_spring[:, q]
        ok = s >= 0
        sk = np.where(ok, s, 0)
        w = np.where(ok, lat.l0[sk] * kvals[kind] / lat.k[sk], 0.0) if len(lat.k) else \
            np.zeros(len(s))
        terms.append((sk, w))
    return vox, amp_v, terms


def _surface_index(vox, batch, sv_node, n_surf, b):
    """Index into pair b's voxel list of every surface voxel (its lowest corner sv_node)."""
    nx, ny, nz = batch.canvas
    index = -np.ones((nx, ny, nz), dtype=np.int64)
    index[tuple(vox.T)] = np.arange(len(vox))
    return index[np.unravel_index(sv_node[b, :n_surf[b]], (nx + 1, ny + 1, nz + 1))]


def phase_grad(lats, batch: BatchInput, preset, g_drv, g_act=None, sv_node=None, n_surf=None,
               body_diagonals=False, g_bulk=None) -> np.ndarray:
    """d loss / d phase [B, nx, ny, nz] (per cycle) from the adjoints of the springs' drive
    terms g_drv [B, S, 2] (in each lattice's spring order), of the contact drive scales
    g_act [B, U, 2] (a surface voxel's (a cos 2 pi phi, a sin 2 pi phi)) and of the
    volumetric cells' drive g_bulk [B, Cb, 2] (the same of a cell); 0 on passive and empty
    cells. With nodes_per_edge n > 1 a voxel's phase drives its n^3 cells: their
    derivatives add up."""
    n_sub = int(preset.nodes_per_edge)
    batch = _cells(batch, preset)
    out = np.zeros((batch.batch_size,) + tuple(batch.canvas))
    two_pi = 2.0 * np.pi
    for b in range(batch.batch_size):
        vox, amp, terms = _drive_map(lats[b], batch, preset, b, body_diagonals)
        if len(vox) == 0:
            continue
        gc = np.zeros(len(vox))                 # d loss / d (a cos 2 pi phi_v)
        gs = np.zeros(len(vox))                 # d loss / d (a sin 2 pi phi_v)
        for spring, w in terms:
            gc += w * g_drv[b, spring, 0]
            gs += w * g_drv[b, spring, 1]
        if g_act is not None and n_surf[b] > 0:
            m = _surface_index(vox, batch, sv_node, n_surf, b)
            np.add.at(gc, m, g_act[b, :n_surf[b], 0])
            np.add.at(gs, m, g_act[b, :n_surf[b], 1])
        if g_bulk is not None:
            cells = lats[b].bulk_cell
            np.add.at(gc, cells, g_bulk[b, :len(cells), 0])
            np.add.at(gs, cells, g_bulk[b, :len(cells), 1])
        phi = batch.phases[b][tuple(vox.T)]
        dphi = two_pi * amp * (-np.sin(two_pi * phi) * gc + np.cos(two_pi * phi) * gs)
        out[b][tuple(vox.T)] = np.where(amp != 0, dphi, 0.0)
    return _pool(out, n_sub)


def phase_tangent(lats, S: int, batch: BatchInput, preset, direction, sv_node=None,
                  n_surf=None, body_diagonals=False, Cb: int = 1):
    """The forward map of `phase_grad`: a phase direction [B, nx, ny, nz] (cycles) -> the
    tangents of the springs' drive terms [B, S, 2], of the contact drive scales [B, U, 2]
    and of the volumetric cells' drive [B, Cb, 2]."""
    n_sub = int(preset.nodes_per_edge)
    batch = _cells(batch, preset)
    if n_sub > 1:
        direction = np.repeat(np.repeat(np.repeat(direction, n_sub, 1), n_sub, 2), n_sub, 3)
    B = batch.batch_size
    t_drv = np.zeros((B, S, 2))
    t_act = None if sv_node is None else np.zeros(sv_node.shape + (2,))
    t_bulk = np.zeros((B, Cb, 2))
    two_pi = 2.0 * np.pi
    for b in range(B):
        vox, amp, terms = _drive_map(lats[b], batch, preset, b, body_diagonals)
        if len(vox) == 0:
            continue
        phi = batch.phases[b][tuple(vox.T)]
        dp = np.where(amp != 0, direction[b][tuple(vox.T)], 0.0)
        tc = -two_pi * amp * np.sin(two_pi * phi) * dp       # tangent of a cos 2 pi phi
        ts = two_pi * amp * np.cos(two_pi * phi) * dp        # tangent of a sin 2 pi phi
        for spring, w in terms:
            np.add.at(t_drv[b, :, 0], spring, w * tc)
            np.add.at(t_drv[b, :, 1], spring, w * ts)
        if t_act is not None and n_surf[b] > 0:
            m = _surface_index(vox, batch, sv_node, n_surf, b)
            t_act[b, :n_surf[b], 0] = tc[m]
            t_act[b, :n_surf[b], 1] = ts[m]
        cells = lats[b].bulk_cell
        if len(cells):
            t_bulk[b, :len(cells), 0] = tc[cells]
            t_bulk[b, :len(cells), 1] = ts[cells]
    return t_drv, t_act, t_bulk


# ---- runners --------------------------------------------------------------------------------
class _Runner:
    """What the reverse- and forward-mode runners share: the engine (packing, rest state,
    weights, contact lists; for the gradient also the recomputation), the step's constants."""

    def _make(self, preset, batch_size: int, canvas, slots: int, tab: int, grad: bool,
              dual: bool):
        self.eng = MassSpringEngine(preset, batch_size, tuple(canvas), record_force=grad)
        self.ad = LatticeAD(self.eng, slots, tab, grad=grad, dual=dual)

    def _load(self, batch):
        """Pack the batch (engine at rest, every pair live) and load the kernels' tables
        (`_load_tables`); returns dt, the steps, the sample steps and the lattices."""
        e, p = self.eng, self.preset
        dt = e.time_step(batch)
        steps, samples = sample_times(dt, p.total_time, p.sample_interval, start=p.settle_time)
        e.dt = dt
        lats = e._pack(batch)
        e.n_done = 0
        self._load_tables(lats)
        return dt, steps, samples, lats

    def _load_tables(self, lats):
        """The AD fields' spring list and node parameters; every pair live."""
        self.ad.load(lats, self.preset)
        self.ad.status.fill(OK)
        self.ad.fail_step.fill(-1)

    def _args(self, dt):
        p = self.preset
        return (dt, p.gravity, (p.runaway_limit * p.voxel_size) ** 2, p.floor_height)

    def _drive_table(self, n0, count, dt):
        p = self.preset
        self.ad.drive_table(n0, count, dt, p.settle_time, 2 * math.pi / p.actuation_period)

    def _contact_lists(self):
        if not self.eng._collide:
            return None, None
        return self.eng.sv_node.to_numpy(), self.eng.n_surf.to_numpy()

    @staticmethod
    def _nan_after_failure(trace, samples, status, fstep):
        return nan_after_failure(trace, samples, status, fstep)


class _Segments(_Runner, SegmentedAdjoint):
    """The checkpointed gradient of a mass_spring run, whatever computes the reverse step: the
    forward pass is the engine's own run (into the slots `self.st` when the run is one
    segment), each segment's recomputation the engine's recording run `_advance_record`."""

    inject_before_sweep = True

    def slot_values(self) -> int:
        """Numbers kept per node in each time slot: x, v, f and their adjoints."""
        return 18

    def fits_whole_run(self, batch_size, canvas, steps):
        n = int(self.preset.nodes_per_edge)
        nx, ny, nz = canvas
        cells = (n * nx, n * ny, n * nz)
        N = (n * nx + 1) * (n * ny + 1) * (n * nz + 1) + extra_node_capacity(
            cells, check_joins(self.preset.joins))
        item = 8 if self.preset.precision == "f64" else 4
        slot = batch_size * N * self.slot_values() * item
        return (steps + 1) * slot <= ALL_STEPS_BYTES

    def checkpoint_spec(self):
        vec3 = ti.types.vector(3, float)
        shape = (self.eng.batch_size, self.eng.N)
        return [("x", vec3, shape), ("v", vec3, shape)]

    def field_bytes(self) -> int:
        """Bytes held in Taichi fields for this gradient: the engine's (set-up, state, contact
        lists), the state slots and adjoints (and the GeneratedMassSpringAdjoint's spring
        table), the checkpoints."""
        e = self.eng
        item = 8 if self.preset.precision == "f64" else 4
        B, N, S = e.batch_size, e.N, e.S
        real = B * N * (5 * 3 + N_NODE_PARAMS + 2) + B * S * 5 + 9 * B
        real += e.sv_act.shape[1] * B * 9 + e.bulk_p.shape[1] * B * 4
        ints = B * (N + 1 + S + e.sv_node.shape[1] + 2 * e.cand.shape[1] + 5 +
                    8 * e.bulk_node.shape[1])
        n = real * item + ints * 4 + self.st.field_bytes()
        if self.ckpt is not None:
            n += self.ckpt.count * B * N * 6 * item
        return int(n)

    def sweep_steps(self) -> int:
        """Steps simulated per pair by one value_and_grad (for step budgets): the forward run,
        the recomputation of every segment when checkpointed, and the reverse sweep."""
        return (3 if self.n_seg > 1 else 2) * int(self.steps)

    def _fill(self, n0, m, sample_at=(), trace=None):
        """The engine's steps n0 .. n0 + m - 1 from its current state into slots 1 .. m (and,
        when recorded, their forces into f[0 .. m-1]), stopping at the given sample steps for
        the trace."""
        e, st = self.eng, self.st
        stops = sorted({n for n in sample_at if n0 < n <= n0 + m} | {n0 + m})
        done = n0
        for n in stops:
            e._advance_record(done, done - n0, n - done, st.x, st.v, st.f, *self.engine_args)
            done = n
            if trace is not None and n in sample_at:
                trace[:, sample_at[n], 1:] = e.trace_now.to_numpy()
        e.n_done = n0 + m

    # ---- forward: the engine (one segment: straight into the slots) ----------------------
    def begin(self, batch):
        p = self.preset
        dt, steps, samples, self.lats = self._load(batch)
        assert steps == self.steps, (steps, self.steps)
        self.dt = dt
        self.args = self._args(dt)
        self.engine_args = (dt, p.settle_time, 2 * math.pi / p.actuation_period, p.gravity,
                            self.args[2], p.floor_height)
        self.n_run = samples[-1]            # the steps after the last sample change nothing
        return dt, samples, self.n_run

    def forward_fills_slots(self):
        return self.n_run <= self.K

    def save(self, c):
        self.st.save(self.ckpt, c)

    def load(self, c):
        self.st.restore(self.ckpt, c)
        self.eng.status.from_numpy(self.live)

    def forward(self, n0, m, sample_at, trace):
        e = self.eng
        if self.forward_fills_slots():
            self.st.start()
            self._fill(n0, m, sample_at, trace)
            return
        for n in sorted({n for n in sample_at if n0 < n <= n0 + m} | {n0 + m}):
            e.advance(n - e.n_done)
            if n in sample_at:
                trace[:, sample_at[n], 1:] = e.trace_now.to_numpy()

    def finish_forward(self, trace, samples):
        e = self.eng
        status = e.status.to_numpy().astype(np.int64)
        trace = self._nan_after_failure(trace, samples, status, e.fail_step.to_numpy())
        return trace, status

    def replay(self, n0, m):
        self.st.start()
        self._fill(n0, m)

    def _fp(self):
        return np.float32 if self.preset.precision == "f32" else np.float64


class MassSpringAdjoint(_Segments):
    """Fitness and d fitness / d phase of B pairs of one canvas under one mass_spring preset,
    through the shared checkpointed driver (engines/adjoint.py), with the hand-written reverse
    sweep (reverse_sweep.py: the adjoint of a whole segment in one kernel, one serial task per
    pair). Its slots hold x and v (and the node forces with the floor): no adjoint per slot."""

    def slot_values(self) -> int:
        """x, v (and the node force, which the floor's adjoint needs)."""
        return 9 if self.preset.floor else 6

    def build(self, batch_size, canvas):
        self.eng = MassSpringEngine(self.preset, batch_size, tuple(canvas),
                                    record_force=bool(self.preset.floor))
        self.st = LatticeReverse(self.eng, self.K + 1)
        B = self.eng.batch_size
        self._gtr = np.zeros((self.K + 1, B, 3), dtype=np.float64)
        self._has = np.zeros(self.K + 1, dtype=np.int32)

    def _load_tables(self, lats):
        """Nothing beyond the engine's own spring list (its gsp adjoints are per spring)."""

    def begin_reverse(self, ok):
        self.live = np.where(ok, OK, NONFINITE).astype(np.int32)   # failed pairs are skipped
        self.st.live.from_numpy(self.live)
        self.st.zero()

    def carry(self, m):
        """Nothing to move: the running adjoint of slot 0 is that of the previous segment's
        last slot."""

    def inject(self, j, g):
        self._gtr[j] = g
        self._has[j] = 1

    def _sweep(self, n0, lo, hi):
        p = self.preset
        self.st.sweep(n0, lo, hi, self.dt, p.settle_time, 2 * math.pi / p.actuation_period,
                      p.gravity, p.floor_height,
                      self._gtr.astype(self._fp(), copy=False), self._has)
        self._gtr[lo + 1:hi + 1] = 0.0
        self._has[lo + 1:hi + 1] = 0

    def sweep(self, n0, m):
        self._sweep(n0, 0, m)

    def step_grad(self, n, j):
        self._sweep(n - j, j, j + 1)

    def phase_grad(self, batch):
        e, st = self.eng, self.st
        sv, nsurf = self._contact_lists()
        g_act = st.gsv.to_numpy() if e._collide else None
        g_bulk = st.gsb.to_numpy() if e._bulk else None
        return phase_grad(self.lats, batch, self.preset, st.gsp.to_numpy(), g_act, sv, nsurf,
                          e.body_diagonals, g_bulk)


class GeneratedMassSpringAdjoint(_Segments):
    """The same gradient with Taichi's generated adjoints (kernel.grad) of the split step's
    kernels (lattice_step.py: node_pass, spring_pass, contact_pass), step by step on slots
    with adjoints: the reference the hand-written sweep is tested against."""

    def build(self, batch_size, canvas):
        self._make(self.preset, batch_size, canvas, self.K + 1, self.K, grad=True, dual=False)
        self.st = self.ad

    def begin_reverse(self, ok):
        ad = self.ad
        self.live = np.where(ok, OK, NONFINITE).astype(np.int32)   # failed pairs are skipped
        ad.status.from_numpy(self.live)
        for fld in (ad.x, ad.v, ad.f, ad.drv, ad.sv_act, ad.bulk_q):
            fld.grad.fill(0.0)

    def begin_segment(self, n0, m):
        self._drive_table(n0, m, self.dt)

    def carry(self, m):
        self.ad.carry_grad(0, m)

    def inject(self, j, g):
        self.ad.inject(j, np.ascontiguousarray(g, dtype=self._fp()))

    def step_grad(self, n, j):
        """The adjoint of step n (slot j -> j + 1): node update, then springs, volumetric term
        and contacts."""
        ad = self.ad
        node_pass.grad(ad, j, j + 1, n, *self.args, False)
        spring_pass.grad(ad, j, j)
        if ad.bulk:
            cell_pass.grad(ad, j, j)
        if ad.collide:
            contact_pass.grad(ad, j, j)

    def phase_grad(self, batch):
        e, ad = self.eng, self.ad
        sv, nsurf = self._contact_lists()
        g_act = ad.sv_act.grad.to_numpy() if ad.collide else None
        g_bulk = ad.bulk_q.grad.to_numpy() if ad.bulk else None
        return phase_grad(self.lats, batch, self.preset, ad.drv.grad.to_numpy(), g_act, sv,
                          nsurf, e.body_diagonals, g_bulk)


class MassSpringJVP(_Runner):
    """Fitness and its directional derivative along a phase direction, by Taichi's forward
    mode (ti.ad.FwdMode) through the split step (contacts, volumetric term, springs, nodes):
    one pass, two state slots (memory independent of the run's length)."""

    def __init__(self, preset, batch_size: int, canvas, steps: int):
        self.preset = preset
        self.steps = steps
        self._make(preset, batch_size, canvas, 2, min(JVP_CHUNK, steps), grad=False, dual=True)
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
        dt, steps, samples, lats = self._load(batch)
        assert steps == self.steps, (steps, self.steps)
        args = self._args(dt)
        n_run = samples[-1]
        sample_at = {n: k for k, n in enumerate(samples)}
        tr = self._trace_field(len(samples))
        sv, nsurf = self._contact_lists()
        t_drv, t_act, t_bulk = phase_tangent(lats, ad.S, batch, p,
                                             np.asarray(direction, np.float64), sv, nsurf,
                                             e.body_diagonals, ad.Cb)
        # tangents zero but for the drive terms', set outside forward mode (Taichi's own copy
        # kernels cannot run inside it)
        fp = np.float32 if p.precision == "f32" else np.float64
        for fld in (ad.x, ad.v, ad.f, tr):
            fld.dual.fill(0.0)
        tr.fill(0.0)
        ad.drv.dual.from_numpy(t_drv.astype(fp))
        ad.sv_act.dual.from_numpy((t_act if t_act is not None
                                   else np.zeros(ad.sv_act.shape + (2,))).astype(fp))
        ad.bulk_q.dual.from_numpy(t_bulk.astype(fp))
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
