"""Configuration generation: branch and bound vs exhaustive enumeration, validity, variants."""

import itertools

import numpy as np
import pytest

from base_station.baselines import greedy_configuration, none_configuration, random_configuration
from base_station.branch_and_bound import generate_configuration
from base_station.dense_model import DenseGraphModel
from base_station.enumeration import admissible_graphs, enumerate_configurations
from base_station.graphs import (connectivity_margin, edge_changes, is_connected, line_graph,
                                 metropolis_hastings, non_edges, with_edges)
from base_station.instances import random_covariances
from base_station.objectives import fused_amf_covariances, fused_gmf_covariances, objective_value, stack_covariances
from base_station.params import ReconfigParams
from mtt_msgs_py.types import Configuration

MISDP_VARIANTS = ('rcgmc', 'tcgmc', 'rcamc', 'tcamc')


def assert_valid(res, adjacency, budget):
    A, Pi = res.weights, res.adjacency
    n = A.shape[0]
    np.testing.assert_allclose(A, A.T, atol=1e-12)
    np.testing.assert_allclose(A.sum(axis=1), 1.0, atol=1e-9)
    assert A.min() >= 0.0 and np.diag(A).min() > 0
    off = ~Pi & ~np.eye(n, dtype=bool)
    assert np.all(A[off] == 0.0), 'weights outside the graph'
    assert is_connected(Pi)
    added, removed = edge_changes(adjacency, Pi)
    assert len(added) + len(removed) <= budget


def line_instance(seed: int, n: int, degraded: int) -> tuple:
    """``(covariances (n, 2, 4, 4), line graph, nu)`` of a seeded instance with one degraded robot."""
    stack = stack_covariances(random_covariances(np.random.default_rng(seed), n, 2, degraded), n)
    return stack, line_graph(n), connectivity_margin(n, 1e-3)


# two seeds a size, one at n = 6 (its e = 2 enumeration takes about 14 s)
CASES = [(n, e, seed) for n in range(2, 7) for e in (1, 2)
         for seed in ((0, 1) if n <= 4 else (2, 3) if n == 5 else (2,))]


@pytest.mark.parametrize('n,e,seed', CASES, ids=[f'n{n}-e{e}-s{s}' for n, e, s in CASES])
def test_branch_and_bound_matches_enumeration(n, e, seed):
    rng = np.random.default_rng(seed)
    alpha = 2 if n <= 5 else 1
    degraded = int(rng.integers(n))
    covs = random_covariances(rng, n, alpha, degraded)
    params = ReconfigParams(edge_budget=e)
    adj = line_graph(n)
    for variant in MISDP_VARIANTS:
        res = generate_configuration(variant, covs, adj, degraded, params)
        # Oracle: every admissible Pi, removals included, solved by the independent fixed-graph model.
        ref = enumerate_configurations(variant, covs, adj, degraded, params, additions_only=False)
        assert res.status == 'optimal', (variant, res.status)
        assert ref.failed_connected == 0, variant
        assert res.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-9), variant
        assert res.gap <= 1e-6
        assert_valid(res, adj, e)
        # The reported objective is the objective of the returned weights.
        assert objective_value(variant, res.weights, stack_covariances(covs, n), degraded) == \
            pytest.approx(res.objective, rel=1e-12)


def test_connectivity_lmi_rejects_disconnected_graph():
    rng = np.random.default_rng(3)
    n = 5
    covs = stack_covariances(random_covariances(rng, n, 1, 0), n)
    model = DenseGraphModel('rcamc', covs, 0, connectivity_margin(n, 1e-3), 1e-3)
    adj = line_graph(n)
    assert model.solve(adj)[0] == 'optimal'
    cut = adj.copy()
    cut[1, 2] = cut[2, 1] = False
    assert not is_connected(cut)
    assert model.solve(cut)[0] == 'infeasible'
    # And the enumeration counts every disconnected Pi within the budget as infeasible.
    ref = enumerate_configurations('rcamc', list(covs), adj, 0, ReconfigParams(edge_budget=1))
    disconnected = sum(not is_connected(pi) for pi, _ in admissible_graphs(adj, 1))
    assert ref.infeasible + ref.failed == disconnected == n - 1 and ref.failed_connected == 0


def test_tcgmc_optimum_is_the_mean_trace_of_the_fused_covariances_and_matches_the_oracle():
    """TCGMC's blocks against the oracle's direct ``Tr(Delta^-1)`` model (cvxpy's tr_inv atom, no
    Schur complements), and its objective against the GMF-fused covariances in closed form."""
    for seed, (n, e) in enumerate([(3, 1), (4, 1), (4, 2)]):
        rng = np.random.default_rng(10 + seed)
        covs = random_covariances(rng, n, 2, 1)
        params = ReconfigParams(edge_budget=e)
        dec = generate_configuration('tcgmc', covs, line_graph(n), 1, params)
        ref = enumerate_configurations('tcgmc', covs, line_graph(n), 1, params, additions_only=True)
        assert dec.status == 'optimal'
        assert dec.objective == pytest.approx(ref.objective, rel=1e-6)
        # Objective = mean trace of the GMF-fused covariances (eqn: GMF covariance rule).
        fused = fused_gmf_covariances(dec.weights, stack_covariances(covs, n))
        assert dec.objective == pytest.approx(np.trace(fused, axis1=-2, axis2=-1).mean(), rel=1e-9)


@pytest.mark.parametrize('seed', range(4))
def test_robot_centric_never_worse_than_none(seed):
    rng = np.random.default_rng(20 + seed)
    n = 6
    degraded = int(rng.integers(n))
    covs = random_covariances(rng, n, 2, degraded)
    stack = stack_covariances(covs, n)
    adj = line_graph(n)
    none = none_configuration(adj)
    params = ReconfigParams(edge_budget=1)
    amf = generate_configuration('rcamc', covs, adj, degraded, params)
    tr = lambda P: np.trace(P[degraded], axis1=-2, axis2=-1).mean()  # noqa: E731
    assert tr(fused_amf_covariances(amf.weights, stack)) <= tr(fused_amf_covariances(none.weights, stack)) + 1e-9
    gmf = generate_configuration('rcgmc', covs, adj, degraded, params)
    assert tr(fused_gmf_covariances(gmf.weights, stack)) <= tr(fused_gmf_covariances(none.weights, stack)) + 1e-9


def test_tcamc_paper_is_degenerate_and_ours_is_not():
    rng = np.random.default_rng(5)
    n, degraded = 5, 2
    covs = random_covariances(rng, n, 2, degraded)
    stack = stack_covariances(covs, n)
    adj = line_graph(n)
    params = ReconfigParams(edge_budget=1)
    model_paper = DenseGraphModel('tcamc_paper', stack, degraded, connectivity_margin(n, 1e-3), 1e-3)
    model_ours = DenseGraphModel('tcamc', stack, degraded, connectivity_margin(n, 1e-3), 1e-3)
    paper_vals, our_vals = [], []
    for pi, _ in admissible_graphs(adj, 1, additions_only=True):
        paper_vals.append(model_paper.solve(pi)[1])
        our_vals.append(model_ours.solve(pi)[1])
    # The paper's objective is the same for every configuration (columns of A sum to 1) ...
    assert np.ptp(paper_vals) <= 1e-7 * abs(paper_vals[0])
    assert paper_vals[0] == pytest.approx(np.trace(stack, axis1=-2, axis2=-1).mean(), rel=1e-7)
    # ... ours separates them, and its optimum beats the current graph.
    assert np.ptp(our_vals) > 1e-2 * abs(our_vals[0])
    ours = generate_configuration('tcamc', covs, adj, degraded, params)
    paper = generate_configuration('tcamc_paper', covs, adj, degraded, params)
    assert ours.objective < our_vals[0] - 1e-6
    assert paper.added == []  # every configuration ties, so no edge is added
    assert ours.added != []


def test_alpha_zero_keeps_the_current_configuration():
    n = 5
    adj = line_graph(n)
    covs = [np.zeros((0, 4, 4)) for _ in range(n)]
    for variant in MISDP_VARIANTS:
        res = generate_configuration(variant, covs, adj, 1, ReconfigParams())
        assert res.status == 'no_tgcs' and res.ok
        np.testing.assert_array_equal(res.adjacency, adj)
        np.testing.assert_allclose(res.weights, metropolis_hastings(adj))
        assert_valid(res, adj, 1)


def test_time_limit_returns_best_found_with_gap():
    rng = np.random.default_rng(7)
    n = 8
    covs = random_covariances(rng, n, 2, 3)
    res = generate_configuration('tcgmc', covs, line_graph(n), 3, ReconfigParams(edge_budget=2), time_limit_s=1e-3)
    assert res.status == 'time_limit' and res.ok
    assert res.gap > 0 and res.bound <= res.objective
    assert_valid(res, line_graph(n), 2)


def test_solver_failure_is_reported_not_raised(monkeypatch):
    from base_station import fixed_graph
    from base_station.fixed_graph import GraphSolution

    monkeypatch.setattr(fixed_graph.FixedGraphSolver, 'solve',
                        lambda self, added=(), relax=(), budget=1, time_limit_s=None, **kw:
                        GraphSolution('solver_error: boom'))
    rng = np.random.default_rng(8)
    res = generate_configuration('rcgmc', random_covariances(rng, 4, 1, 0), line_graph(4), 0, ReconfigParams())
    assert not res.ok and res.status.startswith('solver_error')


def test_bad_input_raises_value_error():
    n = 4
    rng = np.random.default_rng(9)
    covs = random_covariances(rng, n, 1, 0)
    with pytest.raises(ValueError, match='variant'):
        generate_configuration('xyz', covs, line_graph(n), 0, ReconfigParams())
    with pytest.raises(ValueError, match='degraded'):
        generate_configuration('rcgmc', covs, line_graph(n), 7, ReconfigParams())
    with pytest.raises(ValueError, match='covariances'):
        generate_configuration('rcgmc', covs[:3], line_graph(n), 0, ReconfigParams())
    bad = [c.copy() for c in covs]
    bad[1][0] = -np.eye(4)
    with pytest.raises(ValueError, match='covariances'):
        generate_configuration('rcgmc', bad, line_graph(n), 0, ReconfigParams())
    with pytest.raises(ValueError, match='adjacency'):
        generate_configuration('rcgmc', covs, np.zeros((n, n), bool), 0, ReconfigParams())


def test_baselines_are_valid():
    n = 7
    adj = line_graph(n)
    trace = np.array([3.0, 1.0, 2.0, 9.0, 0.5, 4.0, 0.5])
    g = greedy_configuration(adj, 3, trace)
    assert g.added == [[3, 4]] or g.added == [[3, 6]]
    assert g.added == [[3, 6]] or trace[4] < trace[6]
    # 4 is a neighbour of 3 already: the best non-neighbour is 6 (0.5, ties -> lowest index).
    assert g.added == [[3, 6]]
    np.testing.assert_allclose(g.weights, metropolis_hastings(g.adjacency))
    counts = {}
    for seed in range(300):
        r = random_configuration(adj, np.random.default_rng(seed))
        counts[tuple(r.added[0])] = counts.get(tuple(r.added[0]), 0) + 1
        assert_valid(r, adj, 1)
    assert set(counts) == set(non_edges(adj))  # every non-edge can be drawn
    a = random_configuration(adj, np.random.default_rng(1))
    b = random_configuration(adj, np.random.default_rng(1))
    assert a.added == b.added
    for r in (g, none_configuration(adj)):
        assert_valid(r, adj, 1)
    full = np.ones((3, 3), bool) & ~np.eye(3, dtype=bool)
    assert greedy_configuration(full, 0, np.ones(3)).added == []


def test_metropolis_hastings_and_density():
    rng = np.random.default_rng(11)
    for _ in range(20):
        n = int(rng.integers(2, 9))
        adj = line_graph(n)
        for i, j in itertools.combinations(range(n), 2):
            if rng.random() < 0.3:
                adj[i, j] = adj[j, i] = True
        W = metropolis_hastings(adj)
        np.testing.assert_allclose(W.sum(axis=0), 1.0)
        np.testing.assert_allclose(W, W.T)
        assert np.diag(W).min() > 0 and np.all(W[~adj & ~np.eye(n, dtype=bool)] == 0)
        pairs = list(itertools.combinations(range(n), 2))
        density = Configuration(epoch=0, start_step=0, adjacency=adj, weights=W).edge_density
        assert density == pytest.approx(sum(bool(adj[i, j]) for i, j in pairs) / len(pairs))


BOUND_CASES = [(n, seed) for n in (5, 6) for seed in (40, 41)]


@pytest.mark.parametrize('n,seed', BOUND_CASES, ids=[f'n{n}-s{s}' for n, s in BOUND_CASES])
@pytest.mark.parametrize('variant', MISDP_VARIANTS + ('tcamc_paper',))
def test_sparse_solver_matches_cvxpy_and_its_bounds_are_valid(variant, n, seed):
    """The edge-weight solver against the independent cvxpy model on every graph within two
    additions; every dual bound, relaxation and outer approximation stays below the exact optima."""
    from base_station.fixed_graph import FixedGraphSolver

    rng = np.random.default_rng(seed)
    degraded = int(rng.integers(n))
    stack = stack_covariances(random_covariances(rng, n, 2, degraded), n)
    adj = line_graph(n)
    nu = connectivity_margin(n, 1e-3)
    ref = DenseGraphModel(variant, stack, degraded, nu, 1e-3)
    fast = FixedGraphSolver(variant, stack, adj, degraded, nu, 1e-3)
    cands = non_edges(adj)
    graphs = [()] + [(c,) for c in cands] + list(itertools.combinations(cands, 2))
    exact = {}
    for g in graphs:
        sol = fast.solve(g)
        st, val, _ = ref.solve(with_edges(adj, list(g)))
        assert sol.ok and st == 'optimal'
        assert sol.value == pytest.approx(val, rel=1e-6, abs=1e-9), g
        exact[g] = min(sol.value, val)
    tol = 1e-7 * max(abs(v) for v in exact.values())
    # Dual bounds of a few solves hold for every graph, including graphs other than the solved one.
    for solved in graphs[:4]:
        sol = fast.solve(solved)
        for g in graphs:
            pairs = np.array(g, dtype=np.int64).reshape(1, -1, 2)
            assert sol.bound(pairs)[0] <= exact[g] + tol, (solved, g)
    # Relaxations over a candidate set bound every graph with at most `budget` of them.
    for budget in (1, 2):
        rel = fast.solve(relax=tuple(cands), budget=budget)
        assert rel.ok and rel.value <= min(v for g, v in exact.items() if len(g) <= budget) + tol
    rel = fast.solve(added=(cands[0],), relax=tuple(cands[1:]), budget=1)
    assert rel.value <= min(v for g, v in exact.items() if cands[0] in g) + tol
    if variant == 'tcgmc':
        # Tangent cuts under-estimate: the outer approximation's bound is below the optimum, and its
        # weights are feasible, so their true objective is above it.
        # Probe bounds: the solved graph's multipliers with a tangent moved onto each candidate.
        singles = np.array(cands, dtype=np.int64)
        for solved in graphs[:3]:
            sol = fast.solve(solved)
            for delta in (0.1, 0.25, 0.5):
                pb = fast.probe_bounds(sol, singles, delta)
                assert np.all(pb <= np.array([exact[(c,)] for c in cands]) + tol), (solved, delta)
                twos = [g for g in graphs if len(g) == 2]
                pb2 = fast.probe_bounds_sets(sol, np.array(twos, dtype=np.int64), delta)
                assert np.all(pb2 <= np.array([exact[g] for g in twos]) + tol), (solved, delta)
        fast.add_cut(fast.solve(()).weights)
        for g in graphs[:8]:
            oa = fast.solve(g, oa=True)
            assert oa.lower <= exact[g] + tol and oa.value >= exact[g] - tol
            fast.add_cut(oa.weights)


def test_max_alpha_caps_to_the_heaviest_tgcs():
    rng = np.random.default_rng(50)
    n, degraded = 5, 1
    covs = random_covariances(rng, n, 4, degraded)
    assert ReconfigParams().max_alpha == 5
    for bad in (0, -1, 1.5, True, None, 'x', float('nan')):
        with pytest.raises(ValueError, match='max_alpha'):
            ReconfigParams(max_alpha=bad)
    adj = line_graph(n)
    for variant in MISDP_VARIANTS:
        capped = generate_configuration(variant, covs, adj, degraded, ReconfigParams(max_alpha=2))
        first_two = generate_configuration(variant, [c[:2] for c in covs], adj, degraded, ReconfigParams())
        assert capped.status == first_two.status == 'optimal'
        assert capped.objective == pytest.approx(first_two.objective, rel=1e-9)
        assert capped.added == first_two.added


def test_one_solve_cannot_overrun_the_time_limit(monkeypatch):
    """Clarabel gets the remaining time: a single solve stops at the limit instead of after it."""
    import time

    from base_station import fixed_graph
    from base_station.fixed_graph import FixedGraphSolver

    calls = []  # per Clarabel solve: (the time limit it was given, when it started, when it returned)
    real = fixed_graph.clarabel.DefaultSolver

    class Recording:
        def __init__(self, P, q, A, b, cones, settings):
            self.limit, self.started = settings.time_limit, time.perf_counter()
            self.solver = real(P, q, A, b, cones, settings)

        def solve(self):
            res = self.solver.solve()
            calls.append((self.limit, self.started, time.perf_counter()))
            return res

    monkeypatch.setattr(fixed_graph.clarabel, 'DefaultSolver', Recording)
    rng = np.random.default_rng(51)
    n = 16
    stack = stack_covariances(random_covariances(rng, n, 3, 4), n)
    adj = line_graph(n)
    solver = FixedGraphSolver('tcgmc', stack, adj, 4, connectivity_margin(n, 1e-3), 1e-3)
    cut = solver.solve(time_limit_s=1e-4)
    assert not cut.ok and 'MaxTime' in cut.status and cut.attempts == 1   # Clarabel's own stop ends the ladder
    assert calls and all(limit == 1e-3 for limit, _, _ in calls), calls  # the limit (Clarabel's floor, 1 ms)
    # The search itself: the current graph is always solved (a valid answer), then the limit holds:
    # every later solve gets at most what was left when the solve before it returned.
    calls.clear()
    limit = 0.3
    res = generate_configuration('tcgmc', list(stack), adj, 4, ReconfigParams(edge_budget=2), time_limit_s=limit)
    assert res.ok and res.status == 'time_limit' and res.bound <= res.objective
    root = next(k for k, (lim, _, _) in enumerate(calls) if lim != np.inf)
    assert root >= 1, calls                                     # the current graph, without a limit
    deadline = calls[0][1] + limit                              # the search started before its first solve
    for k in range(root, len(calls)):
        assert calls[k][0] <= max(deadline - calls[k - 1][2], 1e-3) + 1e-9, (k, calls[k], calls[k - 1])


@pytest.mark.parametrize('seed', (60, 61))
def test_branch_and_bound_on_a_general_current_graph(seed):
    """After a reconfiguration the current graph is no longer a line: a star-and-cycle graph
    (the spanning tree behind the connectivity LMI then has a hub) against the enumeration."""
    rng = np.random.default_rng(seed)
    n = 6
    adj = line_graph(n)
    for i, j in ((0, 2), (0, 3), (0, 4), (2, 5)):
        adj[i, j] = adj[j, i] = True
    degraded = int(rng.integers(n))
    covs = random_covariances(rng, n, 2, degraded)
    for e in (1, 2):
        params = ReconfigParams(edge_budget=e)
        for variant in MISDP_VARIANTS:
            res = generate_configuration(variant, covs, adj, degraded, params)
            ref = enumerate_configurations(variant, covs, adj, degraded, params, additions_only=True)
            assert res.status == 'optimal', (variant, res.status)
            assert res.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-9), (variant, e)
            assert_valid(res, adj, e)


@pytest.mark.parametrize('variant', ['rcgmc', 'tcgmc', 'rcamc'])
def test_a_failed_solve_of_the_optimum_is_never_reported_optimal(variant, monkeypatch):
    # the exact solve of the true optimal graph fails; the search may not then claim optimality
    # with a worse configuration (a cached failure settles nothing)
    from base_station import fixed_graph
    from base_station.enumeration import enumerate_configurations
    from base_station.graphs import line_graph
    orig = fixed_graph.FixedGraphSolver.solve
    checked = 0
    for seed in range(4):
        n = 5
        rng = np.random.default_rng(seed)
        deg = int(rng.integers(n))
        covs = random_covariances(rng, n, 2, deg)
        params = ReconfigParams(edge_budget=1)
        ref = enumerate_configurations(variant, covs, line_graph(n), deg, params, additions_only=True)
        new = ref.adjacency & ~line_graph(n)
        added = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(new)))]
        if not added:
            continue
        bad = tuple(added[0])

        def solve(self, added=(), relax=(), budget=1, time_limit_s=None, oa=False, cut_ids=None, _bad=bad, **kw):
            if not relax and tuple(tuple(int(v) for v in p) for p in added) == (_bad,):
                return fixed_graph.GraphSolution('solver_error: injected', tuple(added))
            return orig(self, added, relax, budget, time_limit_s, oa, cut_ids, **kw)

        monkeypatch.setattr(fixed_graph.FixedGraphSolver, 'solve', solve)
        res = generate_configuration(variant, covs, line_graph(n), deg, params)
        monkeypatch.setattr(fixed_graph.FixedGraphSolver, 'solve', orig)
        checked += 1
        assert res.adjacency is not None                    # the current graph is still an answer
        assert res.proven or res.status != 'optimal'
        if res.status == 'optimal':
            assert res.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-9)
        else:
            assert res.bound <= ref.objective + 1e-6 * max(1.0, abs(ref.objective))
    assert checked >= 2


def test_haar_basis_is_orthonormal_sparse_and_gives_the_connectivity_lmi():
    """U^T U = I and U^T 1 = 0 (closed form), at most 2 ceil(log2 n) - 1 entries per pair, and
    lambda_min(U^T L U) equals the algebraic connectivity lambda_2(L) of the dense Laplacian."""
    from base_station.fixed_graph import dfs_order, haar_basis

    rng = np.random.default_rng(70)
    for n in (2, 3, 7, 16, 30):
        adj = line_graph(n)
        for _ in range(min(3, len(non_edges(adj)))):
            cands = non_edges(adj)
            i, j = cands[int(rng.integers(len(cands)))]
            adj[i, j] = adj[j, i] = True
        U = haar_basis(adj)
        assert U.shape == (n, n - 1)
        np.testing.assert_allclose(U.T @ U, np.eye(n - 1), atol=1e-12)
        np.testing.assert_allclose(U.sum(axis=0), 0.0, atol=1e-12)
        assert sorted(dfs_order(adj)) == list(range(n))
        most = max(int((np.abs(U[a] - U[b]) > 1e-14).sum()) for a in range(n) for b in range(a + 1, n))
        assert most <= 2 * int(np.ceil(np.log2(n))) - 1
        W = np.where(adj, rng.uniform(0.0, 0.3, (n, n)), 0.0)
        W = np.triu(W, 1) + np.triu(W, 1).T
        L = np.diag(W.sum(axis=1)) - W
        if n > 1:
            assert np.linalg.eigvalsh(U.T @ L @ U)[0] == pytest.approx(np.linalg.eigvalsh(L)[1], abs=1e-12)
    disconnected = np.zeros((3, 3), bool)
    disconnected[0, 1] = disconnected[1, 0] = True
    with pytest.raises(ValueError, match='not connected'):
        haar_basis(disconnected)


def test_rcgmc_n30_alpha5_seed1_is_proven_and_matches_the_oracle_on_its_graph():
    """A badly conditioned instance of scripts/bench_reconfig.py: Clarabel can stop short on the
    optimal graph, current + (10, 22), whose best rival is current + (3, 10) (docs/DECISIONS.md).
    The cvxpy oracle (dense A-variable model) checks the optimum's value and the rival's."""
    n, alpha, degraded = 30, 5, 10
    covs = random_covariances(np.random.default_rng(1), n, alpha, degraded)
    adj = line_graph(n)
    params = ReconfigParams(edge_budget=1, max_alpha=alpha)
    res = generate_configuration('rcgmc', covs, adj, degraded, params)
    assert res.status == 'optimal' and res.proven and res.gap <= 1e-6, (res.status, res.gap)
    assert res.failed == 0
    assert_valid(res, adj, 1)
    stack = stack_covariances(covs, n)
    oracle = DenseGraphModel('rcgmc', stack, degraded, connectivity_margin(n, params.nu), params.eps_diag)
    st, value, _ = oracle.solve(res.adjacency)
    assert st == 'optimal' and res.objective == pytest.approx(value, rel=1e-6)
    st, rival, _ = oracle.solve(with_edges(adj, [(3, 10)]))
    assert st == 'optimal' and res.objective < rival - 1e-3 * abs(rival)


@pytest.mark.parametrize('variant', MISDP_VARIANTS)
def test_a_failed_solve_is_retried_then_bounded_by_its_multipliers(variant, monkeypatch):
    """Clarabel capped at 6 iterations fails in every rung (both bases): the cvxpy model solves the graph.
    With that rung failing too, the solve keeps the projected multipliers' bound, which the
    independent cvxpy optima of the graph and of others must not exceed."""
    from base_station.fixed_graph import ATTEMPTS, FixedGraphSolver, GraphSolution

    degraded = 3
    stack, adj, nu = line_instance(71, 10, degraded)
    ref = DenseGraphModel(variant, stack, degraded, nu, 1e-3)
    graph = ((3, 8),)
    others = [graph, ((3, 8), (0, 5)), ((1, 6),)]
    exact = {g: ref.solve(with_edges(adj, list(g)))[1] for g in others}
    bare = FixedGraphSolver(variant, stack, adj, degraded, nu, 1e-3)     # no fallback: no last rung
    bare.settings.max_iter = 6
    sol = bare.solve(graph)
    assert not sol.ok and sol.attempts == len(ATTEMPTS)
    solver = FixedGraphSolver(variant, stack, adj, degraded, nu, 1e-3, fallback=DenseGraphModel)
    solver.settings.max_iter = 6
    sol = solver.solve(graph)
    assert sol.ok and sol.attempts == len(ATTEMPTS) + 1
    assert sol.value == pytest.approx(exact[graph], rel=1e-6)
    monkeypatch.setattr(solver, '_solve_fallback', lambda added, t: GraphSolution('fallback solver_error', tuple(added)))
    sol = solver.solve(graph)
    assert not sol.ok and sol.status == 'solver_error: status MaxIterations'
    assert sol.attempts == len(ATTEMPTS) + 1
    tol = 1e-7 * abs(exact[graph])
    assert -np.inf < sol.lower <= exact[graph] + tol
    for g in others:
        assert sol.bound(np.array(g, np.int64).reshape(1, -1, 2))[0] <= exact[g] + tol, g


def test_without_cvxpy_the_dense_rung_fails_and_the_solve_keeps_its_bound(monkeypatch):
    """cvxpy is not needed at run time: the retry ladder's last rung (the dense model) then fails
    like the others, and the solve's bound (projected multipliers) stays below the oracle's optimum."""
    import sys

    from base_station.fixed_graph import ATTEMPTS, FixedGraphSolver

    degraded = 3
    stack, adj, nu = line_instance(71, 10, degraded)
    exact = DenseGraphModel('rcgmc', stack, degraded, nu, 1e-3).solve(with_edges(adj, [(3, 8)]))[1]
    monkeypatch.setitem(sys.modules, 'cvxpy', None)  # import cvxpy raises ImportError
    solver = FixedGraphSolver('rcgmc', stack, adj, degraded, nu, 1e-3, fallback=DenseGraphModel)
    solver.settings.max_iter = 6
    sol = solver.solve(((3, 8),))
    assert not sol.ok and sol.attempts == len(ATTEMPTS) + 1
    assert -np.inf < sol.lower <= exact + 1e-7 * abs(exact)


def test_the_search_gives_its_solvers_the_dense_model_as_their_last_rung(monkeypatch):
    from base_station import fixed_graph

    given = []
    init = fixed_graph.FixedGraphSolver.__init__

    def recording(self, *args, **kwargs):
        init(self, *args, **kwargs)
        given.append(self.fallback)

    monkeypatch.setattr(fixed_graph.FixedGraphSolver, '__init__', recording)
    rng = np.random.default_rng(3)
    n = 6
    res = generate_configuration('rcgmc', random_covariances(rng, n, 2, 1), line_graph(n), 1,
                                 ReconfigParams(edge_budget=2))
    assert res.ok and given and all(f is DenseGraphModel for f in given)


@pytest.mark.parametrize('variant', ['rcgmc', 'rcamc', 'tcamc'])
def test_failed_relaxations_are_branched_on_and_the_search_still_proves_optimality(variant, monkeypatch):
    """Every relaxation fails: the nodes are split without one down to single graphs, still proven.
    (TCGMC with e <= 2 settles graphs and pairs without relaxations.)"""
    from base_station import fixed_graph

    orig = fixed_graph.FixedGraphSolver.solve

    def solve(self, added=(), relax=(), budget=1, time_limit_s=None, oa=False, cut_ids=None, **kw):
        if relax:
            return fixed_graph.GraphSolution('solver_error: injected', tuple(added))
        return orig(self, added, relax, budget, time_limit_s, oa, cut_ids, **kw)

    n = 8
    rng = np.random.default_rng(2)
    degraded = int(rng.integers(n))
    covs = random_covariances(rng, n, 2, degraded)
    params = ReconfigParams(edge_budget=2)
    ref = enumerate_configurations(variant, covs, line_graph(n), degraded, params, additions_only=True)
    monkeypatch.setattr(fixed_graph.FixedGraphSolver, 'solve', solve)
    res = generate_configuration(variant, covs, line_graph(n), degraded, params)
    assert res.status == 'optimal' and res.proven
    assert res.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-9)
    assert res.failed > 0


def test_a_tree_basis_solve_short_of_full_accuracy_is_repeated_in_the_haar_basis(monkeypatch):
    """A tree-basis result at Clarabel's reduced tolerances is solved again in the Haar basis (same
    optimum as the cvxpy model); if every Haar try fails, the reduced-tolerance result is kept."""
    from base_station.fixed_graph import FixedGraphSolver, GraphSolution

    degraded = 3
    stack, adj, nu = line_instance(72, 10, degraded)
    exact = DenseGraphModel('rcgmc', stack, degraded, nu, 1e-3).solve(with_edges(adj, [(3, 8)]))[1]
    solver = FixedGraphSolver('rcgmc', stack, adj, degraded, nu, 1e-3)
    orig = FixedGraphSolver._solve_clarabel
    used = []

    def reduced_in_tree(self, *args):
        used.append(args[-1])
        sol = orig(self, *args)
        if args[-1] == 'tree':
            sol.inaccurate = True  # as if Clarabel had stopped at its reduced tolerances
        return sol

    monkeypatch.setattr(FixedGraphSolver, '_solve_clarabel', reduced_in_tree)
    sol = solver.solve(((3, 8),))
    assert used == ['tree', 'haar'] and sol.ok and not sol.inaccurate and sol.attempts == 2
    assert sol.value == pytest.approx(exact, rel=1e-6)

    def haar_fails(self, *args):
        if args[-1] == 'haar':
            return GraphSolution('solver_error: status NumericalError', args[0])
        return reduced_in_tree(self, *args)

    monkeypatch.setattr(FixedGraphSolver, '_solve_clarabel', haar_fails)
    sol = solver.solve(((3, 8),))
    assert sol.ok and sol.inaccurate and sol.value == pytest.approx(exact, rel=1e-6)


# (variant, n, seed, degraded scale, nu_max): instances whose current graph's optimum has the
# connectivity LMI active (K > 0), so the scaled multiplier changes the bounds.
SCALED_CASES = [('rcgmc', 6, 1, 20.0, 1e-3), ('rcamc', 8, 1, 20.0, 1e-3), ('tcamc', 6, 0, 20.0, 1e-3),
                ('tcgmc', 6, 2, 1000.0, 1.0), ('tcgmc', 8, 2, 1000.0, 1.0)]


@pytest.mark.parametrize('variant,n,seed,scale,nu_max', SCALED_CASES, ids=[f'{c[0]}-n{c[1]}' for c in SCALED_CASES])
def test_scaled_connectivity_bounds_are_valid_and_tighter(variant, n, seed, scale, nu_max):
    """The dual bounds with the connectivity multiplier scaled per graph (``theta`` in [0, 1]) stay
    below the exact optimum of every graph of one addition and of (up to 60 sampled) graphs of two
    additions (brute force), are never below the unscaled bound (``theta = 1``), and are strictly
    above it for some chord."""
    from base_station.fixed_graph import LINK_BOUND, FixedGraphSolver

    rng = np.random.default_rng(seed)
    degraded = int(rng.integers(n))
    stack = stack_covariances(random_covariances(rng, n, 2, degraded, scale=scale), n)
    adj = line_graph(n)
    # TCGMC through its Schur-complement SDP: the multipliers of Newton's last QP may leave the
    # connectivity LMI unpriced at a degenerate optimum (K about 0), which tests nothing here
    fast = FixedGraphSolver(variant, stack, adj, degraded, connectivity_margin(n, nu_max), 1e-3, newton_gap=0.0)
    cands = non_edges(adj)
    singles = np.array(cands, np.int64)
    twos = list(itertools.combinations(cands, 2))
    if len(twos) > 60:   # a seeded sample of the pairs: each exact solve of TCGMC costs ~0.15 s
        twos = [twos[i] for i in sorted(rng.choice(len(twos), 60, replace=False))]
    exact1 = np.array([fast.solve((c,)).value for c in cands])
    exact2 = np.array([fast.solve(g).value for g in twos])
    tol = 1e-7 * max(np.abs(exact1).max(), np.abs(exact2).max())
    for solved in [()] + [(c,) for c in cands[:2]]:
        sol = fast.solve(solved)
        assert sol.ok and sol.conn[0] >= 0.0
        new1 = sol.bound(singles[:, None, :])
        new2 = sol.bound(np.array(twos, np.int64))
        assert np.all(new1 <= exact1 + tol) and np.all(new2 <= exact2 + tol), solved
        # theta = 1: the bound of the multipliers as they are
        unscaled = sol.const + sol.base_penalty + np.minimum(sol.red[singles[:, 0], singles[:, 1]], 0.0) * LINK_BOUND
        assert np.all(new1 >= unscaled - 1e-12 * max(1.0, np.abs(unscaled).max()))
        if solved == ():
            assert sol.conn[0] > 0 and np.max(new1 - unscaled) > 1e-4 * np.abs(exact1).max()
        if variant == 'tcgmc':
            for delta in (0.1, 0.25):
                assert np.all(fast.probe_bounds(sol, singles, delta) <= exact1 + tol), (solved, delta)
                assert np.all(fast.probe_bounds_sets(sol, np.array(twos, np.int64), delta) <= exact2 + tol)


def test_scaled_connectivity_bound_is_the_maximum_over_theta():
    """Concave and piecewise linear in theta, with kinks only where an edge's term changes sign:
    with every column a kink column, a grid of 2001 thetas never beats it, and it is attained on it."""
    from base_station.fixed_graph import LINK_BOUND, scaled_connectivity_bound

    rng = np.random.default_rng(7)
    r = rng.normal(size=(50, 6))
    c = rng.uniform(0.0, 3.0, size=(50, 6))
    const = rng.normal(size=50)
    best = scaled_connectivity_bound(const, 0.7, r, c, 6)
    grid = np.max([const - (1 - t) * 0.7 + LINK_BOUND * np.minimum(r + (1 - t) * c, 0.0).sum(axis=1)
                   for t in np.linspace(0.0, 1.0, 2001)], axis=0)
    assert np.all(best >= grid - 1e-12)
    assert np.all(best <= grid + 0.01)


NEWTON_CASES = [(5, 0, 20.0), (8, 2, 20.0), (6, 0, 1000.0)]


@pytest.mark.parametrize('n,seed,scale', NEWTON_CASES, ids=[f'n{c[0]}-s{c[1]}-x{c[2]:g}' for c in NEWTON_CASES])
def test_tcgmc_newton_solves_match_the_oracle_with_a_valid_certificate(n, seed, scale, monkeypatch):
    """TCGMC's exact graphs by Newton's method against the cvxpy model (Tr(Delta^-1) directly) on
    the current graph and every single addition: the value above the oracle's optimum (at
    tolerance 1e-10), the certificate below it and within ``newton_gap``, the weights feasible; with too few
    iterations to certify, the Schur-complement SDP solves the graph. (With the degraded robot's
    covariances 1000x larger, the Schur-complement SDP's optimum is up to 3e-3 above the oracle's,
    which Newton's matches; the fallback is compared on the others.)"""
    from base_station import fixed_graph
    from base_station.fixed_graph import NEWTON_GAP, FixedGraphSolver

    rng = np.random.default_rng(seed)
    degraded = int(rng.integers(n))
    stack = stack_covariances(random_covariances(rng, n, 3, degraded, scale=scale), n)
    adj = line_graph(n)
    nu = connectivity_margin(n, 1e-3)
    ref = DenseGraphModel('tcgmc', stack, degraded, nu, 1e-3)
    fast = FixedGraphSolver('tcgmc', stack, adj, degraded, nu, 1e-3)
    calls = []
    real = fast._solve_newton
    monkeypatch.setattr(fast, '_solve_newton', lambda *a: calls.append(1) or real(*a))
    for g in [()] + [(c,) for c in non_edges(adj)]:
        st, val, _ = ref.solve(with_edges(adj, list(g)), tol=1e-10)
        sol = fast.solve(g)
        assert st == 'optimal' and sol.ok and sol.exact
        # a feasible point's value is above the optimum and the certificate below it (each to the
        # oracle's accuracy), and they are within NEWTON_GAP of each other
        assert sol.value >= val - 2e-8 * abs(val) and sol.lower <= val + 2e-8 * abs(val), g
        assert 0 <= sol.value - sol.lower <= NEWTON_GAP * abs(sol.value), g
        A = sol.weights
        assert np.linalg.eigvalsh(A).min() >= -1e-8 and np.diag(A).min() >= 1e-3 - 1e-8
        L = np.eye(n) - A
        assert np.sort(np.linalg.eigvalsh(L))[1] >= nu - 1e-8
        assert sol.attempts == 1 and 1 <= sol.newton_steps <= fixed_graph.NEWTON_ITERATIONS
    assert len(calls) == n * (n - 1) // 2 - (n - 1) + 1  # every exact graph went through Newton
    monkeypatch.setattr(fixed_graph, 'NEWTON_ITERATIONS', 1)
    fresh = FixedGraphSolver('tcgmc', stack, adj, degraded, nu, 1e-3)
    st, val, _ = ref.solve(adj, tol=1e-10)
    sol = fresh.solve(())
    assert sol.ok and sol.lower == sol.value and sol.newton_steps == 0  # the Schur SDP's
    if scale < 1000:
        assert sol.value == pytest.approx(val, rel=1e-7)
