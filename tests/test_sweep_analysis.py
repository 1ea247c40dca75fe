"""The sweep's statistics against scipy and closed forms, and the claims' verdicts on made-up tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from mtt_bringup.sweep.analysis import bootstrap_ci, evaluate_claims, holm, normalised_difference, wilcoxon_p


def test_the_normalised_difference_is_bounded_signed_and_zero_for_equal_runs():
    base = np.array([2.0, 1.0, 0.0, 0.0, 3.0])
    other = np.array([1.0, 2.0, 0.0, 4.0, 0.0])
    np.testing.assert_allclose(normalised_difference(base, other), [0.5, -0.5, 0.0, -1.0, 1.0])
    rng = np.random.default_rng(0)
    a, b = rng.exponential(size=1000), rng.exponential(size=1000)
    d = normalised_difference(a, b)
    assert d.min() >= -1 and d.max() <= 1
    np.testing.assert_allclose(normalised_difference(b, a), -d)          # antisymmetric
    with pytest.raises(ValueError):
        normalised_difference([-1.0], [1.0])


def test_wilcoxon_matches_scipy_with_zeros_dropped():
    d = np.array([0.3, -0.1, 0.25, 0.4, 0.0, 0.05, -0.2, 0.6, 0.33, 0.12])
    expected = stats.wilcoxon(d[d != 0]).pvalue
    assert wilcoxon_p(d) == pytest.approx(expected, rel=1e-12)
    assert wilcoxon_p(np.zeros(5)) == 1.0


def test_holm_matches_its_definition():
    p = [0.01, 0.04, 0.03, 0.005]
    # sorted: 0.005 * 4, 0.01 * 3, 0.03 * 2, 0.04 * 1, each at least the previous
    np.testing.assert_allclose(holm(p), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(size=6)
        adj = holm(q)
        assert (adj >= q - 1e-15).all() and (adj <= 1).all()
        order = np.argsort(q)
        assert (np.diff(adj[order]) >= -1e-15).all()                 # monotone in the raw p


def test_the_bootstrap_interval_covers_the_mean_like_the_normal_approximation():
    rng = np.random.default_rng(2)
    d = rng.normal(0.3, 1.0, size=400)
    lo, hi = bootstrap_ci(d)
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    assert lo < d.mean() < hi
    assert lo == pytest.approx(d.mean() - half, abs=0.02) and hi == pytest.approx(d.mean() + half, abs=0.02)
    assert bootstrap_ci([0.2] * 10) == (pytest.approx(0.2), pytest.approx(0.2))


def _table(effect: dict, density: dict, sequences: int = 12) -> pd.DataFrame:
    """Runs of 2 sizes x ``sequences``: baseline OSPA/NMSE ~ 1; a strategy ``s`` scales it by ``effect[s]``."""
    rng = np.random.default_rng(3)
    rows = []
    for n in (5, 10):
        for q in range(sequences):
            base = rng.uniform(0.8, 1.2, size=2)
            for s in ('none', 'random', 'greedy', 'rc', 'tc'):
                factor = effect.get(s, 1.0) * rng.uniform(0.97, 1.03)
                rows.append({'n': n, 'sequence': q, 'fusion': 'gmf', 'strategy': s, 'status': 'ok',
                             'mean_ospa': base[0] * factor, 'nmse': base[1] * factor,
                             'initial_edge_density': 2 / n, 'final_edge_density': density.get(s, 2 / n),
                             'max_edge_density': density.get(s, 2 / n), 'decisions': 2, 'kept': 0,
                             'kept_reasons': ''})
    return pd.DataFrame(rows)


def test_the_paper_s_claims_are_supported_when_the_table_says_so():
    runs = _table({'tc': 0.6, 'rc': 0.75, 'greedy': 0.95, 'random': 1.0}, {'greedy': 0.8, 'random': 0.7})
    verdicts = {c['claim']: c['verdict'] for c in evaluate_claims(runs)['claims']}
    assert verdicts == {1: 'supported', 2: 'supported', 3: 'supported'}


def test_the_claims_are_contradicted_when_the_heuristics_win_and_the_misdp_graphs_are_dense():
    runs = _table({'tc': 1.2, 'rc': 1.3, 'greedy': 0.7, 'random': 0.8}, {'tc': 0.75, 'greedy': 0.8})
    verdicts = {c['claim']: c['verdict'] for c in evaluate_claims(runs)['claims']}
    assert verdicts == {1: 'contradicted', 2: 'contradicted', 3: 'contradicted'}


def test_no_difference_is_inconclusive():
    runs = _table({}, {})
    verdicts = {c['claim']: c['verdict'] for c in evaluate_claims(runs)['claims']}
    assert verdicts[1] == 'inconclusive' and verdicts[3] == 'inconclusive'
