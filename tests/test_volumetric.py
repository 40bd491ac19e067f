"""The volumetric term of the mass_spring lattice (preset volumetric_stiffness,
engines/mass_spring/volumetric.py): the lattice is then the isotropic material of (E, nu)
under homogeneous strain, the term is blind to rotations and to the drive's own expansion, its
forces are minus the gradient of its energy, the time-step rule keeps its stability margin,
and the gradients and the GPU layout carry it (its cell adjoint against Taichi's:
tests/test_mass_spring_adjoint.py)."""
import numpy as np
import pytest
import taichi as ti

from taichi_softbot import Morphology, SimulationError, Simulator, load_preset
from taichi_softbot.engines.mass_spring.lattice import build_lattice, lame, stable_dt
from taichi_softbot.errors import PresetError
from taichi_softbot.materials import ACTIVE, PASSIVE

P = load_preset("physical").replace(volumetric_stiffness=True)


def _energy(lat, strain):
    """Elastic energy of the lattice under the affine displacement u = strain . x: springs
    plus the cells' k (det F - 1)^2 / 2 (F = I + strain in every cell)."""
    x = lat.x0 @ (np.eye(3) + strain).T
    i, j = lat.springs.T
    ext = np.linalg.norm(x[j] - x[i], axis=1) - lat.l0
    dj = np.linalg.det(np.eye(3) + strain) - 1
    return 0.5 * np.sum(lat.k * ext ** 2) + 0.5 * np.sum(lat.bulk_k) * dj ** 2


@pytest.mark.parametrize("nu,n", [(0.35, 1), (0.45, 1), (0.35, 2)])
def test_lattice_with_volumetric_term_is_the_isotropic_material(nu, n):
    """Energy per volume under uniaxial stress (lateral strain -nu eps), uniaxial strain and
    shear: E eps^2 / 2, (lambda + 2 mu) eps^2 / 2, mu gamma^2 / 2 of the material's (E, nu),
    surface included (every cell carries its own share)."""
    p = P.replace(poisson_ratio=nu, nodes_per_edge=n)
    mats = np.ones((3, 3, 3), np.uint8)
    lat = build_lattice(mats, np.zeros(mats.shape, bool), np.zeros(mats.shape),
                        np.zeros(mats.shape), p)
    V = mats.size * p.voxel_size ** 3
    E, eps = p.youngs_modulus, 1e-6
    mu, lam = lame(E, nu)
    assert _energy(lat, np.diag([eps, -nu * eps, -nu * eps])) / V == pytest.approx(
        0.5 * E * eps ** 2, rel=1e-4)
    assert _energy(lat, np.diag([eps, 0.0, 0.0])) / V == pytest.approx(
        0.5 * (lam + 2 * mu) * eps ** 2, rel=1e-4)
    shear = np.zeros((3, 3))
    shear[0, 1] = shear[1, 0] = eps / 2
    assert _energy(lat, shear) / V == pytest.approx(0.5 * mu * eps ** 2, rel=1e-4)
    # clamped cells (all 8 corners fixed) carry no term; the others all do
    fixed = np.zeros(mats.shape, bool)
    fixed[0] = True
    clamped = build_lattice(mats, fixed, np.zeros(mats.shape), np.zeros(mats.shape), p)
    assert len(clamped.bulk_cell) == len(lat.bulk_cell) - 9 * n ** 3




def test_volumetric_term_ignores_rotations_and_the_drives_own_expansion():
    """P = 0 for F a rotation spinning rigidly (dF/dt = W F, W skew) and for F = (1 + s) I at
    the rest volume (1 + s)^3: a free body turning on a floor, or expanding freely under its
    drive, feels nothing of the term."""
    from taichi_softbot import backend
    from taichi_softbot.engines.mass_spring.volumetric import cell_pressure
    backend.init("cpu", "f64")
    from scipy.spatial.transform import Rotation
    n = 100
    rng = np.random.default_rng(0)
    R = Rotation.random(n, random_state=1).as_matrix()
    W = rng.normal(0, 10.0, (n, 3, 3))
    W = W - W.transpose(0, 2, 1)
    Fd = W @ R
    s = rng.uniform(-0.15, 0.15, n)
    F = ti.Matrix.field(3, 3, float, shape=(2, n))
    D = ti.Matrix.field(3, 3, float, shape=(2, n))
    jr = ti.field(float, shape=(2, n))
    out = ti.field(float, shape=(2, n))
    F.from_numpy(np.stack([R, (1 + s)[:, None, None] * np.eye(3)]))
    D.from_numpy(np.stack([Fd, np.zeros((n, 3, 3))]))
    jr.from_numpy(np.stack([np.ones(n), (1 + s) ** 3]))

    @ti.kernel
    def run():
        for a, i in out:
            f, d = F[a, i], D[a, i]
            p, _, _, _ = cell_pressure(ti.Vector([f[0, 0], f[1, 0], f[2, 0]]),
                                       ti.Vector([f[0, 1], f[1, 1], f[2, 1]]),
                                       ti.Vector([f[0, 2], f[1, 2], f[2, 2]]),
                                       ti.Vector([d[0, 0], d[1, 0], d[2, 0]]),
                                       ti.Vector([d[0, 1], d[1, 1], d[2, 1]]),
                                       ti.Vector([d[0, 2], d[1, 2], d[2, 2]]),
                                       1.0, 1.0, jr[a, i])
            out[a, i] = p

    run()
    assert np.abs(out.to_numpy()).max() < 1e-12
    # and a real volume change does push back (k (J - J_rest) with J from det F)
    F.from_numpy(np.stack([1.01 * R, R]))
    D.from_numpy(np.zeros((2, n, 3, 3)))
    run()
    np.testing.assert_allclose(out.to_numpy()[0], 1.01 ** 3 - 1, rtol=1e-12)


def test_volumetric_force_is_minus_the_gradient_of_its_energy():
    """The corner forces -P cof(F) grad N_c (dashpot off) equal -dW/dx_c of
    W = k (det F - J_rest)^2 / 2, by Taichi's reverse mode of W, for 50 random cells deformed
    by up to 30% (well beyond the linear range), through the engine's own corner gather."""
    from taichi_softbot import backend
    from taichi_softbot.engines.mass_spring.volumetric import (cell_gradient, cell_pressure,
                                                              corner_push)
    backend.init("cpu", "f64")
    n, h, k = 50, 0.01, 7.0
    g = 0.25 / h
    rng = np.random.default_rng(4)

    @ti.data_oriented
    class Cells:
        def __init__(self):
            self.x = ti.Vector.field(3, float, shape=(1, n, 8), needs_grad=True)
            self.v = ti.Vector.field(3, float, shape=(1, n, 8))
            self.w = ti.field(float, shape=(), needs_grad=True)
            self.f = ti.Vector.field(3, float, shape=(n, 8))
            self.jr = ti.field(float, shape=n)

        @ti.func
        def state(self, a, b, i):
            return self.x[a, b, i], self.v[a, b, i]

        @ti.kernel
        def energy(self):
            for b in range(n):
                nodes = ti.Vector([0, 1, 2, 3, 4, 5, 6, 7])
                f0, f1, f2, _, _, _ = cell_gradient(self, 0, b, nodes, g)
                dj = f0.dot(f1.cross(f2)) - self.jr[b]
                self.w[None] += 0.5 * k * dj * dj

        @ti.kernel
        def forces(self):
            for b in range(n):
                nodes = ti.Vector([0, 1, 2, 3, 4, 5, 6, 7])
                f0, f1, f2, d0, d1, d2 = cell_gradient(self, 0, b, nodes, g)
                p, c0, c1, c2 = cell_pressure(f0, f1, f2, d0, d1, d2, k, 0.0, self.jr[b])
                for c in ti.static(range(8)):
                    self.f[b, c] = -corner_push(c, c0, c1, c2, p * g)

    cells = Cells()
    from taichi_softbot.engines.mass_spring.lattice import CORNERS
    F = np.eye(3)[None] + rng.uniform(-0.3, 0.3, (n, 3, 3))
    x = h * np.einsum("bij,cj->bci", F, CORNERS) + rng.normal(0, 1.0, (n, 1, 3))
    cells.x.from_numpy(x[None])
    cells.v.from_numpy(rng.normal(0, 1.0, (1, n, 8, 3)))      # ignored: no dashpot
    cells.jr.from_numpy(rng.uniform(0.8, 1.2, n))
    cells.w[None] = 0.0
    with ti.ad.Tape(loss=cells.w):
        cells.energy()
    cells.forces()
    grad = cells.x.grad.to_numpy()[0]
    f = cells.f.to_numpy()
    assert np.abs(f).max() > 1.0
    np.testing.assert_allclose(f, -grad, rtol=0, atol=1e-10 * np.abs(f).max())


def _critical_dt(morph, preset):
    """The largest dt at which the engine's step (symplectic Euler, springs, cells and
    dashpots linearised at rest) is stable: spectral radius of its amplification <= 1."""
    from taichi_softbot.validation.lattice_linear import linear_lattice
    ll = linear_lattice(morph, np.zeros(morph.shape), preset)
    f = ll.free
    K, C = ll.K[f][:, f].toarray(), ll.C[f][:, f].toarray()
    mi = 1 / ll.mass[f]
    n = len(f)

    def radius(dt):
        v = np.hstack([-dt * mi[:, None] * K, np.eye(n) - dt * mi[:, None] * C])
        x = np.hstack([np.eye(n), np.zeros((n, n))]) + dt * v
        return np.abs(np.linalg.eigvals(np.vstack([x, v]))).max()

    lo, hi = 1e-9, 1e-3
    for _ in range(50):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) <= 1 + 1e-6 else (lo, mid)  # rigid modes: 1
    return lo


@pytest.mark.parametrize("viscosity", [0.0, 3400.0])
def test_time_step_rule_keeps_the_lone_voxels_margin(viscosity):
    """A free lone voxel binds the time step (lattice.py, KV_RATE). With the volumetric term its
    breathing mode stiffens by bulk_modulus_ratio; the rule carries it, so the linearised step
    becomes unstable at the same multiple of the rule's dt as without the term (1.15 with the
    physical preset's Kelvin-Voigt material), for nu from 0.35 to 0.49."""
    lone = Morphology(np.full((1, 1, 1), ACTIVE, np.uint8),
                      fixed_region=np.zeros((1, 1, 1), bool), name="lone")
    base = P.replace(material_viscosity=viscosity, fluid_density=0.0)
    margins = []
    for vol, nu in ((False, 0.35), (True, 0.35), (True, 0.45), (True, 0.49)):
        p = base.replace(volumetric_stiffness=vol, poisson_ratio=nu)
        rule = stable_dt(p, [p.youngs_modulus], [p.density])
        margins.append(_critical_dt(lone, p) / rule)
    assert margins[0] > 1.05
    np.testing.assert_allclose(margins[1:], margins[0], rtol=0.05)


def test_volumetric_term_needs_a_poisson_ratio_the_springs_can_leave():
    """Below nu = 1/4 the cells' stiffness lambda - mu would be negative: refused in one line,
    for the preset's ratio and for a material's own."""
    with pytest.raises(PresetError, match="poisson_ratio in \\[0.25, 0.5\\)"):
        P.replace(poisson_ratio=0.2)
    from taichi_softbot.materials import Material
    mats = np.full((2, 1, 1), PASSIVE, np.uint8)
    m = Morphology(mats, palette={PASSIVE: Material(id=PASSIVE, name="soft", poisson_ratio=0.1)},
                 name="low")
    with pytest.raises(SimulationError, match="Poisson ratio in \\[0.25, 0.5\\), got 0.1") as e:
        Simulator(P).run([m], np.zeros((1,) + m.shape))
    assert "\n" not in str(e.value)


def test_node_layout_carries_the_volumetric_term_bit_for_bit():
    """The GPU layout's split step (cell_pass) runs serially on this CPU in the engine's order:
    its traces are the engine's to the last bit, and the term changes them."""
    p = P.replace(settle_time=0.004, duration=0.012)
    shape = (6, 4, 4)
    morphs = [Morphology.with_shell(shape=shape, name="shell"),
              Morphology.block(shape=shape, material=ACTIVE)]
    ph = np.random.default_rng(3).uniform(0, 1, (2,) + shape)
    lattice = Simulator(p).run(morphs, ph)
    nodes = Simulator(p, engine="mass_spring_nodes").run(morphs, ph)
    assert np.allclose(lattice.trace, nodes.trace, rtol=0, atol=1e-14)
    plain = Simulator(p.replace(volumetric_stiffness=False)).run(morphs, ph)
    assert np.abs(plain.trace[:, -1, 1:] - lattice.trace[:, -1, 1:]).max() > 1e-6


@pytest.mark.slow
def test_gradients_carry_the_volumetric_term():
    """With the term on, the hand-written reverse sweep equals Taichi's generated adjoint (to
    rounding; the fitness bit for bit), forward mode equals reverse mode, and both equal
    central differences (400 steps of the physical preset, a mixed 5x3x3 block, batch 2)."""
    from taichi_softbot import grad
    from taichi_softbot.engines.mass_spring import GeneratedMassSpringAdjoint
    from taichi_softbot.grad_check import preset_with_steps
    rng = np.random.default_rng(11)
    mat = np.where(rng.random((5, 3, 3)) < 0.5, ACTIVE, PASSIVE).astype(np.uint8)
    mat[1:, 1, 1] = ACTIVE
    mat[0] = PASSIVE
    morph = Morphology(mat, name="block-5x3x3")
    p = preset_with_steps(P, 400)
    ph = np.random.default_rng(3).random((2,) + morph.shape)
    fit, g, hand = grad.value_and_grad(p, morph, ph, return_runner=True)
    assert hand.eng.n_bulk.to_numpy().min() > 0
    batch = Simulator(p).prepare(morph, ph)
    gen = GeneratedMassSpringAdjoint(p, 2, batch.canvas, hand.steps, None)
    f2, g2, _, _ = gen.value_and_grad(batch, lambda tr, ok: grad.metric_and_grad(p.metric, tr, ok))
    assert np.array_equal(fit, f2)
    assert np.abs(g - g2).max() / np.abs(g2).max() < 1e-10
    d = np.random.default_rng(5).standard_normal((2,) + morph.shape)
    f, dd = grad.jvp(p, morph, ph, d)
    np.testing.assert_allclose(dd, (g * d).sum(axis=(1, 2, 3)), rtol=1e-9)
    h = 1e-5
    fd = (grad.fitness(p, morph, ph[:1] + h * d[:1])
          - grad.fitness(p, morph, ph[:1] - h * d[:1])) / (2 * h)
    np.testing.assert_allclose(dd[0], fd[0], rtol=1e-6)       # measured 4e-9
