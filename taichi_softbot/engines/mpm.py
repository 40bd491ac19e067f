"""MLS-MPM continuum engine (`mpm`, and `mpm_fluid` with the actuator immersed in a fluid).

Each filled voxel is sampled by particles of a neo-Hookean solid with the preset's E, Poisson's
ratio and density; active voxels swell and shrink by a multiplicative eigenstretch
F_elastic = F / s(t), s(t) = 1 + a sin(2 pi (t'/T + phi)) (the lattice's drive law). One step is
three short kernels: particle-to-grid (P2G), grid update, grid-to-particle (G2P), with quadratic
B-splines and APIC transfers (moving least squares form). B pairs share the fields: a batch index
on every particle and grid node. Physics, options and validation: docs/engine-mpm.md.

Engine options (keyword arguments, or a dict `engine_options` on the preset if it has one):
particles_per_axis (2: 8 particles per voxel), grid_per_voxel (2: dx = L / 2), cfl (0.3),
margin (free grid space in voxels around the canvas, None: automatic), fluid (False),
fluid_margin (2 voxels), fluid_ppa (1), fluid_sound_speed (None: the solid's p-wave speed),
tape_steps (0; > 0 keeps that many steps of particle state for ti.ad.Tape).
"""

import math

import numpy as np
import taichi as ti

from ..errors import SimulationError
from ..materials import material
from . import ENGINES
from .base import NONFINITE, OK, RUNAWAY, BatchInput, SteppedEngine, pair_loop_spread
from .mpm_fluid import TAIT_GAMMA, bulk_modulus, fluid_particles, viscous_dt_limit

# per-particle material record: mu, lambda (solid) or mu_f, K (fluid); kind; drag rate 1/s
PM_MU, PM_LAM, PM_KIND, PM_DRAG = 0, 1, 2, 3
SOLID, FLUID = 0, 1
WALL = 3   # fluid mode: grid nodes this close to a side or the bottom are free-slip walls

DEFAULT_OPTIONS = dict(particles_per_axis=2, grid_per_voxel=2, cfl=0.3, margin=None,
                       fluid=False, fluid_margin=2, fluid_ppa=1, fluid_sound_speed=None,
                       tape_steps=0)


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lame constants (mu, lambda) of Young's modulus E and Poisson's ratio nu."""
    return E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))


def material_values(mid: int, preset) -> tuple[float, float, float]:
    """(E, nu, rho) of a material id: the material table's overrides, else the preset's."""
    m = material(int(mid))
    E = m.youngs_modulus if m.youngs_modulus is not None else preset.youngs_modulus
    nu = m.poisson_ratio if m.poisson_ratio is not None else preset.poisson_ratio
    rho = m.density if m.density is not None else preset.density
    return E, nu, rho


def exposed_faces(filled: np.ndarray) -> np.ndarray:
    """Number of faces of each voxel without a filled neighbour (canvas edge counts as empty)."""
    pad = np.pad(filled, 1)
    n = np.zeros(filled.shape, dtype=np.int64)
    core = tuple(slice(1, -1) for _ in range(3))
    for a in range(3):
        for s in (-1, 1):
            n += ~np.roll(pad, s, axis=a)[core]
    return np.where(filled, n, 0)


@ENGINES.register("mpm")
@ti.data_oriented
class MPMEngine(SteppedEngine):
    """B particle sets and B background grids of one canvas in one set of Taichi fields."""

    name = "mpm"
    option_defaults: dict = {}

    def __init__(self, preset, batch_size: int, canvas, **options):
        super().__init__(preset, batch_size, canvas)
        opts = dict(DEFAULT_OPTIONS)
        opts.update(self.option_defaults)
        opts.update(getattr(preset, "engine_options", None) or {})
        opts.update(options)
        unknown = sorted(set(opts) - set(DEFAULT_OPTIONS))
        if unknown:
            raise SimulationError(f"engine mpm: unknown option(s) {', '.join(unknown)}; known: "
                                  f"{', '.join(DEFAULT_OPTIONS)}")
        for k in ("particles_per_axis", "grid_per_voxel", "fluid_ppa", "fluid_margin"):
            if not (isinstance(opts[k], int) and opts[k] >= 1):
                raise SimulationError(f"engine mpm: option {k} must be an integer >= 1, "
                                      f"got {opts[k]!r}")
        if not (0 < float(opts["cfl"]) <= 1):
            raise SimulationError(f"engine mpm: option cfl must be in (0, 1], got {opts['cfl']!r}")
        self.opts = opts
        p = preset
        self.fluid = bool(opts["fluid"])
        if self.fluid and p.viscosity <= 0:
            raise SimulationError("engine mpm: option fluid needs preset viscosity > 0")
        nx, ny, nz = canvas
        L = p.voxel_size
        r = opts["grid_per_voxel"]
        self.dx = L / r
        a = p.actuation_amplitude
        # grid extent per axis, in voxels below 0 (lo) and above 0 (hi) of the canvas
        if self.fluid:
            fm = opts["fluid_margin"]
            w = math.ceil(WALL / r)
            lo = [fm + w] * 3
            hi = [n + fm + w for n in canvas]
            hi[2] += fm + math.ceil(nz * a) + 1           # head room for the free surface
        else:
            M = opts["margin"]
            if M is None:
                M = max(2, math.ceil(0.4 * max(canvas)))
            lo = [2, M, M]
            hi = [math.ceil(nx * (1 + a)) + 2] + [math.ceil(n * (1 + a)) + M for n in (ny, nz)]
        self.grid_lo, self.grid_hi = lo, hi
        self.origin = tuple(-lo[k] * L for k in range(3))
        self.G = tuple(r * (lo[k] + hi[k]) + 1 for k in range(3))
        ppa = opts["particles_per_axis"]
        self.ppv = ppa ** 3
        self.n_solid_max = nx * ny * nz * self.ppv
        self.n_fluid_max = 0
        if self.fluid:
            fp = opts["fluid_ppa"]
            # the tank's cells bound its fluid particles
            self.n_fluid_max = int(np.prod([r * (canvas[k] + 2 * fm) for k in range(3)])) * fp ** 3
            self.tank_lo = tuple(-fm * L for _ in range(3))
            self.tank_hi = tuple((canvas[k] + fm) * L for k in range(3))
        self.P = self.n_solid_max + self.n_fluid_max
        self.tape_steps = int(opts["tape_steps"])
        self.NF = self.tape_steps + 1 if self.tape_steps > 0 else 2
        ad = self.tape_steps > 0
        B, P, NF = batch_size, self.P, self.NF
        # particle state, indexed [pair, frame, particle]; frames alternate (or, for the tape,
        # step n reads frame n and writes frame n + 1, so nothing read is overwritten)
        self.x = ti.Vector.field(3, float, shape=(B, NF, P), needs_grad=ad)
        self.v = ti.Vector.field(3, float, shape=(B, NF, P), needs_grad=ad)
        self.C = ti.Matrix.field(3, 3, float, shape=(B, NF, P), needs_grad=ad)
        self.F = ti.Matrix.field(3, 3, float, shape=(B, NF, P), needs_grad=ad)
        # per-particle constants
        self.x0 = ti.Vector.field(3, float, shape=(B, P))
        self.pm = ti.field(float, shape=(B, P))                      # mass, kg
        self.pvol = ti.field(float, shape=(B, P))                    # rest volume, m^3
        self.pmat = ti.Vector.field(4, float, shape=(B, P))          # PM_* record
        self.pact = ti.Vector.field(2, float, shape=(B, P), needs_grad=ad)  # a cos, a sin 2 pi phi
        self.pw = ti.field(float, shape=(B, P))                      # trace weight
        self.n_p = ti.field(ti.i32, shape=B)
        # grid, indexed [pair, i, j, k]; node (i, j, k) at origin + dx (i, j, k)
        gshape = (B,) + self.G
        self.gm = ti.field(float, shape=gshape, needs_grad=ad)       # mass
        self.gmv = ti.Vector.field(3, float, shape=gshape, needs_grad=ad)  # momentum
        self.gdrag = ti.field(float, shape=gshape, needs_grad=ad)    # sum of mass x drag rate
        self.gv = ti.Vector.field(3, float, shape=gshape, needs_grad=ad)   # updated velocity
        self.gfix = ti.field(ti.i8, shape=gshape)                    # 1: clamped node
        self.bbox = ti.Vector.field(6, ti.i32, shape=B)              # touched nodes [lo, hi)
        self.status = ti.field(ti.i32, shape=B)
        self.fail_step = ti.field(ti.i32, shape=B)
        self.trace_now = ti.Vector.field(3, float, shape=B)
        self.loss = ti.field(float, shape=(), needs_grad=ad)
        self._ad = ad
        self._spread = pair_loop_spread()   # see base.pair_loop_spread
        self._floor = bool(p.floor)
        self.dt = None
        self.n_done = 0
        if ad:
            self._tape_step = self._make_tape_step()

    # -- set-up ------------------------------------------------------------------------------
    def wave_speed(self, batch: BatchInput) -> float:
        """Largest p-wave speed sqrt((lambda + 2 mu) / rho) of the batch's materials, m/s."""
        present = [int(m) for m in np.unique(batch.materials) if m != 0]
        c = 0.0
        for mid in present:
            E, nu, rho = material_values(mid, self.preset)
            mu, lam = lame(E, nu)
            c = max(c, math.sqrt((lam + 2 * mu) / rho))
        return c

    def fluid_constants(self, batch: BatchInput) -> tuple[float, float, float]:
        """(density, sound speed, Tait bulk modulus K) of the fluid."""
        p = self.preset
        rho_f = p.fluid_density if p.fluid_density > 0 else p.density
        c_f = self.opts["fluid_sound_speed"] or self.wave_speed(batch)
        return rho_f, c_f, bulk_modulus(rho_f, c_f)

    def time_step(self, batch: BatchInput) -> float:
        p = self.preset
        if p.dt is not None:
            return float(p.dt)
        c = self.wave_speed(batch)
        dt = self.opts["cfl"] * self.dx / c
        if self.fluid:
            rho_f, c_f, _ = self.fluid_constants(batch)
            dt = min(dt, self.opts["cfl"] * self.dx / c_f,
                     viscous_dt_limit(rho_f, p.viscosity, self.dx))
        return dt

    def _particles(self, b: int, batch: BatchInput) -> dict:
        """Numpy particle arrays of pair b (solid first, then fluid)."""
        p = self.preset
        L = p.voxel_size
        mats = batch.materials[b]
        filled = mats != 0
        vox = np.argwhere(filled)
        ppa = self.opts["particles_per_axis"]
        sub = (np.stack(np.meshgrid(*[np.arange(ppa)] * 3, indexing="ij"), -1).reshape(-1, 3)
               + 0.5) / ppa
        X = ((vox[:, None, :] + sub[None]) * L).reshape(-1, 3)
        ids = mats[filled]
        tab = {int(m): material_values(int(m), p) for m in np.unique(ids)}
        E = np.array([tab[int(m)][0] for m in ids])
        nu = np.array([tab[int(m)][1] for m in ids])
        rho = np.array([tab[int(m)][2] for m in ids])
        mu, lam = lame(E, nu)
        # drag rate per unit mass (1/s): the lattice's ground dashpot 2 zeta sqrt(m E L) of a
        # voxel over its mass, plus (without the fluid) Stokes drag 3 mu_f / L per exposed area
        m_v = rho * L ** 3
        drag = 2 * p.global_damping * np.sqrt(E / (rho * L * L))
        if not self.fluid:
            drag = drag + 3 * p.viscosity / L * exposed_faces(filled)[filled] * L * L / m_v
        act = np.array([material(int(m)).actuated for m in ids])
        phi = batch.phases[b][filled]
        A = np.where(act, p.actuation_amplitude * np.cos(2 * np.pi * phi), 0.0)
        Bc = np.where(act, p.actuation_amplitude * np.sin(2 * np.pi * phi), 0.0)
        rep = lambda q: np.repeat(q, self.ppv)   # noqa: E731  voxel value -> its particles
        out = dict(x=X, m=rep(m_v / self.ppv), vol=np.full(len(X), L ** 3 / self.ppv),
                   mat=np.stack([rep(mu), rep(lam), np.zeros(len(X)), rep(drag)], 1),
                   act=np.stack([rep(A), rep(Bc)], 1), w=rep(batch.free_end[b][filled] / self.ppv))
        if self.fluid:
            rho_f, _, K = self.fluid_constants(batch)
            fpa = self.opts["fluid_ppa"]
            Xf = fluid_particles(filled, L, self.origin, self.dx, self.tank_lo, self.tank_hi,
                                 fpa, p.floor_height if p.floor else None)
            vf = (self.dx / fpa) ** 3
            nf = len(Xf)
            out["x"] = np.concatenate([X, Xf])
            out["m"] = np.concatenate([out["m"], np.full(nf, rho_f * vf)])
            out["vol"] = np.concatenate([out["vol"], np.full(nf, vf)])
            fmat = np.zeros((nf, 4))
            fmat[:, PM_MU], fmat[:, PM_LAM], fmat[:, PM_KIND] = p.viscosity, K, FLUID
            out["mat"] = np.concatenate([out["mat"], fmat])
            out["act"] = np.concatenate([out["act"], np.zeros((nf, 2))])
            out["w"] = np.concatenate([out["w"], np.zeros(nf)])
        return out

    def _fixed_nodes(self, fixed: np.ndarray) -> np.ndarray:
        """Clamped grid nodes of one pair: nodes in the closed box of any fixed voxel."""
        r = self.opts["grid_per_voxel"]
        idx = [np.arange(self.G[k]) - r * self.grid_lo[k] for k in range(3)]  # in units of dx
        out = np.zeros(self.G, dtype=bool)
        n = fixed.shape
        # voxel k along an axis contains node u (in voxel units) iff k <= u <= k + 1
        cand = []
        for k in range(3):
            u = idx[k]
            cand.append([np.floor(u / r).astype(int), np.ceil(u / r).astype(int) - 1])
        for cx in cand[0]:
            for cy in cand[1]:
                for cz in cand[2]:
                    ok = [(c >= 0) & (c < n[k]) for k, c in enumerate((cx, cy, cz))]
                    sel = np.ix_(np.flatnonzero(ok[0]), np.flatnonzero(ok[1]), np.flatnonzero(ok[2]))
                    out[sel] |= fixed[np.ix_(cx[ok[0]], cy[ok[1]], cz[ok[2]])]
        return out

    def _pack(self, batch: BatchInput):
        B, P = self.batch_size, self.P
        if batch.batch_size != B or tuple(batch.canvas) != tuple(self.canvas):
            raise SimulationError(f"engine sized for {B} pairs of {self.canvas}, got "
                                  f"{batch.batch_size} of {batch.canvas}")
        x = np.zeros((B, P, 3))
        m = np.zeros((B, P))
        vol = np.zeros((B, P))
        mat = np.zeros((B, P, 4))
        act = np.zeros((B, P, 2))
        w = np.zeros((B, P))
        n_p = np.zeros(B, dtype=np.int32)
        gfix = np.zeros((B,) + self.G, dtype=np.int8)
        for b in range(B):
            q = self._particles(b, batch)
            n = len(q["x"])
            if n > P:
                raise SimulationError(f"engine mpm: pair {b} needs {n} particles, room for {P}")
            n_p[b] = n
            x[b, :n], m[b, :n], vol[b, :n] = q["x"], q["m"], q["vol"]
            mat[b, :n], act[b, :n], w[b, :n] = q["mat"], q["act"], q["w"]
            gfix[b] = self._fixed_nodes(batch.fixed[b])
        fp = np.float32 if self.preset.precision == "f32" else np.float64
        self.x0.from_numpy(x.astype(fp))
        self.pm.from_numpy(m.astype(fp))
        self.pvol.from_numpy(vol.astype(fp))
        self.pmat.from_numpy(mat.astype(fp))
        self.pact.from_numpy(act.astype(fp))
        self.pw.from_numpy(w.astype(fp))
        self.n_p.from_numpy(n_p)
        self.gfix.from_numpy(gfix)
        self._reset()
        self._clear_grid()

    def reset(self, batch: BatchInput) -> float:
        """Load a batch at rest (t = 0) for stepping by hand with `advance`; returns dt."""
        self.dt = self.time_step(batch)
        self._pack(batch)
        self.n_done = 0
        self._trace(0)
        return self.dt

    @ti.kernel
    def _reset(self):
        for b, p in self.x0:
            for f in range(self.NF):
                self.x[b, f, p] = self.x0[b, p]
                self.v[b, f, p] = ti.Vector.zero(float, 3)
                self.C[b, f, p] = ti.Matrix.zero(float, 3, 3)
                self.F[b, f, p] = ti.Matrix.identity(float, 3)
        for b in self.status:
            self.status[b] = OK
            self.fail_step[b] = -1

    @ti.kernel
    def _clear_grid(self):
        for I in ti.grouped(self.gm):
            self.gm[I] = 0.0
            self.gmv[I] = ti.Vector.zero(float, 3)
            self.gdrag[I] = 0.0
            if ti.static(self._ad):
                self.gm.grad[I] = 0.0
                self.gmv.grad[I] = ti.Vector.zero(float, 3)
                self.gdrag.grad[I] = 0.0
                self.gv.grad[I] = ti.Vector.zero(float, 3)

    # -- the step: P2G, grid update, G2P ------------------------------------------------------
    @ti.func
    def _is_nonfinite(self, a):
        """NaN/inf test on the bit pattern (immune to fast-math folding of NaN compares); the
        autodiff pass cannot take bit casts, so the tape uses plain compares."""
        out = False
        if ti.static(self._ad):
            out = not (ti.abs(a) < 1e300)
        elif ti.static(ti.lang.impl.get_runtime().default_fp == ti.f64):
            out = (ti.bit_cast(a, ti.u64) & ti.u64(0x7FF0000000000000)) == ti.u64(0x7FF0000000000000)
        else:
            out = (ti.bit_cast(a, ti.u32) & ti.u32(0x7F800000)) == ti.u32(0x7F800000)
        return out

    @ti.func
    def _scatter(self, b, g, val, mass, md):
        """Add to node g of pair b: plain adds (one task per pair, no race) or, for the tape,
        += (the adjoint rules want accumulations)."""
        if ti.static(self._ad):
            self.gmv[b, g[0], g[1], g[2]] += val
            self.gm[b, g[0], g[1], g[2]] += mass
            self.gdrag[b, g[0], g[1], g[2]] += md
        else:
            self.gmv[b, g[0], g[1], g[2]] = self.gmv[b, g[0], g[1], g[2]] + val
            self.gm[b, g[0], g[1], g[2]] = self.gm[b, g[0], g[1], g[2]] + mass
            self.gdrag[b, g[0], g[1], g[2]] = self.gdrag[b, g[0], g[1], g[2]] + md

    @ti.func
    def _stress(self, b, p, f, sn, cs):
        """Kirchhoff stress tau (Pa) of particle p in frame f, drive sin/cos (sn, cs)."""
        q = self.pmat[b, p]
        Fp = self.F[b, f, p]
        Id = ti.Matrix.identity(float, 3)
        tau = ti.Matrix.zero(float, 3, 3)
        if q[PM_KIND] == SOLID:
            # neo-Hookean on F_e = F / s, energy per swollen volume (J_act = s^3):
            # tau = s^3 (mu (F_e F_e^T - I) + lambda ln(J_e) I)
            a = self.pact[b, p]
            s = 1.0 + a[0] * sn + a[1] * cs
            Fe = Fp / s
            Je = Fe.determinant()
            tau = s ** 3 * (q[PM_MU] * (Fe @ Fe.transpose() - Id) + q[PM_LAM] * ti.log(Je) * Id)
        else:
            # Tait pressure p = K (J^-gamma - 1) and viscous stress 2 mu_f dev(D), D = sym(C)
            J = Fp.determinant()
            pr = q[PM_LAM] * (J ** (-TAIT_GAMMA) - 1.0)
            Cp = self.C[b, f, p]
            D = 0.5 * (Cp + Cp.transpose())
            dev = D - D.trace() / 3.0 * Id
            tau = J * (-pr * Id + 2.0 * q[PM_MU] * dev)
        return tau

    @ti.kernel
    def _p2g(self, n: ti.i32, fi: ti.i32, dt: float, settle: float, omega: float):
        # (no statement outside the loops: the autodiff pass wants loops only)
        if ti.static(self._ad):
            # for the tape: one thread per particle, atomic += (the adjoint's own pattern)
            for b, p in self.x0:
                if p < self.n_p[b] and self.status[b] == OK:
                    sn, cs = self._drive(n, dt, settle, omega)
                    self._p2g_particle(b, p, fi, dt, sn, cs)
        else:
            # one task per pair, its particles in order: no atomics, a fixed summation order;
            # it also records the box of touched nodes for the grid update
            for k in range(self.batch_size * ti.static(self._spread)):
                b = k // ti.static(self._spread)
                if k % ti.static(self._spread) == 0 and self.status[b] == OK:
                    sn, cs = self._drive(n, dt, settle, omega)
                    lo = ti.Vector([self.G[0], self.G[1], self.G[2]])
                    hi = ti.Vector([0, 0, 0])
                    for p in range(self.n_p[b]):
                        base = self._p2g_particle(b, p, fi, dt, sn, cs)
                        lo = ti.min(lo, base)
                        hi = ti.max(hi, base)
                    self.bbox[b] = ti.Vector([lo[0], lo[1], lo[2], hi[0] + 3, hi[1] + 3, hi[2] + 3])

    @ti.func
    def _drive(self, n, dt, settle, omega):
        """sin, cos of omega t' at t' = t - settle before step n (the lattice's convention);
        (0, 0), i.e. s = 1, during the settle phase."""
        t = ti.cast(n, float) * dt - settle
        sn, cs = 0.0, 0.0
        if t >= 0:
            sn = ti.sin(omega * t)
            cs = ti.cos(omega * t)
        return sn, cs

    @ti.func
    def _p2g_particle(self, b, p, fi, dt, sn, cs):
        """Scatter particle p's mass, momentum, affine momentum and stress to its 27 nodes."""
        o = ti.Vector(ti.static(self.origin))
        inv_dx, dx = ti.static(1.0 / self.dx, self.dx)
        Xp = (self.x[b, fi, p] - o) * inv_dx
        base = ti.cast(ti.floor(Xp - 0.5), ti.i32)
        fx = Xp - ti.cast(base, float)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        tau = self._stress(b, p, fi, sn, cs)
        mp = self.pm[b, p]
        # MLS-MPM: momentum m v + (m C - dt V0 (4 / dx^2) tau) (x_i - x_p)
        affine = -dt * self.pvol[b, p] * 4.0 * inv_dx * inv_dx * tau + mp * self.C[b, fi, p]
        mv = mp * self.v[b, fi, p]
        md = mp * self.pmat[b, p][PM_DRAG]
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            off = ti.Vector([i, j, k])
            dpos = (ti.cast(off, float) - fx) * dx
            wt = w[i][0] * w[j][1] * w[k][2]
            self._scatter(b, base + off, wt * (mv + affine @ dpos), wt * mp, wt * md)
        return base

    @ti.kernel
    def _grid_update(self, dt: float, g: float, mu_s: float, mu_d: float, floor_z: float):
        if ti.static(self._ad):
            for b, i, j, k in self.gm:
                if self.status[b] == OK:
                    self._grid_node(b, i, j, k, dt, g, mu_s, mu_d, floor_z)
        else:
            # one task per pair over the nodes its particles touched (bbox from P2G)
            for k in range(self.batch_size * ti.static(self._spread)):
                b = k // ti.static(self._spread)
                if k % ti.static(self._spread) == 0 and self.status[b] == OK:
                    bb = self.bbox[b]
                    for i, j, k in ti.ndrange((bb[0], bb[3]), (bb[1], bb[4]), (bb[2], bb[5])):
                        self._grid_node(b, i, j, k, dt, g, mu_s, mu_d, floor_z)

    @ti.func
    def _grid_node(self, b, i, j, k, dt, g, mu_s, mu_d, floor_z):
        """Momentum to velocity, drag, gravity, clamp, floor and walls at one node."""
        oz = ti.static(self.origin[2])
        dx = ti.static(self.dx)
        G = ti.static(self.G)
        m = self.gm[b, i, j, k]
        if m > 0:
            v = self.gmv[b, i, j, k] / m
            # drag (implicit: v / (1 + gamma dt), gamma the mass-weighted particle rate)
            v = v / (1.0 + dt * self.gdrag[b, i, j, k] / m)
            v[2] -= dt * g
            if self.gfix[b, i, j, k] != 0:
                v = ti.Vector.zero(float, 3)
            if ti.static(self._floor):
                if oz + dx * k <= floor_z and v[2] < 0:
                    # Coulomb: the normal velocity is stopped; the tangential one is removed if
                    # |v_t| <= mu_s |v_n| (stick), else reduced by mu_d |v_n|
                    vn = -v[2]
                    v[2] = 0.0
                    vt = ti.Vector([v[0], v[1]])
                    st = vt.norm()
                    scale = 0.0
                    if st > mu_s * vn:
                        scale = 1.0 - mu_d * vn / st
                    v[0] *= scale
                    v[1] *= scale
            if ti.static(self.fluid):
                # free-slip tank walls: sides and bottom (the top is a free surface)
                if i < WALL and v[0] < 0:
                    v[0] = 0.0
                if i > G[0] - 1 - WALL and v[0] > 0:
                    v[0] = 0.0
                if j < WALL and v[1] < 0:
                    v[1] = 0.0
                if j > G[1] - 1 - WALL and v[1] > 0:
                    v[1] = 0.0
                if k < WALL and v[2] < 0:
                    v[2] = 0.0
            self.gv[b, i, j, k] = v
        if ti.static(not self._ad):
            # clear for the next P2G here (each node is one task's): saves a pass
            self.gm[b, i, j, k] = 0.0
            self.gmv[b, i, j, k] = ti.Vector.zero(float, 3)
            self.gdrag[b, i, j, k] = 0.0

    @ti.kernel
    def _g2p(self, n: ti.i32, fi: ti.i32, fo: ti.i32, dt: float, lim2: float):
        for b, p in self.x0:
            if p < self.n_p[b] and self.status[b] == OK:
                o = ti.Vector(ti.static(self.origin))
                inv_dx, dx = ti.static(1.0 / self.dx, self.dx)
                G = ti.static(self.G)
                xp = self.x[b, fi, p]
                Xp = (xp - o) * inv_dx
                base = ti.cast(ti.floor(Xp - 0.5), ti.i32)
                fx = Xp - ti.cast(base, float)
                w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
                nv = ti.Vector.zero(float, 3)
                nC = ti.Matrix.zero(float, 3, 3)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    off = ti.Vector([i, j, k])
                    dpos = (ti.cast(off, float) - fx) * dx
                    wt = w[i][0] * w[j][1] * w[k][2]
                    g = base + off
                    gv = self.gv[b, g[0], g[1], g[2]]
                    nv += wt * gv
                    nC += 4.0 * inv_dx * inv_dx * wt * gv.outer_product(dpos)
                xn = xp + dt * nv
                Fn = (ti.Matrix.identity(float, 3) + dt * nC) @ self.F[b, fi, p]
                if self.pmat[b, p][PM_KIND] != SOLID:
                    # a fluid keeps only its volume ratio J: F = J^(1/3) I
                    Fn = ti.pow(Fn.determinant(), 1.0 / 3.0) * ti.Matrix.identity(float, 3)
                self.x[b, fo, p] = xn
                self.v[b, fo, p] = nv
                self.C[b, fo, p] = nC
                self.F[b, fo, p] = Fn
                # failure: NaN/inf, a displacement past runaway_limit, or leaving the grid
                Xn = (xn - o) * inv_dx
                d = xn - self.x0[b, p]
                d2 = d.dot(d)
                if self._is_nonfinite(d2) or self._is_nonfinite(Fn.determinant()):
                    self.status[b] = NONFINITE
                    self.fail_step[b] = n + 1
                elif (d2 > lim2 or Xn.min() < 1.0 or Xn[0] > G[0] - 2 or Xn[1] > G[1] - 2
                      or Xn[2] > G[2] - 2):
                    self.status[b] = RUNAWAY
                    self.fail_step[b] = n + 1

    @ti.kernel
    def _trace_kernel(self, f: ti.i32):
        # serial per pair: a fixed summation order
        for b in range(self.batch_size):
            tr = ti.Vector.zero(float, 3)
            for p in range(self.n_p[b]):
                wp = self.pw[b, p]
                if wp != 0:
                    tr += wp * self.x[b, f, p]
            self.trace_now[b] = tr

    def _frames(self, n: int) -> tuple[int, int]:
        return (n, n + 1) if self._ad else (n % 2, (n + 1) % 2)

    def _trace(self, n: int) -> None:
        self._trace_kernel(self._frames(n)[0])

    def _consts(self):
        p = self.preset
        return dict(settle=p.settle_time, omega=2 * math.pi / p.actuation_period, g=p.gravity,
                    lim2=(p.runaway_limit * p.voxel_size) ** 2)

    def substep(self, n: int) -> None:
        """One step n -> n + 1 of every live pair: P2G, grid update, G2P."""
        p, c, dt = self.preset, self._consts(), self.dt
        fi, fo = self._frames(n)
        if self._ad:
            self._clear_grid()
        self._p2g(n, fi, dt, c["settle"], c["omega"])
        self._grid_update(dt, c["g"], p.static_friction, p.dynamic_friction, p.floor_height)
        self._g2p(n, fi, fo, dt, c["lim2"])

    def _make_tape_step(self):
        """A step for ti.ad.Tape: the grid is not kept per step, so its backward pass recomputes
        the grid (clear, P2G, grid update) and then runs the kernels' adjoints in reverse."""
        eng = self

        @ti.ad.grad_replaced
        def step(n):
            eng.substep(n)

        @ti.ad.grad_for(step)
        def step_grad(n):
            p, c, dt = eng.preset, eng._consts(), eng.dt
            fi, fo = eng._frames(n)
            eng._clear_grid()
            eng._p2g(n, fi, dt, c["settle"], c["omega"])
            eng._grid_update(dt, c["g"], p.static_friction, p.dynamic_friction, p.floor_height)
            eng._g2p.grad(n, fi, fo, dt, c["lim2"])
            eng._grid_update.grad(dt, c["g"], p.static_friction, p.dynamic_friction,
                                  p.floor_height)
            eng._p2g.grad(n, fi, dt, c["settle"], c["omega"])

        return step

    def advance(self, n_steps: int) -> None:
        """Advance every live pair by n_steps steps (after `reset` or `run`)."""
        if self._ad and self.n_done + n_steps > self.tape_steps:
            raise SimulationError(f"engine mpm: tape_steps={self.tape_steps} frames kept, "
                                  f"asked to reach step {self.n_done + n_steps}")
        if self._ad:
            for n in range(self.n_done, self.n_done + n_steps):
                self._tape_step(n)
        else:
            p, c, dt = self.preset, self._consts(), self.dt
            gargs = (dt, c["g"], p.static_friction, p.dynamic_friction, p.floor_height)
            p2g, grid, g2p = self._p2g, self._grid_update, self._g2p
            for n in range(self.n_done, self.n_done + n_steps):
                fi = n % 2
                p2g(n, fi, dt, c["settle"], c["omega"])
                grid(*gargs)
                g2p(n, fi, 1 - fi, dt, c["lim2"])
        self.n_done += n_steps
        if not self._ad:          # (the trace kernel's serial sum has no adjoint: not taped)
            self._trace(self.n_done)

    @ti.kernel
    def _tip_loss(self, f: ti.i32, axis: ti.i32):
        for b, p in self.x0:
            if p < self.n_p[b]:
                self.loss[None] += self.pw[b, p] * self.x[b, f, p][axis]

    def tip_loss(self, axis: int = 2) -> None:
        """loss += sum over pairs of the free end's coordinate `axis` now (0 x, 1 y, 2 z), for
        ti.ad.Tape (tape_steps > 0); the Tape zeroes loss before its block."""
        self._tip_loss(self._frames(self.n_done)[0], axis)

    # -- diagnostics -------------------------------------------------------------------------
    def free_end(self) -> np.ndarray:
        """[B, 3] the traced free end (weighted mean particle position) after the last advance."""
        self._trace(self.n_done)
        return self.trace_now.to_numpy()

    def positions(self) -> np.ndarray:
        """[B, P, 3] particle positions now (m); rows past a pair's particle count are unused."""
        return self.x.to_numpy()[:, self._frames(self.n_done)[0]]

    def set_fluid_viscosity(self, viscosity: float) -> None:
        """Change the fluid's viscosity (Pa s) of the loaded batch without a new engine (no
        recompilation), e.g. for a sweep; call after `reset`; dt is not re-checked."""
        mat = self.pmat.to_numpy()
        mat[..., PM_MU] = np.where(mat[..., PM_KIND] == FLUID, viscosity, mat[..., PM_MU])
        self.pmat.from_numpy(mat)

    def particle_counts(self) -> np.ndarray:
        return self.n_p.to_numpy()


@ENGINES.register("mpm_fluid")
class MPMFluidEngine(MPMEngine):
    """The MPM engine with the actuator immersed in a viscous fluid (option fluid=True)."""

    name = "mpm_fluid"
    option_defaults = {"fluid": True}
