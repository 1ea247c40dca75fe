"""Cardinality consensus and rank-rule T-GC selection."""

import numpy as np
import pytest

from mtt_msgs_py.types import Configuration, GaussianMixture
from tracker_node.consensus import (consensus_iterate, consensus_round, fusion_row, local_consensus,
                                    normalise_weights, rescale)
from tracker_node.tgc import select_tgcs, tgc_count


def _metropolis(adj):
    deg = adj.sum(axis=1)
    n = adj.shape[0]
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if adj[i, j]:
                A[i, j] = 1.0 / (1 + max(deg[i], deg[j]))
        A[i, i] = 1.0 - A[i].sum()
    return A


def test_consensus_converges_to_average_on_connected_graph():
    rng = np.random.default_rng(20)
    n = 8
    adj = np.zeros((n, n), dtype=bool)
    for i in range(n - 1):                       # a path plus two random chords: connected
        adj[i, i + 1] = adj[i + 1, i] = True
    adj[0, 5] = adj[5, 0] = adj[2, 7] = adj[7, 2] = True
    A = _metropolis(adj)
    np.testing.assert_allclose(A.sum(axis=0), 1.0)
    x0 = rng.uniform(0, 10, n)
    x = consensus_iterate(A, x0, 300)
    np.testing.assert_allclose(x, x0.mean(), atol=1e-9)
    np.testing.assert_allclose(consensus_round(A, x0).sum(), x0.sum())   # mass conserved


def test_per_robot_form_equals_team_form():
    rng = np.random.default_rng(21)
    n = 5
    adj = np.zeros((n, n), dtype=bool)
    for i in range(n - 1):
        adj[i, i + 1] = adj[i + 1, i] = True
    A = _metropolis(adj)
    x = rng.uniform(0, 5, n)
    team = consensus_round(A, x)
    for i in range(n):
        row = {j: A[i, j] for j in range(n) if A[i, j] > 0}
        assert local_consensus(row, {j: x[j] for j in row}) == pytest.approx(team[i], abs=1e-14)


def test_normalise_and_rescale():
    assert normalise_weights({3: 1.0, 1: 3.0}) == {1: 0.75, 3: 0.25}
    with pytest.raises(ValueError, match='weights'):
        normalise_weights({0: -1.0, 1: 2.0})
    mix = GaussianMixture.unchecked(np.array([0.5, 1.5]), np.zeros((2, 4)), np.repeat(np.eye(4)[None], 2, 0))
    assert rescale(mix, 3.0).total_weight == pytest.approx(3.0)


def test_tgc_rank_rule_uses_closest_integer():
    assert [tgc_count(x) for x in (0.0, 0.49, 0.5, 1.4, 2.6)] == [0, 0, 1, 1, 3]
    w = np.array([0.3, 0.9, 0.2, 0.8, 0.4])
    mix = GaussianMixture.unchecked(w, np.arange(20.0).reshape(5, 4), np.repeat(np.eye(4)[None], 5, 0))
    np.testing.assert_array_equal(select_tgcs(mix).weights, [0.9, 0.8, 0.4])   # sum 2.6 -> 3 heaviest


def test_fusion_row_is_the_robots_row_of_a_on_its_closed_neighbourhood():
    """Every robot's row: its own id and its neighbours, ascending, with the entries of A; the rows
    of a doubly stochastic A sum to 1, and one round over the rows is x <- A x."""
    n = 6
    adj = np.zeros((n, n), dtype=bool)
    for i, j in ((0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (0, 4), (1, 5)):
        adj[i, j] = adj[j, i] = True
    A = _metropolis(adj)
    config = Configuration(3, 10, adj, A)
    x = np.arange(1.0, n + 1.0)
    for i in range(n):
        row = fusion_row(config, i)
        assert list(row) == sorted([i] + [int(j) for j in np.flatnonzero(adj[i])])
        assert all(row[j] == A[i, j] for j in row)
        assert sum(row.values()) == pytest.approx(1.0, abs=1e-12)
        assert local_consensus(row, dict(enumerate(x))) == pytest.approx((A @ x)[i], rel=1e-12)


def test_heard_weights_keep_the_own_robot_and_renormalise_over_the_heard():
    from tracker_node.consensus import check_cardinality, heard_weights
    row = {0: 0.25, 1: 0.5, 3: 0.25}
    assert heard_weights(row, 1, {3}) == {1: 0.5 / 0.75, 3: 0.25 / 0.75}
    assert heard_weights(row, 1, set()) == {1: 1.0}
    assert heard_weights(row, 1, {0, 3, 9}) == row
    assert check_cardinality(2) == 2.0
    for bad in (float('nan'), -1.0, float('inf')):
        with pytest.raises(ValueError, match='cardinality: must be finite and >= 0'):
            check_cardinality(bad)
