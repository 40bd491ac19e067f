"""The mass_spring lattice linearised about its rest state: sparse stiffness, dashpot and mass
matrices from the engine's own set-up (`build_lattice`), a static solve and the steady periodic
response to the drive, in seconds at any refinement n.

What it is for: the lattice's discretisation error (its convergence in n, its difference from
the FE reference) separated from the time integration and the large-rotation nonlinearity.
Spring i-j of stiffness k, dashpot c, rest length l0 (1 + s(t)) and rest direction e gives the
force k (e.(u_j - u_i) - l0 s) e + c e.(v_j - v_i) e on node i, to first order in u. The fluid's
quadratic form drag has no linear part and is left out (at the 4 Hz drive the response is
quasi-static: the first mode is ~20-23 Hz, so damping moves the amplitude by well under 1%).
Measured on the authors' SAMs under random phase field 0 at n = 1 (face joins): z_amplitude
2.6360, 4.7624, 3.1274 mm against the engine's 2.6210, 4.7560, 3.1885 mm (-1.9% to +0.6%:
the engine's large rotation and drag), static sag -0.8538, -0.6273, -0.7137 mm against the
engine's settled -0.8539, -0.6273, -0.7138 mm.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..engines.mass_spring.lattice import build_lattice
from ..errors import SoftbotError
from ..morphology import Morphology
from ..preset import Preset
from ..simulator import free_end_weights


class _SPDSolver:
    """Solves A x = b for a sparse symmetric positive definite A: a minimum-degree LU below
    DIRECT_DOFS unknowns, conjugate gradients above (a 3D lattice's factorisation fills in
    badly: minutes at n = 2 on two cores), preconditioned by smoothed-aggregation algebraic
    multigrid with the rigid-body modes as near-null space when `coords` ([unknowns / 3, 3],
    node positions) are given and pyamg is installed, else by Jacobi."""

    def __init__(self, A, rtol: float = 1e-11, coords: np.ndarray | None = None):
        self.A, self.rtol = A.tocsr(), rtol
        self.lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A") \
            if A.shape[0] <= DIRECT_DOFS else None
        self.M = None
        if self.lu is None and coords is not None:
            self.M = _amg(self.A, coords)
        if self.lu is None and self.M is None:
            self.M = sp.diags(1.0 / self.A.diagonal())
        self.iterations = []

    def solve(self, b):
        if self.lu is not None:
            return self.lu.solve(b)
        its = [0]

        def count(_):
            its[0] += 1

        x, info = spla.cg(self.A, b, rtol=self.rtol, M=self.M, maxiter=100000, callback=count)
        if info != 0:
            raise SoftbotError(f"linear lattice: CG did not converge ({info})")
        self.iterations.append(its[0])
        return x

    def operator(self):
        """A^-1 as a LinearOperator (shift-invert)."""
        n = self.A.shape[0]
        return spla.LinearOperator((n, n), matvec=lambda r: self.solve(np.ravel(r)),
                                   dtype=float)


def _rigid_modes(coords: np.ndarray) -> np.ndarray:
    """[3 N, 6] translations and infinitesimal rotations of N nodes at `coords`."""
    c = coords - coords.mean(axis=0)
    B = np.zeros((3 * len(c), 6))
    for a in range(3):
        B[a::3, a] = 1.0
    x, y, z = c.T
    B[0::3, 3], B[1::3, 3] = -y, x
    B[1::3, 4], B[2::3, 4] = -z, y
    B[0::3, 5], B[2::3, 5] = z, -x
    return B


def _amg(A, coords):
    """Smoothed-aggregation AMG V-cycle of A as a preconditioner (None without pyamg)."""
    try:
        import pyamg
    except ImportError:
        return None
    ml = pyamg.smoothed_aggregation_solver(A, B=_rigid_modes(coords), max_coarse=500,
                                          coarse_solver="splu")
    return ml.aspreconditioner(cycle="V")


DIRECT_DOFS = 20000


@dataclass
class LinearLattice:
    """K, C (N/m, N s/m), lumped masses (kg) and loads on the free DOFs of one lattice."""

    K: sp.csr_matrix
    C: sp.csr_matrix
    mass: np.ndarray        # [3 N] per DOF
    free: np.ndarray        # DOF indices kept (not clamped, not massless)
    act: np.ndarray         # [3 N] complex: the drive's load, rest factor Im(S e^{i w t})
    weight: np.ndarray      # [N] free-end trace weights
    n_nodes: int
    x0: np.ndarray          # [N, 3] rest positions (m)
    _solver: "_SPDSolver | None" = field(default=None, repr=False)   # of K on the free DOFs

    def _z(self, u: np.ndarray):
        return self.weight @ u.reshape(-1, 3)[:, 2]

    def static(self, f: np.ndarray) -> np.ndarray:
        """[N, 3] static displacement (m) under a load vector f (N)."""
        u = np.zeros(3 * self.n_nodes, dtype=f.dtype)
        u[self.free] = self.solver().solve(f[self.free])
        return u.reshape(-1, 3)

    def solver(self) -> "_SPDSolver":
        """The clamped stiffness's solver, built once."""
        if self._solver is None:
            self._solver = _SPDSolver(self.K[self.free][:, self.free],
                                      coords=self.x0[self.free[::3] // 3])
        return self._solver

    def trace(self, u: np.ndarray) -> np.ndarray:
        """Free-end displacement 3-vector (m) of a node displacement field [N, 3]."""
        return self.weight @ u

    def modes(self, k: int = 6, tol: float = 1e-6, seed: int = 0):
        """The k lowest natural frequencies (Hz) of the clamped lattice, K u = w^2 M u with the
        lumped masses, their mode shapes on the free DOFs [free, k] and each mode's effective
        modal mass fraction along z (how strongly gravity switched on excites it). Shift-invert
        ARPACK on the LU below DIRECT_DOFS unknowns, LOBPCG preconditioned by the AMG cycle
        above (relative eigen-residual checked)."""
        f = self.free
        A, m = self.K[f][:, f].tocsr(), self.mass[f]
        s = self.solver()
        if s.lu is not None:
            w2, vec = spla.eigsh(A, k=k, M=sp.diags(m), sigma=0.0, which="LM",
                                 OPinv=s.operator())
        else:
            # start block: static responses to uniform x, y, z loads, then random fields
            rng = np.random.default_rng(seed)
            X0 = rng.standard_normal((len(f), k + 4))
            for a in range(3):
                load = np.where(f % 3 == a, m, 0.0)
                X0[:, a] = s.solve(load)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)   # residual checked below
                w2, vec = spla.lobpcg(A, X0, B=sp.diags(m), M=s.M, largest=False, tol=tol,
                                      maxiter=400)
            order = np.argsort(w2)[:k]
            w2, vec = w2[order], vec[:, order]
            Av = A @ vec
            res = np.linalg.norm(Av - (m[:, None] * vec) * w2, axis=0) / \
                np.linalg.norm(Av, axis=0)
            if np.any(res > 1e-5):
                raise SoftbotError(f"linear lattice: LOBPCG modes not converged (residual "
                                   f"{res.max():.1e})")
        order = np.argsort(w2)
        w2, vec = w2[order], vec[:, order]
        ez = (f % 3 == 2).astype(float)
        gam = vec.T @ (m * ez)
        part = gam ** 2 / np.einsum("ik,ik->k", vec, m[:, None] * vec) / (ez @ (m * ez))
        return np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi), vec, part

    def static_z(self, f: np.ndarray) -> float:
        """Free-end z (m) of the static solution under a load vector f (N)."""
        return float(self.weight @ self.static(f)[:, 2])

    def periodic_z_amplitude(self, omega: float, damped: bool = False,
                             tol: float = 1e-10) -> float:
        """Peak-to-peak free-end z (m) of the steady response to the drive at angular
        frequency omega: 2 |w . U_z| with (K - omega^2 M + i omega C) U = F.

        damped False drops C: with the Kelvin-Voigt dashpots C = tau K and the drive far below
        the first mode, C changes |U| by a factor ~ 1 / sqrt(1 + (omega tau)^2), 1 - 1.5e-4 at
        4 Hz. damped True keeps it: the real K - omega^2 M solve and a fixed-point iteration
        on the dashpot term (contracting by ~omega tau per sweep)."""
        f = self.free
        lu = _SPDSolver(self.K[f][:, f] - omega ** 2 * sp.diags(self.mass[f]),
                        coords=self.x0[f[::3] // 3])
        solve = lambda r: lu.solve(np.ascontiguousarray(r.real)) + 1j * lu.solve(  # noqa: E731
            np.ascontiguousarray(r.imag))
        x = solve(self.act[f])
        if damped:
            B = omega * self.C[f][:, f]
            for _ in range(200):
                x_new = solve(self.act[f] - 1j * (B @ x))
                done = np.linalg.norm(x_new - x) <= tol * np.linalg.norm(x_new)
                x = x_new
                if done:
                    break
            else:
                raise SoftbotError("linear lattice: the dashpot iteration did not converge")
        u = np.zeros(3 * self.n_nodes, dtype=complex)
        u[f] = x
        return 2.0 * abs(self._z(u))

    def gravity(self, g: float) -> np.ndarray:
        f = np.zeros(3 * self.n_nodes)
        f[2::3] = -self.mass[2::3] * g
        return f


def linear_lattice(morph: Morphology, phases: np.ndarray, preset: Preset) -> LinearLattice:
    """The lattice of (morph, phases) under `preset` (its nodes_per_edge, and its volumetric
    term where volumetric_stiffness is on) linearised at rest. The volumetric term
    k (J - (1 + s)^3)^2 / 2 of a cell linearises to k (theta - 3 s)^2 / 2, theta the
    cell's volumetric strain sum_c grad N_c . u_c (volumetric.py); its Kelvin-Voigt dashpot
    goes into C the same way."""
    lat = build_lattice(morph.materials, morph.fixed, np.asarray(phases, dtype=float),
                        free_end_weights(morph, preset.free_end), preset)
    N = len(lat.mass)
    i, j = lat.springs[:, 0].astype(np.int64), lat.springs[:, 1].astype(np.int64)
    e = lat.x0[j] - lat.x0[i]
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    ee = e[:, :, None] * e[:, None, :]                                 # [S, 3, 3]

    def assemble(coef):
        blk = coef[:, None, None] * ee
        rows, cols, vals = [], [], []
        for a, b, s in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            r = 3 * a[:, None, None] + np.arange(3)[None, :, None]
            c = 3 * b[:, None, None] + np.arange(3)[None, None, :]
            rows.append(np.broadcast_to(r, blk.shape).ravel())
            cols.append(np.broadcast_to(c, blk.shape).ravel())
            vals.append((s * blk).ravel())
        return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(3 * N, 3 * N)).tocsr()

    K = assemble(lat.k)
    C = assemble(lat.c + lat.c_mat) + sp.diags(np.repeat(lat.ground_c, 3))
    # drive: rest factor s(t) = A sin(w t') + B cos(w t') = Im((A + i B) e^{i w t'}); the spring
    # pushes its nodes apart by k l0 s along e
    S = lat.act_sin + 1j * lat.act_cos
    fs = (lat.k * lat.l0 * S)[:, None] * e
    act = np.zeros((N, 3), dtype=complex)
    np.add.at(act, i, -fs)
    np.add.at(act, j, fs)
    act = act.ravel()
    if len(lat.bulk_cell):
        K, C, act = _with_volumetric(lat, preset, K, C, act)
    dof_ok = np.repeat((lat.mass > 0) & ~lat.fixed, 3)
    return LinearLattice(K, C, np.repeat(lat.mass, 3), np.flatnonzero(dof_ok), act,
                         lat.weight, N, lat.x0)


def linear_quantities(morph: Morphology, preset: Preset, modes: int = 6) -> dict:
    """The validation quantities (validation/cases.py) of the linearised lattice at the
    preset's nodes_per_edge: sag_z (m), actuated_tip (m, 3-vector: every active voxel at peak
    expansion, gravity off), mode1_hz (the mode of largest z modal mass, Hz), lowest_hz."""
    t0 = time.perf_counter()
    ll = linear_lattice(morph, np.full(morph.shape, 0.25), preset)  # rest factor a cos(w t')
    g = preset.gravity if preset.gravity > 0 else 9.81
    out = {"nodes_per_edge": int(preset.nodes_per_edge), "dofs": int(len(ll.free))}
    out["sag_z"] = float(ll.trace(ll.static(ll.gravity(g)))[2]) * preset.gravity / g
    if morph.n_active:
        # phase 0.25: the drive's rest factor is a cos(w t'), its peak a at t' = 0 (Im of act)
        out["actuated_tip"] = [float(v) for v in ll.trace(ll.static(ll.act.imag.copy()))]
    f, _, part = ll.modes(modes)
    k = int(np.argmax(part))
    out.update(mode1_hz=float(f[k]), mode1_z_mass=float(part[k]), lowest_hz=float(f[0]),
               seconds=time.perf_counter() - t0,
               cg_iterations=list(ll.solver().iterations))
    return out


def _with_volumetric(lat, preset, K, C, act):
    """K, C and the drive's load with the cells' volumetric term linearised at rest:
    k b b^T (and c b b^T), b = d theta / d u the corners' gradients, and the drive's load
    3 k s b (s the cell's complex rest factor, as the springs')."""
    from ..engines.mass_spring.lattice import CORNERS, cell_size

    h = cell_size(preset)
    grad = (2 * CORNERS - 1) / (4 * h)                    # [8, 3] trilinear gradients, centre
    ids = lat.corner_ids[lat.bulk_cell]                   # [C, 8]
    dof = (3 * ids[:, :, None] + np.arange(3)).reshape(len(ids), 24)
    b = np.broadcast_to(grad.ravel(), dof.shape)          # d theta / d u
    rows = np.repeat(dof, 24, axis=1).ravel()
    cols = np.tile(dof, (1, 24)).ravel()
    bb = b[:, :, None] * b[:, None, :]

    def assemble(coef):
        vals = (coef[:, None, None] * bb).reshape(-1)
        return sp.coo_matrix((vals, (rows, cols)), shape=K.shape).tocsr()

    S = lat.bulk_act[:, 0] + 1j * lat.bulk_act[:, 1]      # the cell's rest factor, complex
    fb = np.zeros(K.shape[0], dtype=complex)
    np.add.at(fb, dof.ravel(), ((lat.bulk_k * 3 * S)[:, None] * b).ravel())
    return K + assemble(lat.bulk_k), C + assemble(lat.bulk_c), act + fb
