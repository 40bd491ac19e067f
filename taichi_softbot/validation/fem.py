"""Linear elastic finite-element model of a voxel morphology (scikit-fem): stiffness, mass,
gravity and actuation (isotropic eigenstrain) loads, static solve and the lowest modes.

The clamp is the engines': every degree of freedom of a fixed voxel's elements (its closed box,
faces included) is held at zero, so a clamped x = 0 slab fixes the planes x = 0 and x = L.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SoftbotError
from ..materials import material
from ..morphology import Morphology
from ..preset import Preset
from .mesh import VoxelMesh, voxel_mesh

ELEMENTS = ("hex1", "hex2", "hexs2")
# exact quadrature order per axis of the mass and stiffness integrands on a cube
INTORDER = {"hex1": 2, "hex2": 4, "hexs2": 4}


def _element(name: str):
    import skfem

    table = {"hex1": skfem.ElementHex1, "hex2": skfem.ElementHex2, "hexs2": skfem.ElementHexS2}
    if name not in table:
        raise SoftbotError(f"unknown element '{name}'; known: {', '.join(ELEMENTS)}")
    return skfem.ElementVector(table[name]())


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lame constants (lambda, mu) in Pa of Young's modulus E (Pa) and Poisson's ratio nu."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


@dataclass(frozen=True)
class MaterialGroup:
    """The voxels of one material id with its physical constants (SI)."""

    mask: np.ndarray
    youngs_modulus: float
    poisson_ratio: float
    density: float
    actuated: bool


def material_groups(morph: Morphology, preset: Preset, poisson_ratio: float | None = None
                    ) -> list[MaterialGroup]:
    """Per material id present: E, nu, rho from the material table's overrides or else the
    preset (the engines' rule); `poisson_ratio` overrides nu for every material."""
    out = []
    for mid in np.unique(morph.materials):
        if mid == 0:
            continue
        m = material(int(mid))
        nu = m.poisson_ratio if m.poisson_ratio is not None else preset.poisson_ratio
        out.append(MaterialGroup(
            morph.materials == mid,
            m.youngs_modulus if m.youngs_modulus is not None else preset.youngs_modulus,
            poisson_ratio if poisson_ratio is not None else nu,
            m.density if m.density is not None else preset.density,
            m.actuated))
    return out


@dataclass
class FEModel:
    """Assembled K and M of one morphology, the clamp, and a factorisation of the free K."""

    vmesh: VoxelMesh
    basis: object
    groups: list
    K: sp.csr_matrix
    M: sp.csr_matrix
    free: np.ndarray
    intorder: int
    _lu: dict = field(default_factory=dict, repr=False)        # shift -> LU of K - shift M
    coarse: "FEModel | None" = field(default=None, repr=False)  # two-grid solve when set
    _twogrids: dict = field(default_factory=dict, repr=False)   # shift -> TwoGridSolver

    def use_coarse(self, coarse: "FEModel") -> None:
        """Solve by two-grid CG on `coarse` (this model refined once) instead of factorising."""
        self.coarse = coarse

    def twogrid(self, shift: float = 0.0):
        """The two-grid solver of K - shift M (built on first use), or None without a coarse
        model."""
        if self.coarse is None:
            return None
        if shift not in self._twogrids:
            from .twogrid import TwoGridSolver

            self._twogrids[shift] = TwoGridSolver(self, self.coarse, shift=shift)
        return self._twogrids[shift]

    @property
    def ndofs(self) -> int:
        return self.K.shape[0]

    def _group_basis(self, g: MaterialGroup):
        from skfem import Basis

        idx = self.vmesh.elements_where(g.mask)
        if len(idx) == 0:
            return None
        return Basis(self.vmesh.mesh, self.basis.elem, elements=idx, intorder=self.intorder)

    def gravity_load(self, g: float) -> np.ndarray:
        """Load vector (N) of the body's weight, gravity g (m/s^2) along -z."""
        from skfem import LinearForm, asm

        f = np.zeros(self.ndofs)
        for grp in self.groups:
            b = self._group_basis(grp)
            if b is not None:
                f += asm(LinearForm(lambda v, w, rho=grp.density: -rho * g * v[2]), b)
        return f

    def eigenstrain_load(self, strain: float) -> np.ndarray:
        """Load vector of an isotropic eigenstrain `strain` (linear, e.g. the actuation
        amplitude at peak expansion) in the actuated voxels: integral of C:(strain I):eps(v)
        = (3 lambda + 2 mu) strain div v."""
        from skfem import LinearForm, asm
        from skfem.helpers import div

        f = np.zeros(self.ndofs)
        for grp in self.groups:
            if not grp.actuated:
                continue
            b = self._group_basis(grp)
            if b is None:
                continue
            lam, mu = lame(grp.youngs_modulus, grp.poisson_ratio)
            s0 = (3 * lam + 2 * mu) * strain
            f += asm(LinearForm(lambda v, w, s0=s0: s0 * div(v)), b)
        return f

    def eigenstrain_field_load(self, strain: np.ndarray) -> np.ndarray:
        """Load vector of a per-voxel isotropic eigenstrain (strain [nx, ny, nz], linear; read
        in the actuated materials' voxels only): each element gets its voxel's strain. All
        elements are congruent cubes, so one element's vector per material is scattered."""
        from skfem import Basis, LinearForm, asm
        from skfem.helpers import div

        f = np.zeros(self.ndofs)
        strain = np.asarray(strain, dtype=float)
        for grp in self.groups:
            if not grp.actuated:
                continue
            idx = self.vmesh.elements_where(grp.mask)
            if len(idx) == 0:
                continue
            lam, mu = lame(grp.youngs_modulus, grp.poisson_ratio)
            one = Basis(self.vmesh.mesh, self.basis.elem, elements=idx[:1],
                        intorder=self.intorder)
            fe = asm(LinearForm(lambda v, w, s0=3 * lam + 2 * mu: s0 * div(v)), one)
            ed = self.basis.element_dofs[:, idx]                    # [nloc, ne]
            local = fe[self.basis.element_dofs[:, idx[0]]]          # [nloc]
            s_e = strain[tuple(self.vmesh.voxel[idx].T)]
            np.add.at(f, ed.ravel(), (local[:, None] * s_e[None, :]).ravel())
        return f

    def solve_shifted(self, f: np.ndarray, omega: float) -> np.ndarray:
        """Displacement amplitude (m) of the steady response to a load f (N) varying as
        sin(omega t): (K - omega^2 M) u = f, undamped, clamped DOFs 0 (omega below the first
        mode, so the matrix stays positive definite)."""
        u = np.zeros(self.ndofs)
        tg = self.twogrid(omega ** 2)
        solver = tg.solve_free if tg is not None else self._factor(omega ** 2).solve
        u[self.free] = solver(f[self.free])
        return u

    def _factor(self, shift: float = 0.0):
        """LU of the free K - shift M (kept per shift)."""
        if shift not in self._lu:
            A = self.K[self.free][:, self.free]
            if shift:
                A = A - shift * self.M[self.free][:, self.free]
            self._lu[shift] = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
        return self._lu[shift]

    def solve(self, f: np.ndarray) -> np.ndarray:
        """Static displacement (m) of every DOF under the load vector f (clamped DOFs 0)."""
        return self.solve_shifted(f, 0.0)

    def modes(self, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """The k lowest natural frequencies (Hz) and mode shapes [ndofs, k] of K u = w^2 M u,
        by shift-invert Lanczos about 0 with the static factorisation (or, on a two-grid model,
        by LOBPCG started from the coarse model's modes)."""
        tg = self.twogrid()
        if tg is not None:
            _, cs = self.coarse.modes(k)
            X0 = tg.P @ cs[self.coarse.free]
            w2, vec = tg.modes_free(k, X0)
            shapes = np.zeros((self.ndofs, k))
            shapes[self.free] = vec
            return np.sqrt(np.abs(w2)) / (2 * np.pi), shapes
        lu = self._factor()
        nf = len(self.free)
        Minv = spla.LinearOperator((nf, nf), matvec=lu.solve, dtype=float)
        Mff = self.M[self.free][:, self.free].tocsr()
        w2, vec = spla.eigsh(self.K[self.free][:, self.free], k=k, M=Mff, sigma=0.0,
                             which="LM", OPinv=Minv)
        order = np.argsort(w2)
        shapes = np.zeros((self.ndofs, k))
        shapes[self.free] = vec[:, order]
        return np.sqrt(np.abs(w2[order])) / (2 * np.pi), shapes

    def component_dofs(self, comp: int) -> np.ndarray:
        """Indices of the DOFs that are the comp-th displacement component (0 x, 1 y, 2 z):
        every DOF of these Lagrange-type vector elements is a point value of one component,
        numbered component-fastest per mesh entity."""
        rows = [getattr(self.basis, a) for a in ("nodal_dofs", "edge_dofs", "facet_dofs",
                                                 "interior_dofs")]
        return np.concatenate([r[comp::3].ravel() for r in rows if r.size])

    def z_participation(self, shapes: np.ndarray) -> np.ndarray:
        """Effective modal mass fraction along z of each (column) mode shape: how strongly a
        uniform z load (gravity switched on) excites it."""
        ez = np.zeros(self.ndofs)
        ez[self.component_dofs(2)] = 1.0
        ez[np.setdiff1d(np.arange(self.ndofs), self.free)] = 0.0
        Mz = self.M @ ez
        gam = shapes.T @ Mz
        mm = np.einsum("ik,ik->k", shapes, self.M @ shapes)
        return gam ** 2 / mm / (ez @ Mz)

    def corner_mean(self, u: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted mean over voxels (weights [nx, ny, nz]) of each voxel's 8-corner mean
        displacement: the engines' free-end trace point."""
        nd = self.basis.nodal_dofs                     # [3, nvertices]
        out = np.zeros(3)
        for (i, j, k) in zip(*np.nonzero(weights)):
            verts = self.vmesh.voxel_corner_vertices(i, j, k)
            out += weights[i, j, k] * u[nd[:, verts]].mean(axis=1)
        return out


def _element_matrix(model: "FEModel", form, e0: int) -> np.ndarray:
    """Dense matrix of a bilinear form on element e0 alone, in its local DOF order."""
    from skfem import Basis, asm

    b1 = Basis(model.vmesh.mesh, model.basis.elem, elements=np.array([e0]),
               intorder=model.intorder)
    dofs = model.basis.element_dofs[:, e0]
    return asm(form, b1)[dofs][:, dofs].toarray()


def _check_congruent(basis, mesh) -> None:
    """Every element is a translate of element 0 with the same local DOF layout, so one
    element matrix serves all (axis-aligned cubes of one size)."""
    ed = basis.element_dofs
    rel = basis.doflocs[:, ed] - mesh.p[:, mesh.t[0]][:, None, :]
    comp_ok = np.all(ed % 3 == (ed[:, :1] % 3))
    if not (comp_ok and np.allclose(rel, rel[:, :, :1], atol=1e-12 * mesh.p.max())):
        raise SoftbotError("FE mesh elements are not congruent translates; cannot reuse one "
                           "element matrix")


def _assemble(ed: np.ndarray, Ke: np.ndarray, N: int, chunk: int = 2000) -> sp.csr_matrix:
    """Global sparse matrix from one element matrix Ke repeated on the elements whose DOFs
    are the columns of ed ([nloc, nel])."""
    out = sp.csr_matrix((N, N))
    nloc = ed.shape[0]
    for s in range(0, ed.shape[1], chunk):
        e = ed[:, s:s + chunk]
        rows = np.repeat(e, nloc, axis=0)          # [nloc * nloc, ne]: row index of entry
        cols = np.tile(e, (nloc, 1))
        vals = np.broadcast_to(Ke.reshape(-1, 1), rows.shape)
        out = out + sp.coo_matrix((vals.ravel(), (rows.ravel(), cols.ravel())),
                                  shape=(N, N)).tocsr()
    return out


def build_model(morph: Morphology, preset: Preset, n: int = 1, element: str = "hexs2",
                poisson_ratio: float | None = None, support: str = "clamp",
                joins: str = "face") -> FEModel:
    """Assemble the linear elastic model of a morphology, n^3 elements per voxel, voxels joined
    across shared faces only (`joins` "face", the default) or at every shared vertex ("all").

    support "clamp": every DOF of the fixed voxels held (the engines' clamp); "free": only the
    six DOFs that stop rigid motion (all of the vertex at the canvas origin, y and z of the
    vertex at (nx L, 0, 0), z of the one at (0, ny L, 0)), for free-body checks."""
    from skfem import Basis, BilinearForm
    from skfem.helpers import ddot, dot, sym_grad, trace

    morph.validate()
    vm = voxel_mesh(morph, preset.voxel_size, n, joins)
    e = _element(element)
    basis = Basis(vm.mesh, e, intorder=INTORDER[element])
    groups = material_groups(morph, preset, poisson_ratio)
    model = FEModel(vm, basis, groups, None, None, None, INTORDER[element])
    _check_congruent(basis, vm.mesh)
    K = sp.csr_matrix((basis.N, basis.N))
    M = sp.csr_matrix((basis.N, basis.N))
    for g in groups:
        idx = vm.elements_where(g.mask)
        lam, mu = lame(g.youngs_modulus, g.poisson_ratio)

        def stiff(u, v, w, lam=lam, mu=mu):
            eu, ev = sym_grad(u), sym_grad(v)
            return 2 * mu * ddot(eu, ev) + lam * trace(eu) * trace(ev)

        mass = BilinearForm(lambda u, v, w, rho=g.density: rho * dot(u, v))
        ed = basis.element_dofs[:, idx]
        K = K + _assemble(ed, _element_matrix(model, BilinearForm(stiff), idx[0]), basis.N)
        M = M + _assemble(ed, _element_matrix(model, mass, idx[0]), basis.N)
    if support == "clamp":
        fixed = np.unique(basis.element_dofs[:, vm.elements_where(morph.fixed)])
    elif support == "free":
        nx, ny, _ = morph.shape
        try:
            a, b, c = (vm.corner_vertex[v] for v in ((0, 0, 0), (nx, 0, 0), (0, ny, 0)))
        except KeyError:
            raise SoftbotError(f"{morph.name}: support 'free' needs the voxels at the canvas "
                               f"corners (0,0,0), (nx-1,0,0), (0,ny-1,0)") from None
        nd = basis.nodal_dofs
        fixed = np.array([nd[0, a], nd[1, a], nd[2, a], nd[1, b], nd[2, b], nd[2, c]])
    else:
        raise SoftbotError(f"unknown support '{support}'; known: clamp, free")
    model.K, model.M = K.tocsr(), M.tocsr()
    model.free = np.setdiff1d(np.arange(basis.N), fixed)
    return model
