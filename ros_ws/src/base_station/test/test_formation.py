"""Tests of formation synthesis (paper Sec. Formation Synthesis, our corrected objective).

Independent truths: a double-loop evaluation of the objective and of every constraint written
here from the paper's formulas, the closed-form tree optimum, the edge-count upper
bound, the kissing number of 3D (12) and simple geometric impossibilities.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from base_station.formation import FEASIBILITY_TOL, infeasibility_reasons, synthesize_formation
from base_station.formation_objective import coverage_objective, tree_coverage_optimum
from base_station.formation_search import FormationProblem, anneal, constructive_layout, move_energies
from base_station.graphs import line_graph
from base_station.instances import add_random_edges, random_tree
from base_station.params import FORMATION_KERNELS, FormationParams

PARAMS = FormationParams()  # the paper's values: d_s 10, d_mc 25, d_sen 20, box x[-50,50] y[-50,100] z[0,100]
TARGET = np.array([0.0, 25.0])


def star_graph(leaves: int) -> np.ndarray:
    adj = np.zeros((leaves + 1, leaves + 1), bool)
    adj[0, 1:] = adj[1:, 0] = True
    return adj


def direct_objective(X: np.ndarray, d_sen: float) -> float:
    """``eqn: obj-coverage`` summed over ordered pairs as printed, with our max(0, .)."""
    n = len(X)
    total = 0.0
    for i in range(n):
        inner = 0.0
        for j in range(n):
            if j != i:
                inner += max(0.0, 2 * d_sen - math.dist(X[i], X[j])) ** 2 / 2
        total += d_sen ** 2 - inner
    return math.pi * total


def direct_max_violation(X: np.ndarray, adj: np.ndarray, target: np.ndarray, p: FormationParams) -> float:
    """Largest violation [m] of ``eqn: con-collision`` .. ``eqn: teamdist2target``, pair by pair."""
    n = len(X)
    worst = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            d = math.dist(X[i], X[j])
            worst = max(worst, p.d_safe - d)
            if adj[i, j]:
                worst = max(worst, d - p.d_comm)
        for k in range(3):
            worst = max(worst, p.box_min[k] - X[i, k], X[i, k] - p.box_max[k])
    cx, cy = sum(x[0] for x in X) / n, sum(x[1] for x in X) / n
    return max(worst, math.hypot(cx - target[0], cy - target[1]) - p.team_target_distance)


def check_feasible(result, adj, target=TARGET, p=PARAMS) -> None:
    assert result.positions.shape == (adj.shape[0], 3)
    assert result.feasible, result.message
    assert direct_max_violation(result.positions, adj, target, p) <= FEASIBILITY_TOL
    assert result.max_violation == pytest.approx(max(0.0, direct_max_violation(result.positions, adj, target, p)),
                                                 abs=1e-9)
    assert result.objective == pytest.approx(direct_objective(result.positions, p.d_sen), rel=1e-12)
    assert not infeasibility_reasons(adj, target, p)  # a "proof" of infeasibility would be wrong


# Tolerance of the tree oracle: the polish keeps a 1e-7 d_mc safety margin on every constraint,
# which costs (n-1) 2 (2 d_sen - d_mc) d_mc 1e-7 pi ~ 7e-3 m^2 at n = 30 (relative 4e-7). 1e-5
# relative is pi * 0.055 m^2 at n = 30: one non-edge pair overlapping by 0.23 m, or one edge
# short of d_mc by 2 mm, would already fail, so only the optimal structure passes.
TREE_REL_TOL = 1e-5


@pytest.mark.parametrize('n', [5, 10, 20, 30])
def test_line_reaches_tree_optimum_and_is_feasible(n):
    adj = line_graph(n)
    result = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(n))
    check_feasible(result, adj)
    optimum = tree_coverage_optimum(n, PARAMS.d_sen, PARAMS.d_comm)
    assert result.objective == pytest.approx(optimum, rel=TREE_REL_TOL)
    assert result.objective <= optimum + 1e-9


@pytest.mark.parametrize('n', [6, 12, 25, 30])
def test_random_tree_reaches_tree_optimum_and_is_feasible(n):
    adj = random_tree(n, np.random.default_rng(1000 + n))
    result = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(n))
    check_feasible(result, adj)
    assert result.objective == pytest.approx(tree_coverage_optimum(n, PARAMS.d_sen, PARAMS.d_comm),
                                             rel=TREE_REL_TOL)


def test_tetrahedral_star_reaches_tree_optimum():
    # Four leaves at d_mc = 25 pairwise >= 40 apart needs angles >= 106.3 deg: only the regular
    # tetrahedron (109.5 deg) works, a tight case for the search.
    adj = star_graph(4)
    result = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(3))
    check_feasible(result, adj)
    assert result.objective == pytest.approx(tree_coverage_optimum(5, PARAMS.d_sen, PARAMS.d_comm),
                                             rel=TREE_REL_TOL)


@pytest.mark.parametrize('n, extra, seed', [(5, 2, 0), (10, 3, 1), (20, 3, 2), (30, 3, 3)])
def test_graph_with_cycles_is_feasible_and_below_edge_bound(n, extra, seed):
    rng = np.random.default_rng(seed)
    adj = add_random_edges(random_tree(n, rng), extra, rng)
    result = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(seed))
    check_feasible(result, adj)
    # Every edge overlaps by at least 2 d_sen - d_mc: an upper bound no formation can beat.
    edges = int(adj.sum()) // 2
    bound = math.pi * (n * PARAMS.d_sen ** 2 - edges * (2 * PARAMS.d_sen - PARAMS.d_comm) ** 2)
    assert result.objective <= bound + 1e-6


def test_off_centre_target_still_feasible():
    adj = line_graph(10)
    target = np.array([45.0, -40.0])
    result = synthesize_formation(adj, target, PARAMS, np.random.default_rng(7))
    check_feasible(result, adj, target)


def test_same_seed_same_result_and_other_seed_still_optimal():
    adj = add_random_edges(random_tree(12, np.random.default_rng(5)), 2, np.random.default_rng(6))
    a = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(42))
    b = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(42))
    np.testing.assert_array_equal(a.positions, b.positions)
    assert (a.objective, a.max_violation, a.message) == (b.objective, b.max_violation, b.message)
    c = synthesize_formation(line_graph(12), TARGET, PARAMS, np.random.default_rng(43))
    assert c.objective == pytest.approx(tree_coverage_optimum(12, PARAMS.d_sen, PARAMS.d_comm), rel=TREE_REL_TOL)


def test_warm_start_from_optimum_barely_moves():
    adj = random_tree(15, np.random.default_rng(9))
    cold = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(1))
    warm = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(2), initial=cold.positions)
    check_feasible(warm, adj)
    assert warm.objective >= cold.objective - 1e-6 * abs(cold.objective)
    # The optimum is degenerate (leaves swing freely around their parents): without the warm
    # start another seed lands elsewhere; with it no robot moves a metre (edges are 25 m).
    other = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(2))
    assert np.linalg.norm(other.positions - cold.positions, axis=1).max() > 10.0
    assert np.linalg.norm(warm.positions - cold.positions, axis=1).max() < 1.0


def test_poor_warm_start_does_not_cost_coverage():
    # A feasible but crowded start (a straight line at spacing d_s): the answer must still be
    # within warm_start_tolerance of the tree optimum.
    adj = line_graph(10)
    initial = np.column_stack([np.linspace(-45.0, 45.0, 10), np.full(10, 25.0), np.full(10, 50.0)])
    result = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(4), initial=initial)
    check_feasible(result, adj)
    optimum = tree_coverage_optimum(10, PARAMS.d_sen, PARAMS.d_comm)
    assert coverage_objective(initial, PARAMS.d_sen) < 0.5 * optimum
    assert result.objective >= (1.0 - PARAMS.warm_start_tolerance) * optimum


def test_warm_start_after_adding_an_edge_is_feasible():
    adj = line_graph(10)
    cold = synthesize_formation(adj, TARGET, PARAMS, np.random.default_rng(1))
    new = adj.copy()
    new[0, 5] = new[5, 0] = True  # robots 0 and 5 were about 5 hops apart
    warm = synthesize_formation(new, TARGET, PARAMS, np.random.default_rng(2), initial=cold.positions)
    check_feasible(warm, new)


def test_objective_function_matches_direct_evaluation():
    rng = np.random.default_rng(11)
    for n in (1, 2, 7, 20):
        X = rng.uniform(-30.0, 30.0, (n, 3))
        assert coverage_objective(X, 20.0) == pytest.approx(direct_objective(X, 20.0), rel=1e-12, abs=1e-9)
    far = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    assert coverage_objective(far, 20.0) == pytest.approx(2 * math.pi * 400.0)  # no overlap: two discs
    touching = np.array([[0.0, 0.0, 0.0], [25.0, 0.0, 0.0]])
    assert coverage_objective(touching, 20.0) == pytest.approx(math.pi * (800.0 - 15.0 ** 2))


def full_energy(X: np.ndarray, adj: np.ndarray, target: np.ndarray, p: FormationParams) -> float:
    """Annealing energy recomputed from scratch, pair by pair: coverage deficit + w * squared violations."""
    n = len(X)
    deficit, viol = 0.0, 0.0
    for i in range(n):
        for j in range(i + 1, n):
            d = math.dist(X[i], X[j])
            deficit += max(0.0, 2 * p.d_sen - d) ** 2
            viol += max(0.0, p.d_safe - d) ** 2 + (max(0.0, d - p.d_comm) ** 2 if adj[i, j] else 0.0)
        for k in range(3):
            viol += max(0.0, p.box_min[k] - X[i, k]) ** 2 + max(0.0, X[i, k] - p.box_max[k]) ** 2
    c = X[:, :2].mean(axis=0)
    viol += max(0.0, math.hypot(*(c - target)) - p.team_target_distance) ** 2
    return deficit + p.anneal_penalty_weight * viol


@pytest.mark.parametrize('kernel', FORMATION_KERNELS)
def test_incremental_move_energies_match_full_recomputation(kernel):
    rng = np.random.default_rng(21)
    n = 12
    adj = add_random_edges(random_tree(n, rng), 3, rng)
    X = rng.uniform([-60.0, -60.0, -10.0], [60.0, 110.0, 110.0], (n, 3))  # some robots outside the box
    target = np.array([30.0, -20.0])
    prob = FormationProblem(adj, target, dataclasses.replace(PARAMS, kernel=kernel))
    mask = np.ones(n, bool)
    for i in (0, 5, 11):
        cand = np.vstack([X[i], X[i] + rng.normal(0.0, 15.0, (6, 3))])
        mask[i] = False
        e = move_energies(prob, i, cand, X, mask, X[:, :2].mean(axis=0), X[i])
        mask[i] = True
        base = full_energy(X, adj, target, PARAMS)
        for k in range(1, len(cand)):
            moved = X.copy()
            moved[i] = cand[k]
            assert e[k] - e[0] == pytest.approx(full_energy(moved, adj, target, PARAMS) - base, rel=1e-9, abs=1e-6)


def test_single_robot_sits_on_target():
    result = synthesize_formation(np.zeros((1, 1), bool), TARGET, PARAMS, np.random.default_rng(0))
    assert result.feasible
    assert result.objective == pytest.approx(math.pi * PARAMS.d_sen ** 2)


def test_star_beyond_cap_bound_is_reported_infeasible():
    # d_mc = d_s: leaves sit on the sphere of radius d_s, pairwise >= d_s, i.e. 60 deg apart;
    # spherical caps of half-angle 30 deg admit at most 14 of them.
    p = dataclasses.replace(PARAMS, d_comm=10.0)
    result = synthesize_formation(star_graph(15), TARGET, p, np.random.default_rng(0))
    assert not result.feasible
    assert result.max_violation > FEASIBILITY_TOL
    assert 'neighbours' in result.message and 'infeasible' in result.message


def test_star_at_kissing_number_is_feasible():
    # 12 leaves can touch (icosahedron, edge 1.05 d_s): feasible although every edge must sit at
    # exactly d_s = d_mc.
    p = dataclasses.replace(PARAMS, d_comm=10.0)
    adj = star_graph(12)
    result = synthesize_formation(adj, TARGET, p, np.random.default_rng(0))
    check_feasible(result, adj, TARGET, p)


def test_star_beyond_kissing_number_is_not_feasible():
    # 13 unit spheres cannot touch one unit sphere (kissing number 12): no proof is built in, the
    # search must still say it found nothing feasible (one short attempt keeps the test fast).
    p = dataclasses.replace(PARAMS, d_comm=10.0, restarts=0, polish_max_iter=50)
    result = synthesize_formation(star_graph(13), TARGET, p, np.random.default_rng(0))
    assert not result.feasible
    assert result.max_violation > FEASIBILITY_TOL
    assert direct_max_violation(result.positions, star_graph(13), TARGET, p) == pytest.approx(result.max_violation)


def test_box_too_small_is_reported_infeasible():
    p = dataclasses.replace(PARAMS, box_min=(0.0, 0.0, 0.0), box_max=(5.0, 5.0, 5.0))
    result = synthesize_formation(line_graph(3), np.array([2.5, 2.5]), p, np.random.default_rng(0))
    assert not result.feasible and 'box' in result.message


def test_box_volume_bound_is_reported_infeasible():
    # A 40 x 40 x 10 m slab grown by d_s has 50 * 50 * 20 = 50000 m^3; disjoint balls of diameter
    # d_s = 10 m take (pi/6) 1000 = 523.6 m^3 each, so 96 or more robots cannot fit (30 may).
    p = dataclasses.replace(PARAMS, box_min=(-20.0, -20.0, 0.0), box_max=(20.0, 20.0, 10.0))
    reasons = infeasibility_reasons(line_graph(200), np.zeros(2), p)
    assert any('cannot hold' in r for r in reasons)
    assert not infeasibility_reasons(line_graph(30), np.zeros(2), p)


def test_unreachable_centroid_is_reported_infeasible():
    result = synthesize_formation(line_graph(5), np.array([500.0, 0.0]), PARAMS, np.random.default_rng(0))
    assert not result.feasible
    assert 'centroid' in result.message
    assert result.max_violation == pytest.approx(
        direct_max_violation(result.positions, line_graph(5), np.array([500.0, 0.0]), PARAMS))


@pytest.mark.parametrize('adjacency, field', [
    (np.zeros((3, 2), bool), 'adjacency'),
    (np.array([[0, 1], [0, 0]]), 'adjacency'),
    (np.array([[0, 2], [2, 0]]), 'adjacency'),
    (np.eye(2, dtype=bool), 'adjacency'),
    (np.zeros((0, 0), bool), 'adjacency'),
])
def test_bad_adjacency_raises(adjacency, field):
    with pytest.raises(ValueError, match=field):
        synthesize_formation(adjacency, TARGET, PARAMS, np.random.default_rng(0))


@pytest.mark.parametrize('target', [np.zeros(3), np.array([np.nan, 0.0]), np.zeros((1, 2))])
def test_bad_target_raises(target):
    with pytest.raises(ValueError, match='target_centroid'):
        synthesize_formation(line_graph(3), target, PARAMS, np.random.default_rng(0))


@pytest.mark.parametrize('initial', [np.zeros((2, 3)), np.zeros((3, 2)), np.full((3, 3), np.inf)])
def test_bad_initial_raises(initial):
    with pytest.raises(ValueError, match='initial'):
        synthesize_formation(line_graph(3), TARGET, PARAMS, np.random.default_rng(0), initial=initial)


def test_zero_one_integer_adjacency_accepted():
    result = synthesize_formation(line_graph(4).astype(int), TARGET, PARAMS, np.random.default_rng(0))
    check_feasible(result, line_graph(4))


def test_random_graph_helpers_give_capped_trees_and_exactly_the_edges_asked_for():
    """The instances the formation tests and bench_formation.py share: a tree has n - 1 edges, is
    connected and respects the degree cap; add_random_edges keeps every edge and adds `count`."""
    from base_station.graphs import is_connected

    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 30):
        tree = random_tree(n, rng)
        assert int(np.triu(tree, 1).sum()) == n - 1 and is_connected(tree)
        assert tree.sum(axis=1).max(initial=0) <= 3 and np.array_equal(tree, tree.T)
    more = add_random_edges(tree, 4, rng)
    assert np.all(more[tree]) and int(np.triu(more & ~tree, 1).sum()) == 4 and np.array_equal(more, more.T)
    assert not np.any(np.diag(more))
    with pytest.raises(ValueError, match='count'):
        add_random_edges(line_graph(3), 2, rng)


# -- the compiled kernels (base_station.formation_kernels) against the numpy reference -----------

#: No time limit, so both kernels run the same attempts whatever the machine's load.
NUMPY = dataclasses.replace(PARAMS, kernel='numpy', time_limit_s=1e6)
COMPILED = dataclasses.replace(PARAMS, kernel='compiled', time_limit_s=1e6)
RECORDED = Path(__file__).parent / 'data' / 'formation_decisions_n30.json'


def test_default_kernel_is_compiled_and_a_bad_kernel_is_named():
    assert FormationParams().kernel == 'compiled'
    with pytest.raises(ValueError, match=r"kernel: expected one of \('numpy', 'compiled'\), got 'fortran'"):
        FormationParams(kernel='fortran')


def _graph_with_isolated_robot(n: int, rng: np.random.Generator) -> np.ndarray:
    """A random tree on robots 0..n-2 with three extra edges, and robot n-1 without neighbours."""
    adj = np.zeros((n, n), bool)
    adj[:-1, :-1] = add_random_edges(random_tree(n - 1, rng), min(3, (n - 2) * (n - 3) // 2), rng)
    return adj


@pytest.mark.parametrize('n', [2, 5, 12, 30])
def test_compiled_move_energies_equal_numpy_reference(n):
    rng = np.random.default_rng(50 + n)
    adj = _graph_with_isolated_robot(n, rng) if n > 3 else line_graph(n)
    X = rng.uniform([-70.0, -70.0, -20.0], [70.0, 120.0, 120.0], (n, 3))  # some outside the box
    target = rng.uniform(-40.0, 40.0, 2)
    probs = {k: FormationProblem(adj, target, dataclasses.replace(PARAMS, kernel=k)) for k in FORMATION_KERNELS}
    for i in range(n):
        # Candidates exactly at d_s, d_mc and 2 d_sen from robot j (the terms' kinks), and random ones.
        j = (i + 1) % n
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        cand = np.vstack([X[i], X[j] + PARAMS.d_safe * u, X[j] + PARAMS.d_comm * u, X[j] + 2 * PARAMS.d_sen * u,
                          X[i] + rng.normal(0.0, 20.0, (12, 3))])
        for mask in (np.arange(n) != i, (rng.random(n) < 0.5) & (np.arange(n) != i), np.zeros(n, bool)):
            for centroid in (None, X[:, :2].mean(axis=0)):
                for anchor in (None, X[i] + rng.normal(0.0, 3.0, 3)):
                    ref, got = (move_energies(probs[k], i, cand, X, mask, centroid,
                                              None if centroid is None else X[i].copy(), anchor, 0.1)
                                for k in FORMATION_KERNELS)
                    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize('n, warm', [(2, False), (5, False), (5, True), (12, True), (30, False), (30, True)])
def test_compiled_annealing_makes_the_numpy_moves(n, warm):
    """Same draws, same moves: the layouts agree to 1e-9 m after thousands of moves (one choice
    differing anywhere would move a robot by metres)."""
    rng = np.random.default_rng(70 + n)
    adj = _graph_with_isolated_robot(n, rng) if n > 3 else line_graph(n)
    target = np.array([5.0, 20.0])
    out = {}
    for kernel, params in (('numpy', NUMPY), ('compiled', COMPILED)):
        prob = FormationProblem(adj, target, params)
        draws = np.random.default_rng(n)
        start = constructive_layout(prob, draws)
        out[kernel] = start, anneal(prob, start + (3.0 if warm else 0.0), draws, 100 * n,
                                    *(((1.6e-1, 1.6e-4, 1.25, 0.025) if warm else (160.0, 1.6e-3, 12.5, 0.025))),
                                    16, anchor=start if warm else None, anchor_weight=0.1)
    np.testing.assert_allclose(out['compiled'][0], out['numpy'][0], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(out['compiled'][1], out['numpy'][1], rtol=0.0, atol=1e-9)
    assert np.abs(out['numpy'][1] - out['numpy'][0] - (3.0 if warm else 0.0)).max() > 1.0  # robots did move


def _recorded():
    with open(RECORDED) as fh:
        data = json.load(fh)
    params = FormationParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in data['formation'].items()})
    return params, data['decisions']


@pytest.mark.parametrize('index', [0, 1, 2], ids=['tcgmc', 'tcamc', 'rcgmc'])
def test_compiled_formation_equals_numpy_on_recorded_decisions(index):
    """Paper preset, n = 30: the graph the station decided and the team's positions at the
    decision, warm-started as ``BaseStation.observe`` does; both kernels give the same layout."""
    params, decisions = _recorded()
    dec = decisions[index]
    adj = np.zeros((dec['n'], dec['n']), bool)
    for i, j in dec['edges']:
        adj[i, j] = adj[j, i] = True
    results = {k: synthesize_formation(adj, np.array(dec['centroid']),
                                       dataclasses.replace(params, kernel=k, time_limit_s=1e6),
                                       np.random.default_rng([dec['seed'], dec['step']]),
                                       initial=np.array(dec['positions']))
               for k in FORMATION_KERNELS}
    ref, got = results['numpy'], results['compiled']
    check_feasible(got, adj, np.array(dec['centroid']), params)
    np.testing.assert_allclose(got.positions, ref.positions, rtol=0.0, atol=1e-9)
    assert got.objective == pytest.approx(ref.objective, rel=1e-12)
    assert got.message == ref.message
