"""Phase gradients (taichi_softbot.grad) against central differences of the forward simulator,
segment checkpointing against one segment, metric adjoints, and the gradient optimisers."""
import json

import numpy as np
import pytest

from taichi_softbot.errors import SoftbotError
from taichi_softbot.morphology import Morphology


@pytest.fixture(scope="module")
def small():
    """6x3x3, half active, x=0 slab fixed: quick to compile and run."""
    rng = np.random.default_rng(7)
    mat = np.where(rng.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8)
    return Morphology(mat, name="small-6x3x3")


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
    assert out["max_rel_error"] < 1e-4, out
    assert any(abs(r["autodiff"]) > 1e-6 for r in out["checks"])     # not a zero gradient
    g = np.load(tmp_path / "sens" / "sensitivity.npy")
    assert g.shape == small.shape and np.abs(g).max() > 0
    assert np.all(g[~small.active] == 0.0)
    rc = main(["gradcheck", "--morphology", str(path), "--directions", "0", "--voxels", "0"])
    assert rc == 2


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
    with pytest.raises(SoftbotError, match="voxel_body"):
        grad.value_and_grad("physical", small, np.zeros(small.shape))
    with pytest.raises(SoftbotError, match="segment"):
        grad.value_and_grad("paper", small, np.zeros(small.shape), segment=0)


def test_gradient_optimiser_ascends_a_known_objective():
    """Adam on f(x) = -|x - c|^2 reaches c; a plateau triggers a restart; no attached
    gradient is a one-line error (the optimiser itself imports no physics)."""
    from evolution.gradient import GradientConfig, GradientOptimizer
    from evolution.registry import OPTIMIZERS
    assert OPTIMIZERS.get("gradient") is GradientOptimizer
    shape = (2, 2, 2)
    c = np.linspace(0.1, 0.8, 8).reshape(shape)
    opt = GradientOptimizer(GradientConfig(lr=0.05, patience=500), np.random.default_rng(0),
                            genome_size=8)

    def f_of(x):
        ph = x.reshape(shape[::-1]).transpose(2, 1, 0)
        return -float(((ph - c) ** 2).sum()), ph

    def grad_fn(genomes):
        f, ph = f_of(genomes[0])
        return np.array([f]), (-2 * (ph - c))[None, None], ph[None, None]

    with pytest.raises(SoftbotError, match="gradient"):
        opt.tell([f_of(opt.ask()[0])[0]])
    opt.attach_gradient(grad_fn)
    for _ in range(300):
        opt.tell([f_of(opt.ask()[0])[0]])
    assert opt.best[1] > -1e-4
    opt2 = GradientOptimizer(GradientConfig(patience=3), np.random.default_rng(0), genome_size=8)
    opt2.attach_gradient(grad_fn)
    for _ in range(8):
        opt2.ask()
        opt2.tell([0.0])                    # never improves after the first
    assert opt2.restarts >= 1
    assert "_grad_fn" not in opt2.state_dict()


def test_neat_gradient_keeps_a_refined_copy():
    """neat+gradient: NEAT evolves as usual; every `every` generations the champion's decoded
    phases are refined by Adam on a known objective and kept beside the genome."""
    from evolution.decoders import CPPNDecoder
    from evolution.gradient import NEATGradient, NEATGradientConfig
    from evolution.registry import OPTIMIZERS
    assert OPTIMIZERS.get("neat+gradient") is NEATGradient
    m = Morphology(np.full((3, 2, 2), 3, np.uint8), name="tiny")
    dec = CPPNDecoder(m.shape)
    opt = NEATGradient(NEATGradientConfig(neat={"pop_size": 8}, every=2, steps=20, lr=0.05),
                       np.random.default_rng(0), **dec.optimizer_kwargs())
    c = 0.3

    def objective(ph):
        return -((np.asarray(ph) - c) ** 2).sum(axis=(1, 2, 3, 4))

    def grad_fn(genomes):
        if isinstance(genomes[0], tuple):
            ph = np.stack([g[1] for g in genomes])
        else:
            ph = dec.decode(genomes, [m], opt)
        return objective(ph), -2 * (ph - c), ph

    opt.attach_gradient(grad_fn)
    for _ in range(4):
        gs = opt.ask()
        opt.tell(list(objective(dec.decode(gs, [m], opt))))
    genome, best = opt.best
    assert opt.refined is not None and opt.refined.shape == (1,) + m.shape
    assert opt.refined_fitness > best                       # refinement improved on NEAT
    d = opt.genome_to_dict(genome)
    assert d["refined_fitness"] == opt.refined_fitness and "refined_phases" in d
