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

from dataclasses import dataclass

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
    DIRECT_DOFS unknowns, Jacobi-preconditioned conjugate gradients above (a 3D lattice's
    factorisation fills in badly: minutes at n = 2 on two cores, CG takes seconds)."""

    def __init__(self, A, rtol: float = 1e-11):
        self.A, self.rtol = A.tocsr(), rtol
        self.lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A") \
            if A.shape[0] <= DIRECT_DOFS else None
        self.M = sp.diags(1.0 / self.A.diagonal())
        self.x0 = None

    def solve(self, b):
        if self.lu is not None:
            return self.lu.solve(b)
        x, info = spla.cg(self.A, b, rtol=self.rtol, M=self.M, maxiter=100000)
        if info != 0:
            raise SoftbotError(f"linear lattice: CG did not converge ({info})")
        return x


DIRECT_DOFS = 20000


def _solve(A, b):
    return _SPDSolver(A).solve(b)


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

    def _z(self, u: np.ndarray):
        return self.weight @ u.reshape(-1, 3)[:, 2]

    def static(self, f: np.ndarray) -> np.ndarray:
        """[N, 3] static displacement (m) under a load vector f (N)."""
        u = np.zeros(3 * self.n_nodes, dtype=f.dtype)
        u[self.free] = _solve(self.K[self.free][:, self.free], f[self.free])
        return u.reshape(-1, 3)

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
        lu = _SPDSolver(self.K[f][:, f] - omega ** 2 * sp.diags(self.mass[f]))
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
    """The lattice of (morph, phases) under `preset` (its nodes_per_edge) linearised at rest."""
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
    dof_ok = np.repeat((lat.mass > 0) & ~lat.fixed, 3)
    return LinearLattice(K, C, np.repeat(lat.mass, 3), np.flatnonzero(dof_ok), act.ravel(),
                         lat.weight, N)
