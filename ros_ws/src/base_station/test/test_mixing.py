"""Fastest-mixing reconfiguration: closed forms, an independent cvxpy model, brute force over edge sets."""

import itertools

import cvxpy as cp
import numpy as np
import pytest

from base_station.graphs import consensus_gap, is_doubly_stochastic, line_graph, non_edges, with_edges
from base_station.mixing import fastest_mixing_configuration, fastest_mixing_weights


def _cvxpy_gap(adj: np.ndarray, eps: float = 1e-3) -> float:
    """The same SDP written on the full matrix A (an independent model): max 1 - lambda_2(A)."""
    n = adj.shape[0]
    A, t = cp.Variable((n, n), symmetric=True), cp.Variable()
    cons = [A @ np.ones(n) == np.ones(n), A >> 0, A - np.full((n, n), 1.0 / n) << t * np.eye(n),
            cp.diag(A) >= eps]
    cons += [A[i, j] >= 0 if adj[i, j] else A[i, j] == 0 for i in range(n) for j in range(n) if i != j]
    cp.Problem(cp.Minimize(t), cons).solve(solver='CLARABEL')
    return 1.0 - float(t.value)


def _ring(n: int) -> np.ndarray:
    return with_edges(line_graph(n), [(0, n - 1)])


def _check_valid(adj: np.ndarray, w: np.ndarray) -> None:
    n = adj.shape[0]
    assert np.allclose(w, w.T, atol=1e-12) and is_doubly_stochastic(w)
    assert np.all(w[~adj & ~np.eye(n, dtype=bool)] == 0.0) and np.all(np.diag(w) >= 1e-3 - 1e-9)
    assert np.linalg.eigvalsh(w)[0] >= -1e-8


@pytest.mark.parametrize('n', [4, 6, 8, 10])
def test_even_ring_has_the_closed_form_gap(n):
    # vertex-transitive: uniform w on every edge is optimal; PSD binds at w = 1 / lambda_max(L) = 1/4
    sol = fastest_mixing_weights(_ring(n))
    assert sol.gap == pytest.approx((2.0 - 2.0 * np.cos(2.0 * np.pi / n)) / 4.0, abs=1e-7)
    _check_valid(_ring(n), sol.weights)


def test_complete_graph_mixes_in_one_round():
    n = 5
    sol = fastest_mixing_weights(~np.eye(n, dtype=bool))
    assert sol.gap == pytest.approx(1.0, abs=1e-7)
    assert np.allclose(sol.weights, np.full((n, n), 1.0 / n), atol=1e-6)


@pytest.mark.parametrize('seed', range(4))
def test_weights_match_an_independent_model_and_beat_every_psd_alternative(seed):
    rng = np.random.default_rng(seed)
    n = 6
    adj = with_edges(line_graph(n), [tuple(p) for p in rng.permutation(non_edges(line_graph(n)))[:2]])
    sol = fastest_mixing_weights(adj)
    _check_valid(adj, sol.weights)
    assert sol.gap == pytest.approx(_cvxpy_gap(adj), abs=1e-6)
    assert sol.gap == pytest.approx(consensus_gap(sol.weights), abs=1e-12)
    lazy = 0.5 * (np.eye(n) + sol.weights)          # feasible too (PSD, same support): never better
    assert consensus_gap(lazy) <= sol.gap + 1e-9


@pytest.mark.parametrize('n', [5, 7, 8])
def test_dual_bound_is_valid_for_every_single_addition(n):
    adj = line_graph(n)
    base = fastest_mixing_weights(adj)
    assert base.dual.base >= base.gap - 1e-7
    pairs = non_edges(adj)
    bounds = base.dual.bound(np.array([[p] for p in pairs]))
    for p, ub in zip(pairs, bounds):
        assert ub >= fastest_mixing_weights(with_edges(adj, [p])).gap - 1e-7, p


@pytest.mark.parametrize('n, budget', [(4, 1), (5, 1), (5, 2), (6, 2), (7, 1), (7, 2)])
def test_configuration_equals_brute_force_over_edge_sets(n, budget):
    adj = with_edges(line_graph(n), [(1, 3)]) if n > 4 else line_graph(n)
    res = fastest_mixing_configuration(adj, degraded=1, edge_budget=budget)
    brute = max(fastest_mixing_weights(with_edges(adj, list(S))).gap
                for s in range(budget + 1) for S in itertools.combinations(non_edges(adj), s))
    assert -res.objective == pytest.approx(brute, abs=1e-6)
    assert res.status == 'optimal' and res.proven and res.bound <= res.objective + 1e-12
    assert len(res.added) <= budget and all(not adj[i, j] for i, j in res.added)
    _check_valid(res.adjacency, res.weights)
    assert -res.objective == pytest.approx(consensus_gap(res.weights), abs=1e-12)


def test_ties_go_to_the_degraded_robot():
    # on the 4-cycle plus nothing, both chords give the same gap by symmetry: the one at the degraded robot wins
    adj = _ring(4)
    for degraded, chord in ((0, [0, 2]), (1, [1, 3])):
        res = fastest_mixing_configuration(adj, degraded=degraded, edge_budget=1)
        assert res.added in ([], [chord]), res.added
        if res.added:
            assert degraded in chord


def test_complete_graph_adds_nothing_and_a_zero_budget_only_reweights():
    full = ~np.eye(4, dtype=bool)
    res = fastest_mixing_configuration(full, degraded=0, edge_budget=1)
    assert res.added == [] and -res.objective == pytest.approx(1.0, abs=1e-7)
    res = fastest_mixing_configuration(line_graph(5), degraded=2, edge_budget=0)
    assert res.added == [] and -res.objective == pytest.approx(_cvxpy_gap(line_graph(5)), abs=1e-6)


def test_bad_input_is_named():
    disconnected = np.zeros((3, 3), bool)
    with pytest.raises(ValueError, match='not connected'):
        fastest_mixing_configuration(disconnected, 0, 1)
    with pytest.raises(ValueError, match='degraded'):
        fastest_mixing_configuration(line_graph(3), 5, 1)
