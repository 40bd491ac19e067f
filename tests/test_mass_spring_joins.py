"""Face joins of the mass_spring lattice (engines/mass_spring/joins.py): voxels that touch only
along an edge or at a corner get their own node copies there, so they are not joined; a body
without such contacts keeps the corner-node lattice bit for bit; the joined topology is the
FE reference's (validation/mesh.py, `joins="face"`)."""
import numpy as np
import pytest

from taichi_softbot import Morphology, Simulator, load_preset
from taichi_softbot.engines.mass_spring.joins import (corner_nodes, extra_node_capacity,
                                                      extra_spring_capacity)
from taichi_softbot.engines.mass_spring.lattice import build_lattice
from taichi_softbot.errors import PresetError
from taichi_softbot.materials import ACTIVE, PASSIVE
from taichi_softbot.simulator import free_end_weights

P = load_preset("physical")


def pair(second):
    """Voxel (0, 0, 0), clamped (the x = 0 slab), and a voxel at `second` touching it along
    an edge ((1, 1, 0)) or at a corner ((1, 1, 1)) only."""
    m = np.zeros((2, 2, 2), np.uint8)
    m[0, 0, 0] = PASSIVE
    m[second] = PASSIVE
    return Morphology(m, name="pair")


def lattice(morph, preset, phases=None):
    ph = np.zeros(morph.shape) if phases is None else phases
    return build_lattice(morph.materials, morph.fixed, ph,
                         free_end_weights(morph, preset.free_end), preset)


@pytest.mark.parametrize("second, shared", [((1, 1, 0), 2), ((1, 1, 1), 1)])
@pytest.mark.parametrize("n", [1, 2])
def test_edge_and_corner_contacts_get_their_own_nodes(second, shared, n):
    # the voxels' own nodes: (n + 1)^3 each; joined at all shared points, the edge contact
    # shares n + 1 of them (the edge's), the corner contact 1
    on_edge = (n + 1) if shared == 2 else 1
    m = pair(second)
    face = lattice(m, P.replace(nodes_per_edge=n))
    every = lattice(m, P.replace(nodes_per_edge=n, joins="all"))
    assert (face.mass > 0).sum() == 2 * (n + 1) ** 3
    assert (every.mass > 0).sum() == 2 * (n + 1) ** 3 - on_edge
    assert len(face.mass) == face.n_grid + on_edge and len(every.mass) == every.n_grid
    # each voxel's mass stays on its own nodes, and no spring joins the two voxels' nodes
    own = [set(face.corner_ids[face.cells[:, 0] < n].ravel()),
           set(face.corner_ids[face.cells[:, 0] >= n].ravel())]
    assert not own[0] & own[1]
    for i, j in face.springs:
        assert (i in own[0]) == (j in own[0])
    assert face.mass.sum() == pytest.approx(2 * P.voxel_mass)
    # the further copies sit exactly at the points the two voxels share
    shared_nodes = set(every.corner_ids[every.cells[:, 0] < n].ravel()) & set(
        every.corner_ids[every.cells[:, 0] >= n].ravel())
    want = np.sort(every.x0[sorted(shared_nodes)], axis=0)
    np.testing.assert_array_equal(np.sort(face.x0[face.n_grid:], axis=0), want)


def test_a_voxel_held_by_an_edge_contact_alone_falls_freely():
    """Gravity on, clamp on voxel (0, 0, 0): face-joined, the voxel touching it along an edge
    falls like a free body (z = -g t (t + dt) / 2, symplectic Euler, no drag); joined at the
    shared edge it hangs from the clamp. With the material's dashpots at the preset's time
    step (~3,100 steps): their explicit limit is set by a lone cell (lattice.KV_RATE), at the
    old rule's step it blew up within ~200 steps."""
    m = pair((1, 1, 0))
    p = P.replace(settle_time=0.0, duration=0.02, sample_interval=0.005, fluid_density=0.0,
                  free_end=[1, 1, 0])
    assert p.material_viscosity > 0
    free = Simulator(p).run(m, np.zeros(m.shape))
    held = Simulator(p.replace(joins="all")).run(m, np.zeros(m.shape))
    t = free.trace[0, :, 0]
    dz = free.trace[0, :, 3] - 0.005                  # rest centre (1.5, 1.5, 0.5) L
    np.testing.assert_allclose(dz, -P.gravity * t * (t + free.dt) / 2, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(free.trace[0, :, 1:3], 0.015, rtol=1e-12)
    hz = held.trace[0, :, 3] - 0.005
    assert np.abs(hz).max() < 1e-2 * abs(dz[-1]) and abs(dz[-1]) > 1e-3


def solid(shape=(5, 3, 3), seed=4):
    rng = np.random.default_rng(seed)
    mats = np.where(rng.random(shape) < 0.5, ACTIVE, PASSIVE).astype(np.uint8)
    return Morphology(mats, name="solid"), rng.random((1,) + shape)


@pytest.mark.parametrize("n", [1, 2])
def test_a_solid_body_is_the_corner_lattice_bit_for_bit(n):
    """No edge or corner contact: the face-joined lattice is the corner-node one (joins
    "all": one node per lattice point, springs along the stencil to higher nodes), array for
    array, and a driven run under gravity gives the same trace and frames bit for bit."""
    m, ph = solid((4, 2, 2) if n == 2 else (5, 3, 3))
    p = P.replace(settle_time=0.0, duration=0.004, sample_interval=0.001, nodes_per_edge=n)
    a, f = lattice(m, p.replace(joins="all"), ph[0]), lattice(m, p, ph[0])
    for name in ("x0", "mass", "fixed", "weight", "area_pos", "area_neg", "springs", "k", "c",
                 "l0", "act_sin", "act_cos", "c_mat", "corner_ids", "voxel_spring"):
        assert np.array_equal(getattr(a, name), getattr(f, name)), name
    assert len(a.mass) == a.n_grid
    ra = Simulator(p.replace(joins="all")).run(m, ph, record_frames=3)
    rf = Simulator(p).run(m, ph, record_frames=3)
    assert np.array_equal(ra.trace, rf.trace) and np.array_equal(ra.frames, rf.frames)
    assert np.abs(rf.trace[0, -1, 1:] - rf.trace[0, 0, 1:]).max() > 1e-6   # it moved


def test_capacity_holds_the_worst_morphology():
    """A 3D checkerboard has 4 face-separate cells around every inner lattice point and 2
    around every canvas-face point: the most node copies and edge springs a canvas can need,
    and the engine's fields hold them."""
    shape = (4, 3, 3)
    idx = np.indices(shape).sum(axis=0)
    filled = idx % 2 == 0
    _, _, point = corner_nodes(filled, "face")
    n_grid = 5 * 4 * 4
    assert len(point) - n_grid == extra_node_capacity(shape, "face")
    m = Morphology(np.where(filled, PASSIVE, 0).astype(np.uint8), name="checker")
    lat = lattice(m, P)
    # springs: 24 per voxel whose ends are not both clamped, no two voxels share one
    n_vox = int(filled.sum())
    assert len(lat.k) <= 24 * n_vox
    assert len(lat.k) <= n_grid * 9 + extra_spring_capacity(shape, "face")
    res = Simulator(P.replace(settle_time=0.0, duration=0.002, material_viscosity=0.0)).run(
        m, np.zeros(shape))
    assert res.ok.all()


def test_bad_joins_are_refused_in_one_line():
    with pytest.raises(PresetError, match="joins must be 'face' or 'all'"):
        P.replace(joins="edges")


def test_the_lattice_joins_what_the_fe_reference_joins():
    """The FE test body of tests/test_fem_joins.py (an upper bar touching a lower one along
    edges, joined to it by one bridge voxel): sharing the edge nodes props the upper bar, in
    the lattice as in the FE model. The lattice (n = 2, linearised: validation/lattice_linear)
    softens by not joining them as the FE reference does (measured: lattice +6.6%, FE n = 1
    +7.4%), and its face-joined sag is within 15% of the FE's (-0.239 against -0.273 mm; the
    1x1 bars are what the coarse lattice resolves worst)."""
    pytest.importorskip("skfem")
    from taichi_softbot.validation.lattice_linear import linear_lattice
    from test_fem_joins import edge_joined, sag

    m = edge_joined()

    def lat_sag(joins):
        lin = linear_lattice(m, np.zeros(m.shape), P.replace(joins=joins, nodes_per_edge=2))
        return lin.static_z(lin.gravity(P.gravity))

    lf, la = lat_sag("face"), lat_sag("all")
    ff, fa = sag(m, 1, "face"), sag(m, 1, "all")
    assert lf / la - 1 == pytest.approx(ff / fa - 1, abs=0.02)
    assert lf / la - 1 > 0.04
    assert lf / ff - 1 == pytest.approx(0, abs=0.15)


@pytest.mark.slow
def test_catheter_2_bends_under_its_drive_like_the_face_joined_continuum():
    """catheter_2, every active voxel at peak expansion, gravity off (the `actuated_tip` of
    benchmarks/validate_fem.py): the FE reference joined across faces bends the tip by
    -1.54 mm in z (n = 1; -1.62 mm at n = 2), joined at every shared vertex by -0.015 mm.
    The physical preset's engine now bends it the face-joined way (measured -1.10 mm; n = 1
    lattice, the rest of the gap being its resolution of one-voxel members), where the corner
    lattice gives +0.026 mm."""
    pytest.importorskip("skfem")
    from taichi_softbot.library import load_set, set_members
    from taichi_softbot.validation.cases import fem_quantities, project_quantities

    m = dict(zip(set_members("authors"), load_set("authors")))["catheter_2"]
    fem = fem_quantities(m, P, 1, "hexs2", modes=1, joins="face")["actuated_tip"]
    out, _ = project_quantities({"c2": m}, P, quantities=("actuated_tip",))
    face = out["c2"]["actuated_tip"]
    old, _ = project_quantities({"c2": m}, P.replace(joins="all"), quantities=("actuated_tip",))
    corner = old["c2"]["actuated_tip"]
    assert fem[2] < -1e-3
    assert 0.6 < face[2] / fem[2] < 1.1
    assert abs(corner[2]) < 0.05 * abs(fem[2])
    assert face[0] / fem[0] - 1 == pytest.approx(0, abs=0.02)     # the elongation, x


def upper_bar():
    """A passive bar along x (y = z = 0) and an active bar above it (y = z = 1) that touches
    it only along edges, held by the clamp slab (x = 0) through (0, 0, 1) and (0, 1, 1)."""
    m = np.zeros((5, 2, 2), np.uint8)
    m[:, 0, 0] = PASSIVE
    m[0, :, 1] = PASSIVE
    m[1:, 1, 1] = ACTIVE
    return Morphology(m, name="upper_bar")


@pytest.mark.slow
def test_gradients_on_a_split_lattice_match_forward_mode_and_differences():
    """On a lattice with node copies (4 edge contacts, 4 further nodes) the adjoint needs no
    layout of its own: the reverse-mode gradient (hand-written sweep) dotted with random
    directions equals forward mode and central differences, 1000 steps of `physical`."""
    from taichi_softbot import grad
    from taichi_softbot.grad_check import preset_with_steps
    m = upper_bar()
    lat = lattice(m, P)
    assert len(lat.mass) - lat.n_grid == 4
    p = preset_with_steps(P, 1000)
    rng = np.random.default_rng(7)
    ph = rng.random((1,) + m.shape)
    d = rng.standard_normal((1,) + m.shape)
    f, g = grad.value_and_grad(p, m, ph)
    fj, dd = grad.jvp(p, m, ph, d)
    assert np.array_equal(f, grad.fitness(p, m, ph))
    assert fj[0] == pytest.approx(f[0], rel=1e-12, abs=0)
    assert abs(dd[0]) > 1e-8
    np.testing.assert_allclose(dd[0], (g[0] * d[0]).sum(), rtol=1e-9)
    h = 1e-5
    fd = (grad.fitness(p, m, ph + h * d) - grad.fitness(p, m, ph - h * d)) / (2 * h)
    np.testing.assert_allclose(dd[0], fd[0], rtol=1e-4)
