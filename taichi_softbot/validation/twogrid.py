"""Two-grid solver for a refined FE model: conjugate gradients preconditioned by damped Jacobi
smoothing and an exact solve on the coarse (once-less refined) model, and LOBPCG modes with the
same preconditioner. The refined spaces are nested (a coarse field is exactly a fine one), so
the coarse correction is the Galerkin one and the memory is that of the coarse factorisation.
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SoftbotError


def _coarse_cells(fine, coarse, pts: np.ndarray) -> np.ndarray:
    """Index of the coarse element containing each fine scalar DOF point, looked up inside the
    voxel of a fine element that holds the DOF: where the meshes carry separate vertex copies
    for voxels touching only along an edge or at a corner, a DOF belongs to its own voxel's
    copy, so the coarse cell must be found in that voxel (not just by position)."""
    vm, fm = coarse.vmesh, fine.vmesh
    nc, h = vm.n, vm.voxel_size / vm.n
    c = vm.mesh.p[:, vm.mesh.t].mean(axis=1) / h                 # element centres, cells
    ijk = np.floor(c).astype(int)
    grid = -np.ones(ijk.max(axis=1) + 1, dtype=np.int64)
    grid[tuple(ijk)] = np.arange(ijk.shape[1])
    ed = fine.basis.element_dofs[::3] // 3                        # [nloc, ne] scalar DOFs
    owner = np.empty(pts.shape[1], dtype=np.int64)
    owner[ed.ravel()] = np.tile(np.arange(ed.shape[1]), ed.shape[0])
    vox = fm.voxel[owner].T                                       # [3, npts]
    local = np.clip(np.floor(pts / h + 1e-9).astype(int) - nc * vox, 0, nc - 1)
    cand = nc * vox + local
    if np.any(cand >= np.array(grid.shape)[:, None]):
        raise SoftbotError("a fine FE DOF lies outside the coarse mesh")
    cells = grid[tuple(cand)]
    if np.any(cells < 0):
        raise SoftbotError("a fine FE DOF lies outside the coarse mesh")
    return cells


def prolongation(fine, coarse) -> sp.csr_matrix:
    """Matrix mapping coarse DOF values to the fine DOFs of the same field (vector DOF 3 s + c
    is component c at scalar DOF s, in both models): the coarse basis functions evaluated at
    the fine DOF points."""
    from skfem import Basis

    cb = Basis(coarse.vmesh.mesh, coarse.basis.elem.elem, intorder=coarse.intorder)
    pts = fine.basis.doflocs[:, ::3]
    if not np.allclose(fine.basis.doflocs[:, 1::3], pts):
        raise SoftbotError("FE vector DOFs are not numbered component-fastest")
    cells = _coarse_cells(fine, coarse, pts)
    loc = cb.mapping.invF(pts[:, :, None], tind=cells)
    phis = np.array([cb.elem.gbasis(cb.mapping, loc, k, tind=cells)[0]
                     for k in range(cb.Nbfun)])                 # [Nbfun, npts, 1]
    rows = np.tile(np.arange(pts.shape[1]), cb.Nbfun)
    cols = cb.element_dofs[:, cells].ravel()
    vals = phis.reshape(cb.Nbfun, -1).ravel()
    keep = np.abs(vals) > 1e-12
    Ps = sp.coo_matrix((vals[keep], (rows[keep], cols[keep])),
                       shape=(pts.shape[1], cb.N)).tocsr()
    return sp.kron(Ps, sp.identity(3), format="csr")


class TwoGridSolver:
    """Solves the fine model's clamped K u = f and its lowest modes."""

    def __init__(self, fine, coarse, sweeps: int = 3, rtol: float = 1e-10, shift: float = 0.0):
        """shift: solve (K - shift M) u = f instead (shift below the lowest eigenvalue)."""
        self.fine, self.coarse, self.sweeps, self.rtol = fine, coarse, sweeps, rtol
        self.shift = shift
        ff, cf = fine.free, coarse.free
        self.P = prolongation(fine, coarse)[ff][:, cf].tocsr()
        self.Mff = fine.M[ff][:, ff].tocsr()
        self.A = fine.K[ff][:, ff].tocsr()
        if shift:
            self.A = (self.A - shift * self.Mff).tocsr()
        self.dinv = 1.0 / self.A.diagonal()
        # largest eigenvalue of D^-1 A by power iteration; Jacobi weight 4 / (3 lambda_max)
        x = np.random.default_rng(0).standard_normal(len(ff))
        for _ in range(15):
            y = self.dinv * (self.A @ x)
            lam = np.linalg.norm(y) / np.linalg.norm(x)
            x = y / np.linalg.norm(y)
        self.omega = 4.0 / (3.0 * lam)
        self.iterations = []

    def _smooth(self, x, r):
        d = self.dinv if r.ndim == 1 else self.dinv[:, None]
        for _ in range(self.sweeps):
            x = x + self.omega * d * (r - self.A @ x)
        return x

    def precondition(self, r: np.ndarray) -> np.ndarray:
        """Symmetric two-grid cycle: pre-smooth, coarse correction, post-smooth."""
        x = self._smooth(np.zeros_like(r), r)
        x = x + self.P @ self.coarse._factor(self.shift).solve(self.P.T @ (r - self.A @ x))
        return self._smooth(x, r)

    def _op(self):
        n = self.A.shape[0]
        return spla.LinearOperator((n, n), matvec=lambda r: self.precondition(r.ravel()),
                                   matmat=self.precondition, dtype=float)

    def solve_free(self, b: np.ndarray) -> np.ndarray:
        """u on the free DOFs, starting from the coarse solution."""
        x0 = self.P @ self.coarse._factor(self.shift).solve(self.P.T @ b)
        its = [0]

        def count(_):
            its[0] += 1

        x, info = spla.cg(self.A, b, x0=x0, rtol=self.rtol, M=self._op(), maxiter=500,
                          callback=count)
        if info != 0:
            raise SoftbotError(f"two-grid CG did not converge ({info}) in {its[0]} iterations")
        self.iterations.append(its[0])
        return x

    def modes_free(self, k: int, X0: np.ndarray, tol: float = 1e-6):
        """The k lowest eigenpairs of K u = w^2 M u from a start block X0 (free DOFs)."""
        with warnings.catch_warnings():
            # lobpcg warns when the residual tolerance is not met; the residual is checked below
            warnings.simplefilter("ignore", UserWarning)
            w2, vec = spla.lobpcg(self.A, X0, B=self.Mff, M=self._op(), largest=False,
                                  tol=tol, maxiter=100)
        order = np.argsort(w2)
        w2, vec = w2[order], vec[:, order]
        Av = self.A @ vec
        # relative residual of each pair; the eigenvalue's error is of order its square
        self.mode_residual = np.linalg.norm(Av - (self.Mff @ vec) * w2, axis=0) / \
            np.linalg.norm(Av, axis=0)
        return w2, vec
