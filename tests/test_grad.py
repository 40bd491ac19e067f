"""Phase gradients (taichi_softbot.grad) against central differences of the forward simulator,
segment checkpointing against one segment, forward mode against reverse mode, metric adjoints,
and the gradient optimisers. Engines: voxel_body (paper) and mass_spring (physical)."""
import json

import numpy as np
import pytest

from taichi_softbot.errors import SoftbotError
from taichi_softbot.morphology import Morphology


@pytest.mark.slow
def test_gradcheck_paper_small(small, tmp_path, capsys):
    """`gradcheck --json` on a 6x3x3 random morphology in the paper preset (contacts on):
    autodiff within 1e-4 of central differences, and the sensitivity map written."""
    from taichi_softbot.cli import main
    from taichi_softbot.formats import write_morphology
    path = tmp_path / "small.json"
    write_morphology(small, path)
    rc = main(["gradcheck", "--morphology", str(path), "--preset", "paper", "--directions", "3",
               "--voxels", "3", "--json", "--out", str(tmp_path / "sens")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["preset"] == "paper" and out["directions"] == 3
    assert out["smooth_checks"] >= 4 and out["max_rel_error"] < 1e-4, out
    assert any(abs(r["autodiff"]) > 1e-6 for r in out["checks"])     # not a zero gradient
    g = np.load(tmp_path / "sens" / "sensitivity.npy")
    assert g.shape == small.shape and np.abs(g).max() > 0
    assert np.all(g[~small.active] == 0.0)
    rc = main(["gradcheck", "--morphology", str(path), "--directions", "0", "--voxels", "0"])
    assert rc == 2


@pytest.mark.slow
def test_batched_checkpointed_gradient_matches_single_pairs(small):
    """A batch of 2 pairs back-propagated in 5-step checkpointed segments (22 steps: 5
    segments, 4 recomputed) gives each pair's one-segment single-pair gradient, and the same
    fitness as the Simulator bit for bit."""
    from taichi_softbot import grad
    rng = np.random.default_rng(1)
    ph = rng.random((2,) + small.shape)
    fit, g = grad.value_and_grad("paper", small, ph, segment=5)
    assert np.array_equal(fit, grad.fitness("paper", small, ph))
    for b in range(2):
        f1, g1 = grad.value_and_grad("paper", small, ph[b:b + 1])
        assert f1[0] == fit[b]
        np.testing.assert_allclose(g[b], g1[0], rtol=1e-11, atol=1e-18)


@pytest.fixture(scope="module")
def hollow():
    """6x4x4 with a cavity and a slot: voxels across them face each other unbonded, so the
    self-collision forces act within the paper's 22 steps."""
    rng = np.random.default_rng(4)
    mat = np.where(rng.random((6, 4, 4)) < 0.5, 3, 1).astype(np.uint8)
    mat[2:5, 1:3, 1:3] = 0
    mat[1:6, 2, :] = 0
    return Morphology(mat, name="hollow-6x4x4")


# touching cubes need a large drive to touch in 22 steps: both contact modes are checked at
# this amplitude, so that they share one contact-free reference gradient
CONTACT_AMPLITUDE = 0.45


@pytest.fixture(scope="module")
def hollow_no_contacts(hollow):
    """(paper preset at CONTACT_AMPLITUDE, phases, its gradient with self-collision off)."""
    import dataclasses

    from taichi_softbot import grad
    from taichi_softbot.preset import load_preset
    p = dataclasses.replace(load_preset("paper"), actuation_amplitude=CONTACT_AMPLITUDE)
    ph = np.random.default_rng(2).random((1,) + hollow.shape)
    _, g_off = grad.value_and_grad(dataclasses.replace(p, self_collision="off"), hollow, ph)
    return p, ph, g_off


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["envelope", "contact"])
def test_contact_adjoint_matches_taichis_generated_one(hollow, hollow_no_contacts, mode,
                                                        monkeypatch):
    """voxel_body's hand-written contact adjoint (each voxel gathers from its partner list)
    gives Taichi's generated adjoint of the contact kernel to rounding, in both contact modes,
    where the contacts change the gradient."""
    import dataclasses

    from taichi_softbot import grad
    from taichi_softbot.engines.voxel_body.engine import VoxelBodyEngine
    base, ph, g_off = hollow_no_contacts
    p = dataclasses.replace(base, self_collision=mode)
    fit, g = grad.value_and_grad(p, hollow, ph)
    scale = np.abs(g).max()
    assert np.abs(g - g_off).max() > 1e-3 * scale          # the contacts matter here
    monkeypatch.setattr(VoxelBodyEngine, "generated_contact_adjoint", True)
    fit_gen, g_gen = grad.value_and_grad(p, hollow, ph)
    assert np.array_equal(fit, fit_gen)
    np.testing.assert_allclose(g, g_gen, rtol=1e-10, atol=1e-12 * scale)


def test_metric_adjoints_match_differences():
    from taichi_softbot.grad import metric_and_grad
    rng = np.random.default_rng(3)
    tr = rng.standard_normal((2, 5, 4))
    ok = np.array([True, True])
    for name in ("dz", "yz_distance", "max_dz"):
        f, g = metric_and_grad(name, tr, ok)
        d = rng.standard_normal(tr.shape)
        h = 1e-7
        fd = (metric_and_grad(name, tr + h * d, ok)[0]
              - metric_and_grad(name, tr - h * d, ok)[0]) / (2 * h)
        np.testing.assert_allclose((g * d).sum(axis=(1, 2)), fd, rtol=1e-6)
    with pytest.raises(SoftbotError):
        metric_and_grad("no-such-metric", tr, ok)


def test_gradient_errors_are_one_line(small):
    from taichi_softbot import grad
    from taichi_softbot.preset import load_preset
    fluid = load_preset("physical").replace(engine="mpm_fluid")
    with pytest.raises(SoftbotError, match="no gradient for the 'mpm_fluid' engine"):
        grad.value_and_grad(fluid, small, np.zeros(small.shape))
    with pytest.raises(SoftbotError, match="segment"):
        grad.value_and_grad("paper", small, np.zeros(small.shape), segment=0)
    with pytest.raises(SoftbotError, match="no forward-mode derivative for the 'voxel_body'"):
        grad.jvp("paper", small, np.zeros(small.shape), np.ones(small.shape))
    with pytest.raises(SoftbotError, match="direction must be"):
        grad.jvp("physical", small, np.zeros(small.shape), np.ones((2, 2, 2)))


# ---- mass_spring (the physical preset's engine) ----------------------------------------------
@pytest.fixture(scope="module")
def block():
    """5x3x3, x=0 slab passive and fixed, an active core and a random active half elsewhere."""
    rng = np.random.default_rng(11)
    mat = np.where(rng.random((5, 3, 3)) < 0.5, 3, 1).astype(np.uint8)
    mat[1:, 1, 1] = 3
    mat[0] = 1
    return Morphology(mat, name="block-5x3x3")


@pytest.mark.slow
def test_gradcheck_physical_mass_spring(block, tmp_path, capsys):
    """`gradcheck --preset physical --steps 1000 --json` (the mass_spring engine, its
    Kelvin-Voigt dashpot pass included): the cut drops the 0.1 s settle, so the drive acts over
    the whole 6.4 ms window (1000 steps of 6.36e-6 s); autodiff within 1e-4
    of central differences along random directions and single voxels; the gradient's fitness
    is the Simulator's, bit for bit."""
    from taichi_softbot import grad
    from taichi_softbot.cli import main
    from taichi_softbot.formats import write_morphology
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    path = tmp_path / "block.json"
    write_morphology(block, path)
    rc = main(["gradcheck", "--morphology", str(path), "--preset", "physical", "--steps", "1000",
               "--directions", "3", "--voxels", "3", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["engine"] == "mass_spring" and out["settle_time"] == 0.0
    assert out["total_time"] > 0.006                       # 1000 steps of 6.36e-6 s
    assert out["smooth_checks"] >= 4 and out["max_rel_error"] < 1e-4, out
    assert min(abs(r["finite_difference"]) for r in out["checks"]) > 1e-3 * out["grad_max_abs"]
    p = preset_with_steps(load_preset("physical"), 1000)
    ph = np.random.default_rng(0).random((1,) + block.shape)
    fit, g = grad.value_and_grad(p, block, ph)
    assert np.array_equal(fit, grad.fitness(p, block, ph))
    assert np.all(g[0][~block.active] == 0.0) and np.abs(g[0][block.active]).min() > 0


@pytest.mark.slow
def test_mass_spring_checkpoints_batches_and_failures(block):
    """A batch of 3 back-propagated in 7-step checkpointed segments (143 segments, 142 of them
    recomputed from their checkpoints) gives each pair's one-segment single-pair gradient and
    the Simulator's fitness; the third pair runs away (a runaway limit between the pairs'
    largest displacements, 0.31 L and 0.42 L: the drive starts at full amplitude) and gets
    NaN without changing the others'."""
    from taichi_softbot import grad
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    other = Morphology(np.where(block.materials == 3, 1, 3).astype(np.uint8), name="swap")
    p = preset_with_steps(load_preset("physical"), 1000).replace(runaway_limit=0.36)
    rng = np.random.default_rng(2)
    ph = rng.random((3,) + block.shape)
    ph[2] = ph[1]
    ph[1] = rng.random(block.shape)
    morphs = [block, block, other]
    fit, g, runner = grad.value_and_grad(p, morphs, ph, segment=7, return_runner=True)
    assert runner.n_seg == 143 and runner.ckpt is not None
    sim = grad.fitness(p, morphs, ph)
    assert np.isnan(sim[2]) and np.isnan(fit[2]) and np.isnan(g[2]).all()
    assert np.array_equal(fit[:2], sim[:2])
    for b in range(2):
        f1, g1 = grad.value_and_grad(p, morphs[b], ph[b:b + 1])
        assert f1[0] == fit[b]
        np.testing.assert_allclose(g[b], g1[0], rtol=1e-10, atol=1e-20)


@pytest.mark.slow
def test_mass_spring_jvp_matches_reverse_mode_and_differences(block):
    """Forward mode (grad.jvp, a batch of 2): the directional derivatives equal the
    reverse-mode gradients dotted with the directions, and central differences; its fitness
    (the split step kernels, run serially) is the Simulator's to rounding (bit for bit
    without a Kelvin-Voigt material: the split step adds the material dashpots in their own
    pass, the fused step inside each spring's force)."""
    from taichi_softbot import grad
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    p = preset_with_steps(load_preset("physical"), 1000)
    rng = np.random.default_rng(5)
    ph = rng.random((2,) + block.shape)
    d = rng.standard_normal((2,) + block.shape)
    f, dd = grad.jvp(p, block, ph, d)
    assert np.all(np.abs(dd) > 1e-8)
    for b in range(2):
        f1, g1 = grad.value_and_grad(p, block, ph[b:b + 1])
        assert f[b] == pytest.approx(f1[0], rel=1e-12, abs=0)
        np.testing.assert_allclose(dd[b], (g1[0] * d[b]).sum(), rtol=1e-9)
    h = 1e-5
    fd = (grad.fitness(p, block, ph[:1] + h * d[:1])
          - grad.fitness(p, block, ph[:1] - h * d[:1])) / (2 * h)
    np.testing.assert_allclose(dd[0], fd[0], rtol=1e-4)


@pytest.mark.slow
def test_mass_spring_gradient_with_floor_and_self_collision():
    """Floor contact with friction and Voxelyze's envelope self-collision are differentiated
    too: a flat hook on the floor (its nodes sink below it) whose tip overlaps its base
    diagonally at rest (a contact from the first step); autodiff within 1e-4 of central
    differences."""
    from taichi_softbot import grad
    from taichi_softbot.grad_check import gradcheck, preset_with_steps
    from taichi_softbot.preset import load_preset
    mat = np.zeros((4, 3, 1), np.uint8)
    for x, y in [(1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (2, 2), (1, 1)]:
        mat[x, y, 0] = 3
    mat[0, 0, 0] = 1
    hook = Morphology(mat, name="hook")
    p = preset_with_steps(load_preset("physical").replace(floor=True, floor_height=0.0,
                                                           self_collision="envelope"), 600)
    ph = np.random.default_rng(3).random(hook.shape)
    res = gradcheck(p, hook, ph, np.random.default_rng(4), directions=3, voxels=3, h=1e-6)
    assert res["smooth_checks"] >= 4 and res["max_rel_error"] < 1e-4, res
    _, _, runner = grad.value_and_grad(p, hook, ph[None], return_runner=True)
    eng = runner.eng
    assert eng.positions()[0, :, 2].min() < -1e-7          # below the floor at the end
    # the (1, 1) - (2, 2) voxels: centres sqrt(2) L apart, within the 1.5 L envelope reach
    cand = eng.cand.to_numpy()[0, :eng.n_cand.to_numpy()[0]]
    corner = np.stack(np.unravel_index(eng.sv_node.to_numpy()[0], (5, 4, 2)), axis=1)
    gap = np.linalg.norm(corner[cand[:, 0]] - corner[cand[:, 1]], axis=1)
    assert len(cand) > 0 and gap.min() < 1.5


def test_gradient_optimiser_ascends_a_known_objective():
    """Adam on f(x) = -|x - c|^2 reaches c; a plateau triggers a restart; an evaluation
    without the gradient the optimiser declared it needs is a one-line error (the optimiser
    itself imports no physics)."""
    from evolution.gradient import GradientConfig, GradientOptimizer
    from evolution.optimizer import Evaluation
    from evolution.registry import OPTIMIZERS
    assert OPTIMIZERS.get("gradient") is GradientOptimizer
    shape = (2, 2, 2)
    c = np.linspace(0.1, 0.8, 8).reshape(shape)
    opt = GradientOptimizer(GradientConfig(lr=0.05, patience=500), np.random.default_rng(0),
                            genome_size=8)
    assert opt.need.grad and opt.need.decoder is None and opt.need.population

    def evaluate(genomes):
        ph = genomes[0].reshape(shape[::-1]).transpose(2, 1, 0)
        return Evaluation([-float(((ph - c) ** 2).sum())], (-2 * (ph - c))[None, None],
                          ph[None, None])

    with pytest.raises(SoftbotError, match="needs gradients") as err:
        opt.tell([evaluate(opt.ask()).fitness[0]])
    assert "\n" not in str(err.value)
    for _ in range(300):
        opt.tell(evaluate(opt.ask()))
    assert opt.best[1] > -1e-4 and opt.generation == 300
    opt2 = GradientOptimizer(GradientConfig(patience=3), np.random.default_rng(0), genome_size=8)
    for _ in range(8):
        ev = evaluate(opt2.ask())
        opt2.tell(Evaluation([0.0], ev.grad, ev.phases))    # never improves after the first
    assert opt2.restarts >= 1


def test_neat_gradient_keeps_a_refined_copy():
    """neat+gradient: NEAT evolves as usual; every `every` generations the champion's decoded
    phases are refined by Adam on a known objective and kept beside the genome. The refinement
    is a sequence of asks within the generation: the champion genome, then phase arrays."""
    from evolution.decoders import CPPNDecoder, PhasesDecoder
    from evolution.gradient import NEATGradient, NEATGradientConfig
    from evolution.optimizer import Evaluation
    from evolution.registry import OPTIMIZERS
    assert OPTIMIZERS.get("neat+gradient") is NEATGradient
    m = Morphology(np.full((3, 2, 2), 3, np.uint8), name="tiny")
    decoders = {None: CPPNDecoder(m.shape), "phases": PhasesDecoder(m.shape)}
    opt = NEATGradient(NEATGradientConfig(neat={"pop_size": 8}, every=2, steps=20, lr=0.05),
                       np.random.default_rng(0), **decoders[None].optimizer_kwargs())
    c = 0.3

    def objective(ph):
        return -((np.asarray(ph) - c) ** 2).sum(axis=(1, 2, 3, 4))

    asks = []
    for g in range(4):
        while True:
            need = opt.need
            gs = opt.ask()
            ph = decoders[need.decoder].decode(gs, [m], opt)
            asks.append((g, need.decoder, need.grad, need.population, len(gs)))
            opt.tell(Evaluation(objective(ph), -2 * (ph - c) if need.grad else None, ph))
            if opt.generation > g:
                break
    # generations 1 and 3 end with a refinement: the champion, then 20 Adam iterates
    refine = [(None, True, False, 1)] + [("phases", True, False, 1)] * 20
    assert [a[1:] for a in asks] == ([(None, False, True, 8)] * 2 + refine
                                     + [(None, False, True, 8)] * 2 + refine)
    assert opt.grad_evals == 40 and opt.neat.generation == 4
    genome, best = opt.best
    assert opt.refined is not None and opt.refined.shape == (1,) + m.shape
    assert opt.refined_fitness > best                       # refinement improved on NEAT
    phases, fit = opt.offered_champion()
    assert fit == opt.refined_fitness and phases.shape == (1,) + m.shape
    d = opt.genome_to_dict(genome)
    assert d["refined_fitness"] == opt.refined_fitness and "refined_phases" in d
