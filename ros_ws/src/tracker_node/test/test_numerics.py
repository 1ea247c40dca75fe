"""The numpy-only numerics that replace scipy in the tracker: assignment, pair sweep, coverage."""

import itertools
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.special import chndtr
from scipy.special import i0e as scipy_i0e

from tracker_node.assignment import _augment_all_rows, _augment_all_rows_lists, min_cost_assignment
from tracker_node.coverage import disc_coverage, i0e
from tracker_node.gmphd import _candidate_pairs


def _brute_force_min(cost: np.ndarray) -> float:
    r, c = cost.shape
    if r <= c:
        return min(cost[np.arange(r), list(p)].sum() for p in itertools.permutations(range(c), r))
    return min(cost[list(p), np.arange(c)].sum() for p in itertools.permutations(range(r), c))


@pytest.mark.parametrize('seed', range(4))
def test_assignment_is_optimal_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    for trial in range(150):
        r, c = (int(v) for v in rng.integers(1, 6, size=2))
        # integer costs make ties common; the optimum value must still be reached
        cost = rng.normal(size=(r, c)) if trial % 2 else rng.integers(0, 3, size=(r, c)).astype(float)
        rows, cols = min_cost_assignment(cost)
        assert rows.size == min(r, c)
        assert len(set(rows.tolist())) == rows.size and len(set(cols.tolist())) == cols.size
        assert np.all(np.diff(rows) > 0)
        assert cost[rows, cols].sum() == pytest.approx(_brute_force_min(cost), abs=1e-9)


def test_assignment_matches_scipy_on_larger_matrices():
    rng = np.random.default_rng(7)
    for _ in range(40):
        r, c = (int(v) for v in rng.integers(5, 30, size=2))
        cost = rng.exponential(size=(r, c))
        rows, cols = min_cost_assignment(cost)
        ref_r, ref_c = linear_sum_assignment(cost)
        assert cost[rows, cols].sum() == pytest.approx(cost[ref_r, ref_c].sum(), rel=1e-12)


def test_assignment_list_path_equals_the_numpy_path():
    # the same algorithm step for step: identical matchings, ties included
    rng = np.random.default_rng(8)
    for trial in range(400):
        r = int(rng.integers(1, 9))
        c = int(rng.integers(r, 10)) if trial % 3 else 8   # 8 x 8: the largest list case, _LIST_MAX
        r = min(r, c)
        cost = rng.normal(size=(r, c)) if trial % 2 else rng.integers(0, 3, size=(r, c)).astype(float)
        assert _augment_all_rows_lists(cost.tolist()) == _augment_all_rows(cost).tolist()
        if cost.size <= 30:
            # through the public entry point, both orientations, against brute force
            for m in (cost, cost.T):
                rows, cols = min_cost_assignment(m)
                assert m[rows, cols].sum() == pytest.approx(_brute_force_min(m), abs=1e-9)


def test_assignment_edge_cases():
    rows, cols = min_cost_assignment(np.zeros((0, 3)))
    assert rows.size == 0 and cols.size == 0
    rows, cols = min_cost_assignment(np.array([[3.0, 1.0, 2.0]]))
    assert rows.tolist() == [0] and cols.tolist() == [1]
    rows, cols = min_cost_assignment(np.array([[3.0], [1.0], [2.0]]))
    assert rows.tolist() == [1] and cols.tolist() == [0]
    with pytest.raises(ValueError, match='cost'):
        min_cost_assignment(np.array([[np.nan]]))
    with pytest.raises(ValueError, match='cost'):
        min_cost_assignment(np.zeros(3))


def test_candidate_pairs_equal_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(300):
        m = int(rng.integers(0, 50))
        x = np.round(rng.normal(size=m) * 4.0, 1)          # rounded: exact ties and distances
        radius = float(rng.uniform(0.0, 3.0))
        got = {tuple(p) for p in _candidate_pairs(x, radius).tolist()}
        want = {(a, b) for a in range(m) for b in range(a + 1, m) if abs(x[a] - x[b]) <= radius}
        assert got == want
        assert len(_candidate_pairs(x, radius)) == len(want)


def test_i0e_equals_scipy():
    z = np.concatenate([np.linspace(0.0, 60.0, 6001), np.geomspace(1e-8, 1e8, 400)])
    np.testing.assert_allclose(i0e(z), scipy_i0e(z), rtol=1e-13)


@pytest.mark.parametrize('var', [1e-4, 0.01, 0.5, 4.0, 100.0, 400.0, 1e4])
def test_disc_coverage_equals_the_noncentral_chi_square_cdf(var):
    radius = 20.0
    sd = np.sqrt(var)
    dist = np.linspace(max(0.0, radius - 8.0 * sd), radius + 8.0 * sd, 301)
    got = disc_coverage(dist, np.full_like(dist, var), radius)
    np.testing.assert_allclose(got, chndtr(radius ** 2 / var, 2, dist ** 2 / var), atol=1e-12)


def test_disc_coverage_monte_carlo():
    rng = np.random.default_rng(5)
    c = np.array([0.0, 0.0])
    for mean, var in [((18.0, 5.0), 9.0), ((0.0, 0.0), 400.0), ((25.0, 0.0), 16.0)]:
        x = rng.normal(mean, np.sqrt(var), size=(200_000, 2))
        mc = np.mean(np.linalg.norm(x - c, axis=1) <= 20.0)
        got = disc_coverage(np.array([np.hypot(*mean)]), np.array([var]), 20.0)[0]
        assert got == pytest.approx(mc, abs=4e-3)


def test_tracker_processes_do_not_import_scipy():
    # every tracker process pays for what it imports, once per robot; scipy is not needed
    code = ('import sys, tracker_node.tracker_ros, tracker_node.tracker; '
            'bad = sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy.")); '
            'print(bad); sys.exit(1 if bad else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def _random_mixture(rng, m):
    from mtt_msgs_py.types import GaussianMixture
    means = rng.normal(0.0, 3.0, size=(m, 4))
    A = rng.normal(size=(m, 4, 4)) * 0.6
    covs = A @ np.swapaxes(A, 1, 2) + 0.2 * np.eye(4)
    return GaussianMixture.unchecked(rng.uniform(0.01, 1.0, size=m), means, covs)


def test_merge_small_and_large_paths_agree(monkeypatch):
    import tracker_node.gmphd as gmphd
    rng = np.random.default_rng(11)
    merged = 0
    for _ in range(60):
        mix = _random_mixture(rng, int(rng.integers(2, 20)))
        small = gmphd.merge(mix, 2.0)
        monkeypatch.setattr(gmphd, '_ALL_PAIRS_MAX', 0)       # force the sweep-and-filter path
        large = gmphd.merge(mix, 2.0)
        monkeypatch.undo()
        np.testing.assert_array_equal(small.weights, large.weights)
        np.testing.assert_array_equal(small.means, large.means)
        np.testing.assert_array_equal(small.covs, large.covs)
        assert small.total_weight == pytest.approx(mix.total_weight, rel=1e-12)
        merged += len(small) < len(mix)
    assert merged >= 20                                        # the cases do exercise merging


def _reference_merge(mix, U):
    """Vo & Ma Table II with the symmetric criterion, written as the plain greedy loop."""
    w, mu, P = mix.weights, mix.means, mix.covs
    left = list(range(len(w)))
    out_w, out_m, out_P = [], [], []
    while left:
        j = max(left, key=lambda i: (w[i], -i))            # heaviest, ties by index
        group = [i for i in left
                 if (mu[i] - mu[j]) @ np.linalg.solve(P[i] + P[j], mu[i] - mu[j]) <= U]
        if len(group) == 1:
            out_w.append(w[j]), out_m.append(mu[j]), out_P.append(P[j])
        else:
            tw = w[group].sum()
            m = (w[group, None] * mu[group]).sum(0) / tw
            C = sum(w[i] * (P[i] + np.outer(m - mu[i], m - mu[i])) for i in group) / tw
            out_w.append(tw), out_m.append(m), out_P.append(C)
        left = [i for i in left if i not in group]
    return np.array(out_w), np.array(out_m), np.array(out_P)


def test_merge_equals_the_plain_greedy_loop(monkeypatch):
    import tracker_node.gmphd as gmphd
    rng = np.random.default_rng(13)
    merged = 0
    for trial in range(80):
        mix = _random_mixture(rng, int(rng.integers(2, 40)))
        if trial % 2:
            monkeypatch.setattr(gmphd, '_ALL_PAIRS_MAX', 0)    # the sweep path too
        got = gmphd.merge(mix, 2.0)
        monkeypatch.undo()
        w, m, P = _reference_merge(mix, 2.0)
        np.testing.assert_allclose(got.weights, w, rtol=1e-12)
        np.testing.assert_allclose(got.means, m, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.covs, P, rtol=1e-9, atol=1e-12)
        merged += len(got) < len(mix)
    assert merged >= 30
