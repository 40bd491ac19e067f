"""The standard GA: operators on seeded toy vectors, binomial rate checks, elitism, restore."""
import copy
import math

import numpy as np
import pytest

from evolution.optimizer import Optimizer
from evolution.registry import OPTIMIZERS
from evolution.sga import (SGA, SGAConfig, crossover_points, mutate_one_gene, tournament,
                           two_point_crossover)
from taichi_softbot.dataconf import from_dict
from taichi_softbot.errors import ConfigError, SoftbotError


class ForcedPermutation:
    """A stand-in rng whose permutations are given in advance (to force tournament pairings)."""

    def __init__(self, *perms):
        self.perms = [np.asarray(p) for p in perms]

    def permutation(self, n):
        p = self.perms.pop(0)
        assert len(p) == n
        return p


def binomial_band(n, p, z=4.5):
    """Acceptance interval of a Binomial(n, p) count at about 4.5 sigma (false alarm ~1e-5)."""
    mu, sd = n * p, math.sqrt(n * p * (1 - p))
    return mu - z * sd, mu + z * sd


def test_registered_with_config_and_decoder():
    cls = OPTIMIZERS.get("sga")
    assert cls is SGA and issubclass(cls, Optimizer)
    assert cls.config_class is SGAConfig and cls.decoder == "direct"
    c = SGAConfig()
    assert (c.pop_size, c.crossover_prob, c.mutation_prob, c.tournament_size) == (50, 0.9, 0.1, 2)
    assert c.gene_low == pytest.approx(-2 * math.pi) and c.gene_high == pytest.approx(2 * math.pi)
    assert SGAConfig.paper_generations == 15
    assert c.generations is None and c.resolve_generations(200) == 200
    assert SGAConfig(generations=SGAConfig.paper_generations).resolve_generations(200) == 15


@pytest.mark.parametrize("data, word", [
    ({"pop_size": 1}, "pop_size"), ({"crossover_prob": 1.5}, "crossover_prob"),
    ({"mutation_prob": -0.1}, "mutation_prob"), ({"gene_low": 3.0, "gene_high": 1.0}, "gene_low"),
    ({"tournament_size": 1}, "tournament_size"), ({"generations": 0}, "generations"),
    ({"popsize": 50}, "popsize"), ({"pop_size": "many"}, "pop_size"),
])
def test_bad_config_is_one_line_error(data, word):
    with pytest.raises(ConfigError) as e:
        from_dict(SGAConfig, data, prefix="algorithm.")
    assert word in str(e.value) and "\n" not in str(e.value)


def test_needs_a_genome_size(rng):
    with pytest.raises(ConfigError, match="genome_size"):
        SGA(SGAConfig(), rng)


def test_tournament_picks_the_better_of_two():
    f = np.array([1.0, 5.0, 3.0, np.nan, 2.0, 2.0])
    rng = ForcedPermutation([1, 0, 3, 2, 5, 4])       # pairs (0,1), (2,3), (4,5) both ways
    w = tournament(f, rng, 2)
    # 0 vs 1 -> 1; 1 vs 0 -> 1; 2 vs NaN -> 2; NaN vs 2 -> 2; ties keep the slot's own
    np.testing.assert_array_equal(w, [1, 1, 2, 2, 4, 5])


def test_tournament_of_three_takes_the_best_contestant():
    f = np.array([0.0, 1.0, 2.0, 3.0])
    rng = ForcedPermutation([1, 2, 3, 0], [2, 3, 0, 1])   # slot i vs i+1 and i+2 (mod 4)
    np.testing.assert_array_equal(tournament(f, rng, 3), [2, 3, 3, 3])


def test_tournament_winner_never_worse_than_own_slot(rng):
    f = rng.normal(size=200)
    w = tournament(f, rng, 2)
    assert np.all(f[w] >= f)
    assert len(np.unique(w)) < len(f)          # selection pressure: some duplicated winners


def test_two_point_crossover_swaps_exactly_the_inclusive_range(rng):
    a, b = np.zeros(30), np.arange(1.0, 31.0)
    for _ in range(200):
        i, j = crossover_points(30, rng)
        assert 0 <= i < j < 30
        child = two_point_crossover(a, b, i, j)
        idx = np.arange(30)
        inside = (idx >= i) & (idx <= j)
        np.testing.assert_array_equal(child[inside], b[inside])
        np.testing.assert_array_equal(child[~inside], a[~inside])
    np.testing.assert_array_equal(a, 0.0)      # parents untouched


def test_crossover_points_cover_every_pair_uniformly(rng):
    n, draws = 5, 20000                        # 10 pairs, each with probability 1/10
    counts = np.zeros((n, n))
    for _ in range(draws):
        i, j = crossover_points(n, rng)
        counts[i, j] += 1
    pairs = counts[np.triu_indices(n, 1)]
    lo, hi = binomial_band(draws, 0.1)
    assert np.all((pairs > lo) & (pairs < hi)) and counts.sum() == pairs.sum()


def test_mutation_redraws_one_gene_in_range(rng):
    g = np.full(40, 100.0)
    k = mutate_one_gene(g, rng, -1.0, 1.0)
    assert np.count_nonzero(g != 100.0) == 1 and g[k] != 100.0 and -1.0 <= g[k] < 1.0


def test_crossover_rate(rng):
    sga = SGA(SGAConfig(pop_size=20, mutation_prob=0.0), rng, genome_size=8)
    crossed, gens = 0, 400
    for _ in range(gens):
        sga.ask()
        sga.tell(rng.normal(size=20))
        crossed += sga.stats()["crossovers"]
    lo, hi = binomial_band(gens * 10, 0.9)
    assert lo < crossed < hi


def test_mutation_changes_exactly_one_gene_at_rate_one_tenth(rng):
    """All individuals equal: tournament and crossover cannot change a gene, so each child
    differs from the common vector by mutation alone."""
    n, size, gens = 20, 12, 300
    sga = SGA(SGAConfig(pop_size=n), rng, genome_size=size)
    base = np.linspace(-1.0, 1.0, size)
    mutated = 0
    for _ in range(gens):
        sga.population[:] = base
        sga.best_genome, sga.best_fitness = base.copy(), 0.0
        sga.ask()
        sga.tell(np.zeros(n))
        diff = np.count_nonzero(sga.population != base, axis=1)
        assert diff[0] == 0                    # the elite is not mutated
        assert np.all(diff <= 1)
        mutated += int(diff.sum())
        assert sga.stats()["mutations"] == diff.sum()
    lo, hi = binomial_band(gens * (n - 1), 0.1)
    assert lo < mutated < hi


def test_genes_stay_in_range_and_initial_spread(rng):
    c = SGAConfig(pop_size=30)
    sga = SGA(c, rng, genome_size=1280)
    pop = np.stack(sga.ask())
    assert pop.shape == (30, 1280)
    # U(-2 pi, 2 pi): mean 0, sd 4 pi / sqrt(12) = 3.628
    assert abs(pop.mean()) < 0.05
    assert pop.std() == pytest.approx(4 * math.pi / math.sqrt(12), rel=0.02)
    for _ in range(20):
        sga.tell(rng.normal(size=30))
        pop = np.stack(sga.ask())
        assert pop.min() >= c.gene_low and pop.max() < c.gene_high


def test_best_so_far_in_slot_zero_and_never_lost(rng):
    sga = SGA(SGAConfig(pop_size=10), rng, genome_size=6)
    record = -np.inf
    for gen in range(30):
        genomes = sga.ask()
        f = rng.normal(size=10)
        if gen > 0:
            assert np.array_equal(genomes[0], sga.best[0])
            f[0] = -100.0                      # a noisy re-evaluation of the elite must not lose it
        sga.tell(f)
        if f.max() > record:
            record = f.max()
            np.testing.assert_array_equal(sga.best[0], genomes[int(np.argmax(f))])
        assert sga.best[1] == record


def test_nan_fitness_loses(rng):
    sga = SGA(SGAConfig(pop_size=8), rng, genome_size=5)
    genomes = sga.ask()
    f = np.full(8, np.nan)
    f[3] = -7.0                                # the only valid one, however bad, wins
    sga.tell(f)
    np.testing.assert_array_equal(sga.best[0], genomes[3])
    assert sga.best[1] == -7.0 and sga.stats()["failed"] == 7
    sga.tell(np.full(8, np.nan))               # a generation of failures changes nothing
    np.testing.assert_array_equal(sga.best[0], genomes[3])


def test_tell_needs_one_fitness_per_genome(rng):
    sga = SGA(SGAConfig(pop_size=4), rng, genome_size=3)
    with pytest.raises(SoftbotError, match="4 genomes"):
        sga.tell([1.0, 2.0])


def test_all_failed_first_generation_still_has_an_elite(rng):
    sga = SGA(SGAConfig(pop_size=4), rng, genome_size=3)
    sga.tell([np.nan] * 4)
    g, f = sga.best
    assert g is not None and f == -np.inf


def test_state_restore_continues_bit_identically():
    def run(sga, rng, gens):
        out = []
        for _ in range(gens):
            g = np.stack(sga.ask())
            out.append(g)
            sga.tell(-np.sum(g ** 2, axis=1) + rng.normal(size=len(g)))
        return np.stack(out)

    rng = np.random.default_rng(7)
    sga = SGA(SGAConfig(pop_size=12), rng, genome_size=9)
    run(sga, rng, 4)
    state, rng_state = copy.deepcopy(sga.state_dict()), copy.deepcopy(rng.bit_generator.state)
    first = run(sga, rng, 5)

    rng2 = np.random.default_rng(999)
    sga2 = SGA(SGAConfig(pop_size=12), rng2, genome_size=9)
    sga2.load_state_dict(state)
    rng2.bit_generator.state = rng_state
    second = run(sga2, rng2, 5)
    assert np.array_equal(first, second)
    assert sga2.generation == sga.generation == 9 and sga2.best[1] == sga.best[1]


def test_toy_problem_improves_monotonically(rng):
    target = np.linspace(-3.0, 3.0, 10)
    sga = SGA(SGAConfig(pop_size=30), rng, genome_size=10)
    bests = []
    for _ in range(150):
        g = np.stack(sga.ask())
        sga.tell(-np.sum((g - target) ** 2, axis=1))
        bests.append(sga.best[1])
    bests = np.array(bests)
    assert np.all(np.diff(bests) >= 0)
    assert bests[-1] > 0.2 * bests[0]          # squared error down at least 5x
    assert bests[-1] > bests[10]
