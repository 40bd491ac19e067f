"""Vectorised CPPN: equal to per-point evaluation and to neat-python's FeedForwardNetwork."""
import math

import numpy as np
import pytest

from evolution.neat.config import AGGREGATION_NAMES, NEATConfig
from evolution.neat.cppn import AGGREGATIONS, FeedForwardCPPN, reference_activate
from evolution.neat.genes import ConnectionGene, NodeGene
from evolution.neat.genome import Genome
from evolution.neat.optimizer import NEAT
from taichi_softbot.errors import SoftbotError


@pytest.fixture(scope="module")
def evolved():
    """Varied genomes: every aggregation, every FD activation, grown over 25 generations."""
    cfg = NEATConfig(pop_size=30, aggregation_options=list(AGGREGATION_NAMES),
                     aggregation_mutate_rate=0.3, node_add_prob=0.5, conn_add_prob=0.5,
                     enabled_mutate_rate=0.05)
    rng = np.random.default_rng(7)
    opt = NEAT(cfg, rng)
    for _ in range(25):
        gs = opt.ask()
        opt.tell([len(g.nodes) + len(g.conns) + rng.normal() for g in gs])
    return opt, opt.ask()


def test_matches_per_point_reference_exactly(evolved):
    opt, genomes = evolved
    rng = np.random.default_rng(0)
    X = rng.uniform(-3.0, 3.0, size=(64, 4))
    assert max(len(g.nodes) for g in genomes) > 8     # non-trivial topologies were tested
    aggs = {n.aggregation for g in genomes for n in g.nodes.values()}
    assert len(aggs) >= 5
    for g in genomes:
        out = FeedForwardCPPN.from_genome(g, opt.config).activate(X)
        ref = np.array([reference_activate(g, x) for x in X])
        assert out.shape == (64, 1)
        np.testing.assert_array_equal(out, ref)


def test_matches_neat_python_feed_forward_network(evolved):
    import neat
    from evolution.neat.interop import neat_python_config, to_neat_python
    opt, genomes = evolved
    npc = neat_python_config(opt.config)
    x, y, z = np.meshgrid(np.arange(20), np.arange(8), np.arange(8), indexing="ij")
    X = np.stack([x.ravel(), y.ravel(), z.ravel(), np.full(x.size, 3.0)], 1)[::7] * 0.1
    identical = 0
    for g in genomes:
        ng, _ = to_neat_python(g, opt.config, npc)
        net = neat.nn.FeedForwardNetwork.create(ng, npc)
        ref = np.array([net.activate(list(p)) for p in X])
        ours = FeedForwardCPPN.from_genome(g).activate(X)
        ok = np.isfinite(ref)
        assert ok.mean() > 0.9
        # equal up to the last-bit differences of numpy's and libm's exp/log/tanh
        np.testing.assert_allclose(ours[ok], ref[ok], rtol=1e-10, atol=1e-12)
        identical += np.array_equal(ours[ok], ref[ok])
    assert identical >= 1


@pytest.mark.parametrize("name", AGGREGATION_NAMES)
def test_aggregations_match_neat_python(name):
    from neat.aggregations import AggregationFunctionSet
    ref_fn = AggregationFunctionSet().get(name)
    rng = np.random.default_rng(3)
    for k in (1, 2, 3, 4, 7, 40):      # 40: beyond numpy's pairwise-summation block
        m = rng.normal(size=(k, 50)) * 10.0 ** rng.integers(-3, 4, size=(k, 1))
        m[:, :5] = np.round(m[:, :5])       # ties
        ours = AGGREGATIONS[name](m)
        ref = np.array([ref_fn(list(m[:, j])) for j in range(m.shape[1])])
        np.testing.assert_array_equal(ours, ref)


def _hand_genome(agg="sum", act="sigmoid"):
    """out = act(0.5 + 1 * agg(2 x0, -1 x1)); a dangling hidden node and a disabled link."""
    g = Genome(0, 2, 1)
    g.nodes[0] = NodeGene(0, act, 0.5, 1.0, agg)
    g.nodes[5] = NodeGene(5, "exp", 3.0, 1.0, "sum")        # feeds nothing: ignored
    g.conns[(-1, 0)] = ConnectionGene(-1, 0, 2.0, True, 1)
    g.conns[(-2, 0)] = ConnectionGene(-2, 0, -1.0, True, 2)
    g.conns[(-2, 5)] = ConnectionGene(-2, 5, 9.0, True, 3)
    g.conns[(5, 0)] = ConnectionGene(5, 0, 4.0, False, 4)    # disabled
    return g


def test_hand_built_network_values():
    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.3, -0.7]])
    out = FeedForwardCPPN.from_genome(_hand_genome()).activate(X)[:, 0]
    s = 0.5 + 2.0 * X[:, 0] - X[:, 1]
    np.testing.assert_allclose(out, 1.0 / (1.0 + np.exp(-5.0 * s)), rtol=1e-15)
    out = FeedForwardCPPN.from_genome(_hand_genome("product", "identity")).activate(X)[:, 0]
    np.testing.assert_allclose(out, 0.5 - 2.0 * X[:, 0] * X[:, 1], rtol=1e-15)
    out = FeedForwardCPPN.from_genome(_hand_genome("maxabs", "identity")).activate(X)[:, 0]
    np.testing.assert_allclose(out, [0.5, 2.5, 1.2], rtol=1e-15)


def test_output_without_inputs_is_activation_of_bias():
    g = Genome(0, 3, 2)
    g.nodes[0] = NodeGene(0, "tanh", 0.2, 1.0, "sum")
    g.nodes[1] = NodeGene(1, "gauss", 0.1, 1.0, "product")
    g.conns[(-1, 0)] = ConnectionGene(-1, 0, 1.0, False, 1)
    out = FeedForwardCPPN.from_genome(g).activate(np.ones((4, 3)))
    np.testing.assert_allclose(out[:, 0], math.tanh(0.5))
    np.testing.assert_allclose(out[:, 1], math.exp(-5 * 1.1 ** 2))   # empty product = 1


def test_outputs_stay_finite_when_intermediates_overflow():
    """x -> 3 exp nodes -> product node 8 -> cube node 7 -> (weight 1e300) -> sin output:
    the last weighted sum overflows to inf, which must be caught before the activation."""
    g = Genome(0, 1, 1)
    g.nodes[0] = NodeGene(0, "sin", 0.0, 1.0, "sum")
    g.nodes[8] = NodeGene(8, "identity", 0.0, 1.0, "product")
    g.nodes[7] = NodeGene(7, "cube", 0.0, 1.0, "sum")
    for h in (2, 3, 4):
        g.nodes[h] = NodeGene(h, "exp", 0.0, 1.0, "sum")
        g.conns[(-1, h)] = ConnectionGene(-1, h, 30.0, True, h)
        g.conns[(h, 8)] = ConnectionGene(h, 8, 30.0, True, 30 + h)
    g.conns[(8, 7)] = ConnectionGene(8, 7, -30.0, True, 40)
    g.conns[(7, 0)] = ConnectionGene(7, 0, 1e300, True, 41)
    with np.errstate(all="raise"):
        out = FeedForwardCPPN.from_genome(g).activate(np.array([[1e300], [5.0], [-1e308]]))
    assert np.isfinite(out).all()


def test_bad_input_shape_and_cycles_are_refused():
    net = FeedForwardCPPN.from_genome(_hand_genome())
    with pytest.raises(SoftbotError, match=r"shape \[N, 2\]"):
        net.activate(np.zeros((5, 3)))
    g = _hand_genome()
    g.nodes[6] = NodeGene(6, "sin", 0.0, 1.0, "sum")
    g.conns[(5, 6)] = ConnectionGene(5, 6, 1.0, True, 7)
    g.conns[(6, 5)] = ConnectionGene(6, 5, 1.0, True, 8)
    g.conns[(6, 0)] = ConnectionGene(6, 0, 1.0, True, 9)
    with pytest.raises(SoftbotError, match="cycle"):
        FeedForwardCPPN.from_genome(g)


def test_network_of_optimizer_equals_from_genome(evolved):
    opt, genomes = evolved
    X = np.random.default_rng(1).uniform(-1, 1, (10, 4))
    np.testing.assert_array_equal(opt.network(genomes[0]).activate(X),
                                  FeedForwardCPPN.from_genome(genomes[0]).activate(X))
