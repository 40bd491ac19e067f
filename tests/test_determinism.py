"""Determinism, stated precisely (docs/gradients.md, "Determinism"): on a CPU in float64 every
engine's forward run is bit-exact across calls and independent of the rest of the batch; the
reverse-mode gradient is exact to rounding (1e-12 of its largest entry) across calls, batch
compositions and segment lengths, and its fitness is the forward run's, bit for bit."""
import numpy as np
import pytest

from taichi_softbot.morphology import Morphology

GRAD_RTOL = 1e-12     # of the largest |gradient| entry: what parallel atomics may reorder


@pytest.fixture(scope="module")
def bodies():
    """Two 6x3x3 random morphologies (half active, x = 0 slab fixed)."""
    rng = np.random.default_rng(7)
    a = Morphology(np.where(rng.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8), name="a")
    b = Morphology(np.where(rng.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8), name="b")
    return a, b


def _preset(engine):
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    if engine == "voxel_body":
        return load_preset("paper")                                   # 22 steps
    if engine == "mass_spring":
        return preset_with_steps(load_preset("physical"), 300)
    return preset_with_steps(load_preset("physical").replace(engine="mpm"), 20)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["voxel_body", "mass_spring", "mpm"])
def test_forward_is_bit_exact_and_batch_independent(engine, bodies):
    """The same pair: twice alone, then second in a batch with another morphology and another
    phase field; every trace the same bits."""
    from taichi_softbot import Simulator
    a, b = bodies
    sim = Simulator(_preset(engine))
    rng = np.random.default_rng(3)
    ph = rng.random((2,) + a.shape)
    alone = sim.run([a], ph[:1]).trace[0]
    again = sim.run([a], ph[:1]).trace[0]
    mixed = sim.run([b, a], ph[::-1]).trace
    assert np.isfinite(alone).all() and np.ptp(alone[:, 3]) > 0
    assert np.array_equal(alone, again)
    assert np.array_equal(alone, mixed[1])
    assert not np.array_equal(mixed[0], mixed[1])


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["voxel_body", "mass_spring", "mpm"])
def test_gradient_is_exact_to_rounding(engine, bodies):
    """A pair's gradient alone, repeated, inside a batch of two and with 5-step checkpointed
    segments: within GRAD_RTOL of each other; the fitness is the Simulator's, bit for bit
    (mpm: to GRAD_RTOL)."""
    from taichi_softbot import grad
    a, b = bodies
    p = _preset(engine)
    ph = np.random.default_rng(4).random((2,) + a.shape)
    f1, g1 = grad.value_and_grad(p, [a], ph[:1])
    f2, g2 = grad.value_and_grad(p, [a], ph[:1])
    fb, gb = grad.value_and_grad(p, [b, a], ph[::-1])
    fs, gs = grad.value_and_grad(p, [b, a], ph[::-1], segment=5)
    scale = np.abs(g1).max()
    assert scale > 0 and np.isfinite(g1).all()
    assert f2[0] == f1[0]
    if engine == "mpm":
        # its adjoint's forward kernels run over their own time-slotted fields: under fast
        # math their code paths follow those fields' memory alignment (docs/gradients.md)
        for f in (grad.fitness(p, [a], ph[:1])[0], fb[1], fs[1]):
            assert f == pytest.approx(f1[0], rel=GRAD_RTOL, abs=0)
    else:
        assert np.array_equal(f1, grad.fitness(p, [a], ph[:1]))
        assert fb[1] == f1[0] and fs[1] == f1[0]
    for g in (g2[0], gb[1], gs[1]):
        assert np.abs(g - g1[0]).max() <= GRAD_RTOL * scale
