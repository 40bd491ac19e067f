"""The Voxelyze-style voxel-body engine: reproduction of the authors' binary, time stepping,
determinism, batch independence, symmetry, conservation and per-pair failure isolation.

Engines are cached per (preset, batch size); most tests reuse the B=3 engines of `paper` and
`paper-clean` through engine-level batches (custom free-end weights) to keep compile time low.
"""
import numpy as np
import pytest

from taichi_softbot import Morphology, Simulator, load_morphology, load_preset
from taichi_softbot.engines.base import NONFINITE, OK, RUNAWAY, BatchInput
from taichi_softbot.engines.voxel_body.setup import build_setup, contact_pairs
from taichi_softbot.materials import PASSIVE
from taichi_softbot.simulator import free_end_weights

L = 0.05
PHIS = (0.0, 0.25, 0.5)
# Authors' Voxelyze on catheter_2, one phase offset everywhere, fitness dz in mm
AUTHORS = {"paper": (4.166, 6.936, 0.690), "paper-clean": (0.227, -0.190, -0.223)}

_SIMS: dict = {}


def sim(name, **changes):
    key = (name, tuple(sorted(changes.items())))
    if key not in _SIMS:
        pr = load_preset(name)
        _SIMS[key] = Simulator(pr.replace(**changes) if changes else pr)
    return _SIMS[key]


def engine_run(s, morphs, phases, weights=None):
    """Run a batch at engine level (custom free-end weights; no input validation)."""
    batch = BatchInput(materials=np.stack([m.materials for m in morphs]),
                       fixed=np.stack([m.fixed for m in morphs]),
                       phases=np.asarray(phases, dtype=np.float64),
                       free_end=np.stack(weights if weights is not None else
                                         [free_end_weights(m, "corner") for m in morphs]))
    return s._engine(batch.batch_size, batch.canvas).run(batch)


def uniform(*phis):
    return np.stack([np.full((20, 8, 8), p) for p in phis])


@pytest.fixture(scope="module")
def fidelity(catheter_2):
    return {name: sim(name).run([catheter_2] * 3, uniform(*PHIS)) for name in AUTHORS}


# ---- time stepping ---------------------------------------------------------------------------
def test_paper_time_step_is_voxelyze_rule(catheter_2):
    dt = sim("paper").time_step(catheter_2)
    assert dt == pytest.approx(3.20293e-3, rel=2e-6)
    # 0.9 / (2 pi sqrt(E L / (rho L^3)))
    assert dt == pytest.approx(0.9 / (2 * np.pi * np.sqrt(5e6 * L / (1e6 * L ** 3))), rel=1e-12)


@pytest.mark.slow
def test_22_steps_and_six_samples(fidelity):
    res = fidelity["paper"]
    assert res.steps == 22
    assert res.trace.shape == (3, 6, 4)
    np.testing.assert_allclose(res.trace[0, :, 0], res.dt * np.array([1, 5, 9, 13, 17, 21]),
                               rtol=1e-12)


# ---- fidelity to the authors' binary ---------------------------------------------------------
@pytest.mark.parametrize("name", ["paper", "paper-clean"])
def test_reproduces_authors_voxelyze_on_catheter_2(fidelity, name):
    ours = fidelity[name].fitness("dz") * 1e3
    ref = np.array(AUTHORS[name])
    assert fidelity[name].status == ["ok"] * 3
    if name == "paper":
        assert np.all(np.abs(ours / ref - 1) < 0.25)
        assert list(np.argsort(ours)) == list(np.argsort(ref))   # same order of the phases
    else:
        assert np.all(np.abs(ours - ref) < 0.1)
    # the published values have 3 decimals: we agree to within their rounding
    assert np.all(np.abs(ours - ref) < 6e-4), ours


# ---- determinism and batch independence --------------------------------------------------------
@pytest.mark.slow
def test_bit_identical_reruns_and_batch_independence(authors, catheter_2, rng):
    s = sim("paper")
    ph = rng.uniform(-1, 1, (3, 20, 8, 8))
    a = s.run(authors, ph)
    b = s.run(authors, ph)
    assert np.array_equal(a.trace, b.trace)
    # three identical pairs give three identical traces
    same = s.run([catheter_2] * 3, np.repeat(ph[1:2], 3, axis=0))
    assert np.array_equal(same.trace[0], same.trace[1])
    assert np.array_equal(same.trace[0], same.trace[2])
    # a pair inside a mixed batch equals the same pair alone, bit for bit
    alone = s.run([catheter_2], ph[1:2])
    assert np.array_equal(alone.trace[0], a.trace[1])
    assert np.array_equal(alone.trace[0], same.trace[0])


def test_simulators_of_one_preset_share_one_engine_and_leave_each_other_no_state(authors, rng):
    """Engines are shared per (preset, batch size, canvas) by the Simulators of a process: a
    second Simulator reuses the first one's fields and kernels, runs through either leave
    nothing behind for the other, and another preset or batch size gets its own engine."""
    p = load_preset("paper")
    a, b = Simulator(p), Simulator(load_preset("paper"))
    canvas = authors[0].shape
    ea = a.engine_for(3, canvas)
    assert b.engine_for(3, canvas) is ea
    assert a.engine_for(2, canvas) is not ea
    assert Simulator(p.replace(bond_damping=2 * p.bond_damping)).engine_for(3, canvas) is not ea
    ph1, ph2 = rng.uniform(-1, 1, (2, 3, 20, 8, 8))
    first = a.run(authors, ph1)
    other = b.run(authors, ph2)
    again = a.run(authors, ph1)
    assert np.array_equal(first.trace, again.trace)
    assert not np.array_equal(first.trace, other.trace)


# ---- physics checks ----------------------------------------------------------------------------
def test_fixed_slab_does_not_move(authors):
    s = sim("paper")
    ws = []
    for m, y in zip(authors, (0, 3, 7)):
        w = np.zeros(m.shape)
        w[0, y, 7] = 1.0                      # a voxel of the clamped x=0 slab
        ws.append(w)
    raw = engine_run(s, authors, uniform(0.25, 0.25, 0.25), ws)
    for b, y in enumerate((0, 3, 7)):
        rest = np.array([0.5, y + 0.5, 7.5]) * L
        assert np.array_equal(raw.trace[b, :, 1:], np.tile(rest, (6, 1)))


def _y_symmetric(m: Morphology) -> Morphology:
    mats = m.materials.copy()
    mats[:, 4:, :] = mats[:, 3::-1, :]
    return Morphology(mats, name="ysym")


def _mirror_asymmetry(s, m, ph):
    """Relative y-mirror asymmetry of the free end's mirror pair and of the centre line."""
    w_hi, w_lo, w_mid = np.zeros(m.shape), np.zeros(m.shape), np.zeros(m.shape)
    w_hi[19, 7, 7] = w_lo[19, 0, 7] = 1.0
    w_mid[19, 3, 7] = w_mid[19, 4, 7] = 0.5   # the centre line of the free end
    raw = engine_run(s, [m] * 3, np.stack([ph] * 3), [w_hi, w_lo, w_mid])
    hi, lo, mid = raw.trace[0, :, 1:], raw.trace[1, :, 1:], raw.trace[2, :, 1:]
    scale = np.abs(hi - hi[0]).max()
    asym = max(np.abs(hi[:, [0, 2]] - lo[:, [0, 2]]).max(),
               np.abs(hi[:, 1] + lo[:, 1] - 8 * L).max(), np.abs(mid[:, 1] - 4 * L).max())
    return scale, asym / scale


def test_y_symmetric_body_moves_y_symmetrically(catheter_2, rng):
    """Voxelyze's beams are written in voxel 1's frame (theta1 = 0, relative rotation for
    voxel 2), so a mirror image is reproduced exactly to first order in the strain and only
    approximately at finite strain: the relative asymmetry scales with the drive amplitude."""
    m = _y_symmetric(catheter_2)
    ph = rng.uniform(-1, 1, (20, 8, 8))
    ph[:, 4:, :] = ph[:, 3::-1, :]
    for name in ("paper", "paper-clean"):               # 14 % strain: below 1 %
        scale, rel = _mirror_asymmetry(sim(name), m, ph)
        assert scale > 1e-4 and rel < 1e-2, (name, scale, rel)
    # 1/1000 of the drive: the geometric nonlinearity is gone, symmetric to ~1e-5
    scale, rel = _mirror_asymmetry(sim("paper-clean", actuation_amplitude=1.44714e-4), m, ph)
    assert scale > 1e-7 and rel < 1e-4, (scale, rel)


def test_no_drive_no_collision_nothing_moves(authors):
    res = sim("paper-clean", actuation_amplitude=0.0).run(authors, uniform(0.1, 0.3, 0.7))
    rest = np.array([19.5, 7.5, 7.5]) * L
    assert np.array_equal(res.trace[:, :, 1:], np.tile(rest, (3, 6, 1)))


def test_collision_envelope_moves_an_undriven_body(authors):
    """Voxelyze's 1.5 L spheres overlap from t = 0 (diagonal surface voxels are 1.41 L apart),
    so with the drive off (no actuated voxel: same E and density, no swelling) the corner still
    rises by 1-2 mm in 0.07 s; without the envelope it stays put."""
    undriven = [m.copy(materials=np.where(m.active, PASSIVE, m.materials).astype(np.uint8))
                for m in authors]
    dz = sim("paper").run(undriven, uniform(0.0, 0.0, 0.0)).fitness("dz") * 1e3
    assert np.all((dz > 0.8) & (dz < 2.5)), dz
    still = sim("paper-clean").run(undriven, uniform(0.0, 0.0, 0.0))
    assert np.all(still.fitness("dz") == 0.0)


@pytest.mark.slow
def test_contact_mode_only_touching_voxels_interact(authors):
    """The physical variant: undriven voxels touch only their bonded neighbours, so nothing
    moves; driven, the contact list is built and rebuilt like Voxelyze's and results stay
    finite (and differ from the envelope's, which pushes diagonal voxels apart)."""
    undriven = [m.copy(materials=np.where(m.active, PASSIVE, m.materials).astype(np.uint8))
                for m in authors]
    s = sim("paper", self_collision="contact")
    assert np.all(s.run(undriven, uniform(0.0, 0.0, 0.0)).fitness("dz") == 0.0)
    res = s.run(authors, uniform(0.25, 0.25, 0.25))
    env = sim("paper").run(authors, uniform(0.25, 0.25, 0.25))
    assert res.status == ["ok"] * 3
    assert np.all(np.abs(res.fitness("dz") - env.fitness("dz")) > 1e-4)


def test_momentum_conserved_unclamped(catheter_2):
    """Bond and contact forces come in opposite pairs and the ground damping is linear in the
    velocity, so an unclamped body that starts at rest keeps zero total momentum (to rounding)
    while its voxels move."""
    s = sim("paper")
    free = catheter_2.copy(fixed_region=np.zeros(catheter_2.shape, dtype=bool))
    raw = engine_run(s, [free] * 3, uniform(*PHIS))
    eng = s._engine(3, free.shape)
    mom = eng.mom.to_numpy()[eng.final_slot][:, :free.n_voxels]   # state is [slot, b, v]
    per_voxel = np.abs(mom).max()
    assert per_voxel > 1.0                                 # voxels carry real momentum (kg m/s)
    assert np.abs(mom.sum(axis=1)).max() < 1e-9 * per_voxel * free.n_voxels
    assert np.all(raw.status == OK)


@pytest.mark.slow
def test_cantilever_sag_matches_euler_bernoulli():
    """A clamped chain of 10 passive voxels (1 cm, tissue density) under gravity: Voxelyze's
    bonds are Euler-Bernoulli beam elements between voxel centres, so the static tip sag is
    that of a massless beam carrying the voxels' weights m g at x_i = i L (i = 1..9) from the
    clamped voxel's centre: sum m g x_i^2 (3 x_9 - x_i) / (6 E I), I = L^4 / 12 (2.225 mm).
    The damped approach to rest is geometric; its limit is extrapolated (Aitken)."""
    n, Lc, E, rho, g = 10, 0.01, 5e6, 1000.0, 9.81
    p = load_preset("paper").replace(voxel_size=Lc, density=rho, gravity=g, global_damping=0.0125,
                                     self_collision="off", actuation_amplitude=0.0,
                                     duration=0.15, sample_interval=0.01, free_end=[n - 1, 0, 0])
    m = Morphology(np.ones((n, 1, 1), np.uint8), name="chain")
    res = Simulator(p).run([m], np.zeros((1, n, 1, 1)))
    z = res.trace[0, :, 3] - 0.5 * Lc
    x = np.arange(1, n) * Lc
    theory = -np.sum(rho * Lc ** 3 * g * x ** 2 * (3 * x[-1] - x) / (6 * E * Lc ** 4 / 12))
    d1, d2 = z[-2] - z[-3], z[-1] - z[-2]
    assert d1 < 0 and d2 < 0 and abs(d2) < abs(d1)          # still sinking, ever slower
    limit = z[-1] - d2 * d2 / (d2 - d1)
    assert limit / theory == pytest.approx(1.0, abs=5e-3), (limit, theory)


# ---- failure isolation -------------------------------------------------------------------------
def test_nonfinite_pair_is_frozen_and_isolated(authors, catheter_2):
    """The Simulator rejects NaN phases; at engine level a NaN phase makes that pair's voxel
    size NaN at the end of step 1, which fails it at t = dt. Only that pair fails."""
    s = sim("paper")
    ph = uniform(0.25, 0.25, 0.5)
    x, y, z = np.argwhere(authors[1].active)[0]
    ph[1, x, y, z] = np.nan                                 # one actuated voxel
    raw = engine_run(s, authors, ph)
    assert list(raw.status) == [OK, NONFINITE, OK]
    assert raw.fail_time[1] == pytest.approx(raw.dt)
    assert np.isnan(raw.fail_time[[0, 2]]).all()
    ref = engine_run(s, [authors[0], catheter_2, authors[2]], uniform(0.25, 0.0, 0.5))
    assert np.array_equal(raw.trace[[0, 2]], ref.trace[[0, 2]])
    with pytest.raises(Exception, match="NaN"):
        s.run(authors, ph)


def test_runaway_pair_is_reported(authors):
    """A pair whose voxels move more than runaway_limit * L is stopped with status RUNAWAY;
    an undriven pair of the same batch is unaffected."""
    s = sim("paper-clean", runaway_limit=0.02)            # 1 mm
    block = Morphology.with_shell(fill=PASSIVE, name="passive")
    res = s.run([authors[1], block, authors[2]], uniform(0.25, 0.25, 0.25))
    assert res.status_code[1] == OK
    assert res.status_code[0] == RUNAWAY and res.status_code[2] == RUNAWAY
    assert np.isnan(res.fitness("dz")[[0, 2]]).all()
    assert res.fitness("dz")[1] == 0.0


# ---- setup (numpy) -----------------------------------------------------------------------------
def test_bonds_skip_fixed_pairs_and_surface_rule():
    mats = np.ones((3, 3, 3), dtype=np.uint8)
    fixed = np.zeros((3, 3, 3), dtype=bool)
    fixed[0] = True
    s = build_setup(mats, fixed)
    assert s.nb == 3 * 2 * 9 - 2 * 2 * 3             # 54 face pairs, 12 inside the clamped slab
    assert not any(s.fixed[a] and s.fixed[b] for a, b, _ in s.bonds)
    centre = np.flatnonzero((s.coords == 1).all(axis=1))[0]
    assert not s.surface[centre] and s.surface.sum() == 26
    assert s.surface[s.fixed].all()


def test_envelope_candidates_diagonal_across_empty_cell():
    """A ring around an empty cell with one corner missing: the two voxels diagonal across the
    missing corner are 6 bond hops apart and sqrt(2) L apart, the only contact pair."""
    mats = np.zeros((3, 3, 1), dtype=np.uint8)
    for x, y in [(0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (1, 0)]:
        mats[x, y, 0] = 1
    s = build_setup(mats, np.zeros_like(mats, dtype=bool))
    pos = (s.coords + 0.5) * L
    pairs = contact_pairs(s, pos, np.full(s.nv, L), L, "envelope")
    got = {tuple(map(tuple, s.coords[list(p)][:, :2])) for p in pairs}
    assert got == {((1, 0), (0, 1))}


@pytest.mark.parametrize("mode", ["envelope", "contact"])
def test_kernel_list_rebuild_equals_the_numpy_rule_and_falls_back_past_the_margin(mode):
    """_relist filters the rest-state candidates in a kernel; its lists must be the k-d tree
    rule's (contact_pairs) exactly, for a pair moved a little (kernel) and for one with a voxel
    moved past half an edge (code 1: the numpy fallback)."""
    from taichi_softbot.engines.voxel_body import COLLISION_MODES
    from taichi_softbot.engines.voxel_body.setup import partner_lists

    s = sim("paper", self_collision=mode)
    cat = load_morphology("catheter_2")
    morphs = [cat, Morphology.with_shell(name="shell")]
    batch = s.prepare(morphs, np.zeros((2,) + cat.shape))
    eng = s._engine(2, batch.canvas)
    setups = eng._load(batch)
    eng._reset(3)
    code = COLLISION_MODES[mode]
    eng._rebuild(setups, np.arange(2), code, first=True)
    rng = np.random.default_rng(7)
    pos, sc = eng.pos.to_numpy(), eng.s.to_numpy()
    for b, su in enumerate(setups):
        pos[0, b, :su.nv] += rng.normal(0, 0.08 * L, (su.nv, 3))
        sc[0, b, :su.nv] = L * rng.uniform(0.9, 1.15, su.nv)
    pos[0, 1, 5] += [0.6 * L, 0.0, 0.0]                      # past LIST_MARGIN / 2
    eng.pos.from_numpy(pos)
    eng.s.from_numpy(sc)
    eng._rebuild(setups, np.arange(2), code, first=False, slot=0)
    assert list(eng.relist_code.to_numpy()) == [0, 1]
    cstart, cidx = eng.cstart.to_numpy(), eng.cidx.to_numpy()
    for b, su in enumerate(setups):
        want_st, want = partner_lists(contact_pairs(su, pos[0, b, :su.nv], sc[0, b, :su.nv], L,
                                                    mode), su.nv)
        assert np.array_equal(cstart[b, :su.nv + 1], want_st)
        assert np.array_equal(cidx[b, :len(want)], want)
        assert len(want) > 0
