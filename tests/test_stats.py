"""Statistics of the report against references: scikit-posthocs for Dunn's test, hand-worked
t intervals, Holm's step-down rule, paired tests and the ranking rule."""
import math

import numpy as np
import pytest
import scikit_posthocs as sp
from scipy import stats as ss

from evolution.stats import (StatsError, adjust_pvalues, describe, dunn, kruskal,
                             paired_tests, rank_groups, shapiro, t_interval)

# three groups of unequal size with ties inside and across groups
DATA = {"a": [1.0, 2.0, 2.0, 3.0, 5.0, 1.0, 2.0],
        "b": [12.0, 31.0, 54.0, 12.0, 2.0, 8.0],
        "c": [10.0, 12.0, 6.0, 74.0, 11.0, 3.0, 3.0, 5.0],
        "d": [4.0, 4.0, 6.0, 9.0, 2.0]}


@pytest.mark.parametrize("correction", ["holm", "bonferroni", "none"])
def test_dunn_matches_scikit_posthocs(correction):
    ref = sp.posthoc_dunn(list(DATA.values()), p_adjust=None if correction == "none"
                          else correction).to_numpy()
    mine = dunn(DATA, correction).p_matrix()
    assert np.allclose(mine, ref, rtol=1e-12, atol=1e-15)
    assert (mine < 1).sum() > 4     # not a trivial all-ones matrix


def test_dunn_z_by_hand_without_ties():
    # ranks 1..6: group x = {1, 2, 3} mean rank 2, y = {4, 5, 6} mean rank 5, N = 6
    d = dunn({"x": [0.1, 0.2, 0.3], "y": [1.0, 2.0, 3.0]}, "none")
    z = (2 - 5) / math.sqrt(6 * 7 / 12 * (1 / 3 + 1 / 3))
    assert d.z[0] == pytest.approx(z, rel=1e-12)
    assert d.p_raw[0] == pytest.approx(2 * (1 - ss.norm.cdf(abs(z))), rel=1e-12)


def test_holm_and_bonferroni_by_hand():
    p = np.array([0.01, 0.04, 0.03, 0.5])
    # sorted 0.01, 0.03, 0.04, 0.5 times 4, 3, 2, 1 = 0.04, 0.09, 0.08, 0.5; running max
    assert adjust_pvalues(p, "holm") == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert adjust_pvalues(p, "bonferroni") == pytest.approx([0.04, 0.16, 0.12, 1.0])
    assert adjust_pvalues(p, "none") == pytest.approx(p)
    with pytest.raises(StatsError, match="unknown correction 'bh'"):
        adjust_pvalues(p, "bh")
    with pytest.raises(StatsError):
        dunn(DATA, "sidak")


def test_t_interval_by_hand():
    runs = np.array([[1.0, 10.0], [2.0, 10.0], [3.0, np.nan], [4.0, 13.0]])
    mean, lo, hi, n = t_interval(runs)
    # column 0: mean 2.5, s = sqrt(5/3), n = 4, t_{0.975, 3} = 3.182446 (tables)
    half0 = 3.182446 * math.sqrt(5 / 3) / 2
    # column 1: the NaN run is left out: 10, 10, 13: mean 11, s = sqrt(3), t_{0.975, 2} = 4.302653
    half1 = 4.302653 * math.sqrt(3) / math.sqrt(3)
    assert n.tolist() == [4, 3]
    assert mean == pytest.approx([2.5, 11.0])
    assert (hi - mean) == pytest.approx([half0, half1], rel=1e-6)
    assert (mean - lo) == pytest.approx([half0, half1], rel=1e-6)
    m1, lo1, hi1, n1 = t_interval(np.array([[5.0], [np.nan]]))
    assert n1[0] == 1 and m1[0] == 5.0 and math.isnan(lo1[0]) and math.isnan(hi1[0])
    assert describe([1, 2, 3, 4])["ci95"] == pytest.approx(half0, rel=1e-6)


def test_normality_and_omnibus_edge_cases():
    assert all(math.isnan(v) for v in shapiro([1.0, 2.0]))
    assert all(math.isnan(v) for v in shapiro([3.0, 3.0, 3.0, 3.0]))
    rng = np.random.default_rng(3)
    assert shapiro(rng.exponential(size=200) ** 3)[1] < 1e-6   # strongly skewed
    H, p = kruskal(list(DATA.values()))
    ref = ss.kruskal(*DATA.values())
    assert (H, p) == pytest.approx((ref.statistic, ref.pvalue))
    assert kruskal([[1.0, 1.0], [1.0]]) == (0.0, 1.0)
    assert all(math.isnan(v) for v in kruskal([[1.0, 2.0]]))


def test_paired_tests_match_by_seed():
    a = {0: 10.0, 1: 11.0, 2: 12.5, 3: 9.0, 4: 10.2, 7: 3.0}
    b = {0: 9.0, 1: 10.5, 2: 11.0, 3: 8.9, 4: 9.0, 5: 1.0}
    r = paired_tests(a, b)
    d = np.array([1.0, 0.5, 1.5, 0.1, 1.2])
    assert r.n == 5 and r.unpaired == [5, 7]
    t = d.mean() / (d.std(ddof=1) / math.sqrt(5))
    assert r.t == pytest.approx(t) and r.p_t == pytest.approx(2 * ss.t.sf(t, 4))
    # all five differences positive: exact two-sided Wilcoxon p = 2 / 2^5
    assert r.w == 0 and r.p_w == pytest.approx(2 / 32)
    z = paired_tests({0: 1.0, 1: 2.0}, {0: 1.0, 1: 2.0})
    assert math.isnan(z.p_w) and math.isnan(z.p_t)


def test_ranking_of_clearly_separated_groups():
    rng = np.random.default_rng(0)
    g = {"sga": rng.normal(1, 0.1, 12), "neat": rng.normal(10, 0.1, 12),
         "hyperneat": rng.normal(5, 0.1, 12)}
    r, d = rank_groups(g)
    assert r.text == "neat > hyperneat > sga"
    assert {(a, b) for a, b, _ in r.significant} == {("neat", "hyperneat"), ("neat", "sga"),
                                                     ("hyperneat", "sga")}
    # lower is better flips the order
    assert rank_groups(g, higher_is_better=False)[0].text == "sga > hyperneat > neat"


def test_ranking_ties_where_not_significant():
    rng = np.random.default_rng(1)
    same = {"a": rng.normal(0, 1, 8), "b": rng.normal(0, 1, 8)}
    r, _ = rank_groups(same)
    assert r.relations == ["="] and r.significant == []
    # tiers: c is far below a and b, which overlap; no two labels of a tier differ
    g = {"a": rng.normal(10, 1, 10), "b": rng.normal(10.2, 1, 10), "c": rng.normal(0, 1, 10)}
    r, d = rank_groups(g)
    assert r.relations == ["=", ">"] and r.order[-1] == "c"
    assert d.p(r.order[0], r.order[1]) >= 0.05
    with pytest.raises(StatsError):
        rank_groups(g, alpha=1.5)


def test_ranking_needs_a_significant_omnibus_test():
    # three groups with small shifts: Dunn alone might split them, Kruskal-Wallis does not
    g = {"a": [1.0, 2.0, 3.0], "b": [2.0, 3.0, 4.0], "c": [3.0, 4.0, 5.0]}
    r, _ = rank_groups(g)
    assert r.omnibus_p > 0.05 and r.text == "c = b = a"
