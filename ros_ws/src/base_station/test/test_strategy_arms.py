"""The attribution arms of STRATEGIES: valid configurations, and what each arm changes, against independent truths."""

import dataclasses
import itertools

import numpy as np
import pytest

from base_station import strategies
from base_station.branch_and_bound import generate_configuration
from base_station.dense_model import DenseGraphModel
from base_station.enumeration import enumerate_configurations
from base_station.graphs import (connectivity_margin, consensus_gap, edge_changes, is_connected, line_graph,
                                 metropolis_hastings, non_edges, support, with_edges)
from base_station.instances import random_covariances, random_tree
from base_station.objectives import covariance_scores, objective_value, stack_covariances
from base_station.params import FormationParams, ReconfigParams
from base_station.relaxation import relaxed_configuration, round_relaxation, solve_relaxation
from base_station.station import DISCONNECTED_GAP, BaseStation
from base_station.strategies import STRATEGIES, Problem, Strategy, variant_for
from mtt_msgs_py.types import Configuration, Estimate, GaussianMixture, SensorQuality

MISDP_ARMS = [name for name, spec in STRATEGIES.items() if spec.misdp is not None]
MODELS = {'gmf': 'geometric', 'amf': 'arithmetic'}
N = 5


def positions():
    return np.column_stack([np.arange(N) * 20.0 - 40.0, np.zeros(N), np.full(N, 30.0)])


def run(strategy, fusion='gmf', counts=(2, 3, 2, 2, 4), reconfig=ReconfigParams()):
    """A 5-robot line whose robot 2 degrades at step 2, robot i with ``counts[i]`` T-GCs; ``(station, decision)``."""
    rng = np.random.default_rng(42)
    est = []
    for i, m in enumerate(counts):
        covs = np.stack([np.eye(4) * (1.0 + i) + 0.1 * np.ones((4, 4))] * max(m, 1))[:m]
        est.append(Estimate(i, 0, 0, float(m), GaussianMixture(rng.uniform(0.5, 1, m), rng.normal(size=(m, 4)) * 10, covs)
                            if m else GaussianMixture.empty()))
    bs = BaseStation(N, reconfig, FormationParams(), strategy, fusion, 0, positions())
    for step in (0, 1):
        assert bs.observe(step, [SensorQuality(i, step, 2.0) for i in range(N)], est, positions()) is None
    return bs, bs.observe(2, [SensorQuality(i, 2, 6.0 if i == 2 else 2.0) for i in range(N)], est, positions())


def problem(name, fusion, n, seed, adjacency=None, weights=None, base=ReconfigParams()):
    """A degradation of robot n // 2 on a line (or ``adjacency``), as BaseStation hands it to ``name``."""
    rng = np.random.default_rng(seed)
    degraded = n // 2
    adj = line_graph(n) if adjacency is None else adjacency
    covs = random_covariances(rng, n, 2, degraded)
    w = metropolis_hastings(adj) if weights is None else weights
    return Problem(variant_for(name, fusion), covs, adj, w, degraded, np.full(n, 2.0), STRATEGIES[name].params(base), rng)


CASES = [(name, fusion, n) for name in MISDP_ARMS for fusion in ('gmf', 'amf') for n in (4, 5, 6)]


@pytest.mark.parametrize('name,fusion,n', CASES, ids=[f'{c[0]}-{c[1]}-n{c[2]}' for c in CASES])
def test_every_arm_gives_a_valid_configuration(name, fusion, n):
    spec = STRATEGIES[name]
    p = problem(name, fusion, n, seed=10 * n + len(name))
    res = spec.decide(p)
    assert res.ok and res.status == 'optimal', res.status
    A, Pi = res.weights, res.adjacency
    Configuration(1, 1, Pi, A)                                     # what the trackers accept
    np.testing.assert_allclose(A, A.T, atol=1e-12)
    np.testing.assert_allclose(A.sum(axis=1), 1.0, atol=1e-9)
    assert A.min() >= 0.0 and np.diag(A).min() > 0
    assert is_connected(Pi)
    added, removed = edge_changes(p.adjacency, Pi)
    assert removed == [] and len(added) <= p.params.edge_budget
    nu = p.params.margin(p.adjacency)
    assert res.nu == pytest.approx(nu, abs=0)
    if name.endswith('_mh'):                                       # Metropolis-Hastings: not PSD in general
        np.testing.assert_array_equal(A, metropolis_hastings(Pi))
        assert consensus_gap(A) > 0
    else:                                                          # the MISDP's constraints
        assert np.linalg.eigvalsh(A).min() >= -1e-7
        assert consensus_gap(A) >= nu - 1e-7
        if not name.endswith('_literal'):
            assert is_connected(support(A))
    assert res.objective == pytest.approx(objective_value(p.variant, A, stack_covariances(p.covariances, n), p.degraded),
                                          rel=1e-12)
    assert res.proves == {'_mh': 'graph', '_relaxed': 'weights'}.get(name[name.rfind('_'):], 'configuration')
    assert res.proven


@pytest.mark.parametrize('family', ['tc', 'rc'])
@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_the_mh_arm_flies_the_misdp_graph_with_metropolis_hastings_weights(family, fusion):
    p = problem(f'{family}_mh', fusion, 5, seed=3)
    misdp = STRATEGIES[family].decide(dataclasses.replace(p, variant=variant_for(family, fusion)))
    res = STRATEGIES[f'{family}_mh'].decide(p)
    np.testing.assert_array_equal(res.adjacency, misdp.adjacency)
    np.testing.assert_array_equal(res.weights, metropolis_hastings(misdp.adjacency))
    assert res.details['misdp_objective'] == pytest.approx(misdp.objective, rel=1e-9)
    assert (res.bound, res.gap, res.proven) == (pytest.approx(misdp.bound, rel=1e-9), misdp.gap, misdp.proven)
    W = res.weights
    if np.linalg.eigvalsh(W).min() >= 0 and consensus_gap(W) >= res.nu:   # feasible for the MISDP: no better
        assert res.objective >= misdp.objective - 1e-9 * abs(misdp.objective)


@pytest.mark.parametrize('family', ['tc', 'rc'])
@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
@pytest.mark.parametrize('seed', [1, 2])
def test_the_weights_arm_adds_no_edge_and_is_no_worse_than_the_weights_in_force(family, fusion, seed):
    n = 5
    adj = random_tree(n, np.random.default_rng(seed))
    lazy = 0.5 * (np.eye(n) + metropolis_hastings(adj))            # feasible: PSD, gap = half MH's >= nu
    p = problem(f'{family}_weights', fusion, n, seed, adjacency=adj, weights=lazy)
    assert p.params.edge_budget == 0
    res = STRATEGIES[f'{family}_weights'].decide(p)
    np.testing.assert_array_equal(res.adjacency, adj)
    assert res.added == [] and res.proven
    covs = stack_covariances(p.covariances, n)
    assert res.objective <= objective_value(p.variant, lazy, covs, p.degraded) + 1e-9
    # the cvxpy oracle on the graph in force
    _, value, _ = DenseGraphModel(p.variant, covs, p.degraded, p.params.margin(adj), p.params.eps_diag).solve(adj)
    assert res.objective == pytest.approx(value, rel=1e-6, abs=1e-9)


def test_an_edge_budget_of_zero_is_accepted_and_keeps_the_graph():
    assert ReconfigParams(edge_budget=0).edge_budget == 0
    with pytest.raises(ValueError, match='edge_budget'):
        ReconfigParams(edge_budget=-1)
    covs = random_covariances(np.random.default_rng(0), 4, 2, 1)
    for variant in ('rcgmc', 'tcgmc', 'rcamc', 'tcamc'):
        res = generate_configuration(variant, covs, line_graph(4), 1, ReconfigParams(edge_budget=0))
        assert res.status == 'optimal' and res.proven and res.added == []
        np.testing.assert_array_equal(res.adjacency, line_graph(4))


@pytest.mark.parametrize('n,seed', [(4, 0), (5, 1), (6, 2)])
def test_tc_paper_under_amf_returns_the_graph_in_force_at_an_interior_point(n, seed):
    """TCAMC as the paper writes it is constant: the search evaluates the graph in force first and
    a tie goes to fewer edges, so no edge is added; the weights are where Clarabel's interior-point
    method ends for a zero objective, a strictly feasible point of the graph in force."""
    p = problem('tc_paper', 'amf', n, seed)
    assert p.variant == 'tcamc_paper' and variant_for('tc_paper', 'gmf') == 'tcgmc'
    res = STRATEGIES['tc_paper'].decide(p)
    np.testing.assert_array_equal(res.adjacency, p.adjacency)
    assert res.added == [] and res.proven
    A = res.weights
    covs = stack_covariances(p.covariances, n)
    assert res.objective == pytest.approx(covariance_scores(covs).sum() / n, rel=1e-12)   # the constant
    assert np.linalg.eigvalsh(A).min() > 1e-3                      # interior: PD,
    assert consensus_gap(A) > 2 * p.params.margin(p.adjacency)     # well inside the connectivity LMI,
    assert min(A[i, j] for i, j in zip(*np.nonzero(np.triu(p.adjacency)))) > 1e-3   # every edge carries weight
    assert np.diag(A).min() > 2 * p.params.eps_diag
    # any feasible configuration scores the same: the Metropolis-Hastings weights of a bigger graph too
    bigger = with_edges(p.adjacency, [non_edges(p.adjacency)[0]])
    assert objective_value('tcamc_paper', metropolis_hastings(bigger), covs, p.degraded) == pytest.approx(res.objective)


@pytest.mark.parametrize('strategy', ['tc_drop', 'rc_drop'])
def test_the_drop_arms_take_alpha_as_the_smallest_tgc_count(strategy):
    counts = (2, 3, 2, 2, 4)
    _, d = run(strategy, counts=counts)
    assert d.record['alpha'] == min(counts) and d.record['padded'] == [0] * 5
    assert np.array(d.record['covariances']).shape == (5, min(counts), 4, 4)
    assert d.configuration.epoch == 1
    _, d = run(strategy[:2], counts=counts)
    assert d.record['alpha'] == max(counts)
    _, d = run(strategy, counts=(2, 0, 2, 2, 2))                   # one robot sees nothing: alpha = 0
    assert d.record['status'] == 'no_tgcs' and d.configuration.epoch == 0


@pytest.mark.parametrize('family', ['tc', 'rc'])
def test_the_nu_arms_bound_the_gap_by_their_nu(family):
    base = ReconfigParams(nu=5e-3)                                  # the arm's value wins over the scenario's
    bs, d = run(f'{family}_nu1e-2', reconfig=base)
    assert bs.reconfig.nu == 1e-2 and bs.reconfig.nu_rule == 'exact'
    assert d.record['connectivity_margin'] == 1e-2 and d.record['consensus_gap'] >= 1e-2 * (1 - 1e-6)
    bs, d = run(f'{family}_nuhalf', reconfig=base)
    half = 0.5 * consensus_gap(metropolis_hastings(line_graph(5)))
    assert d.record['connectivity_margin'] == pytest.approx(half, rel=1e-12)
    assert consensus_gap(0.5 * (np.eye(5) + metropolis_hastings(line_graph(5)))) == pytest.approx(half, rel=1e-9)
    assert d.record['consensus_gap'] >= half * (1 - 1e-6) and d.record['status'] == 'optimal'
    # the cap: 1e-2 is above a quarter of the path's gap at n = 20, and is used as it is
    assert connectivity_margin(20, 1e-2) < 1e-2
    assert ReconfigParams(nu=1e-2, nu_rule='exact').margin(line_graph(20)) == 1e-2


def test_a_margin_no_graph_reaches_is_an_infeasible_decision_that_keeps_the_configuration():
    reconfig = ReconfigParams(nu=0.5, nu_rule='exact')    # a 5-robot graph within one edge of a path: gap < 0.5
    for strategy in ('rc', 'tc', 'rc_relaxed'):
        bs, d = run(strategy, reconfig=reconfig)
        assert d.record['status'] == 'infeasible', (strategy, d.record['status'])
        assert d.configuration.epoch == 0 and d.record['adopted'] == 'previous'


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_the_literal_arm_may_disconnect_a_robot_and_says_so(fusion):
    bs, d = run('rc_literal', fusion)
    assert bs.reconfig.nu == 0.0 and d.record['connectivity_margin'] == 0.0
    rec, cfg = d.record, d.configuration
    assert rec['status'] == 'optimal' and cfg.epoch == 1            # adopted: a valid Configuration
    # a robot's weights at the solver's zero (about 1e-9): the support of A is not connected
    assert rec['disconnected'] is True and rec['consensus_gap'] < 1e3 * DISCONNECTED_GAP
    assert is_connected(cfg.adjacency) and not is_connected(support(cfg.weights))
    assert np.linalg.eigvalsh(cfg.weights).min() >= -1e-7
    _, d = run('rc', fusion)                                        # the margin keeps the default arm connected
    assert d.record['disconnected'] is False


@pytest.mark.parametrize('variant,budget,seed', [('rcgmc', 1, 0), ('rcamc', 1, 1), ('tcgmc', 1, 2), ('rcgmc', 2, 3),
                                                 ('tcamc', 2, 4)])
def test_the_relaxed_arm_against_a_brute_force_of_its_rounding(variant, budget, seed):
    n, degraded = 4, 1
    covs = random_covariances(np.random.default_rng(seed), n, 2, degraded)
    stack = stack_covariances(covs, n)
    adj = line_graph(n)
    params = ReconfigParams(edge_budget=budget)
    nu = params.margin(adj)
    rel = solve_relaxation(variant, stack, adj, degraded, nu, params.eps_diag, budget)
    assert rel.status == 'optimal'
    pi, A = rel.pi, rel.weights
    off = ~np.eye(n, dtype=bool)
    assert pi.min() >= -1e-7 and pi.max() <= 1 + 1e-7 and np.all(A[off] <= pi[off] + 1e-7)
    assert ((pi - adj)[off] ** 2).sum() <= 2 * budget + 1e-6           # eqn:cons:topology near, relaxed
    # the relaxation bounds the MISDP's optimum (enumeration of every admissible graph)
    best = enumerate_configurations(variant, covs, adj, degraded, params, additions_only=True)
    assert rel.value <= best.objective + 1e-6 * abs(best.objective)
    # rounding: the budget's subset of non-edges with the largest relaxed Pi, by brute force
    subsets = list(itertools.combinations(non_edges(adj), budget))
    top = max(subsets, key=lambda s: (round(sum(pi[e] for e in s), 6), [-v for e in s for v in e]))
    assert round_relaxation(pi, adj, budget) == sorted(list(e) for e in top)
    res = relaxed_configuration(variant, covs, adj, degraded, params)
    rounded = with_edges(adj, [tuple(e) for e in top])
    np.testing.assert_array_equal(res.adjacency, rounded)
    # the weights: the cvxpy oracle's optimum on the rounded graph
    _, value, _ = DenseGraphModel(variant, stack, degraded, nu, params.eps_diag).solve(rounded)
    assert res.objective == pytest.approx(value, rel=1e-6, abs=1e-9) and res.proven and res.proves == 'weights'
    assert res.objective >= best.objective - 1e-6 * abs(best.objective)
    assert res.details['relaxed_objective'] == pytest.approx(rel.value, rel=1e-6, abs=1e-9)
    gap = (res.objective - rel.value) / abs(res.objective)
    assert res.details['rounding_gap'] == pytest.approx(max(gap, 0.0), abs=1e-6)
    assert res.details['misdp_proven'] is (res.details['rounding_gap'] <= 1e-6)


def test_round_relaxation_breaks_ties_to_the_lowest_pair():
    adj = line_graph(4)                                             # non-edges (0, 2), (0, 3), (1, 3)
    pi = np.zeros((4, 4))
    for (i, j), v in (((0, 2), 0.3), ((0, 3), 0.5), ((1, 3), 0.5 + 1e-9)):
        pi[i, j] = pi[j, i] = v
    assert round_relaxation(pi, adj, 1) == [[0, 3]]                 # 1e-9 apart: tied, the lower pair
    assert round_relaxation(pi, adj, 2) == [[0, 3], [1, 3]]
    pi[1, 3] = pi[3, 1] = 0.6
    assert round_relaxation(pi, adj, 1) == [[1, 3]]


def test_every_station_decides_with_its_strategys_overrides():
    base = ReconfigParams(edge_budget=2, nu=2e-3, time_limit_s=30.0)
    pos = np.zeros((5, 3))
    for name, spec in STRATEGIES.items():
        bs = BaseStation(5, base, FormationParams(), name, 'gmf', 0, pos + np.arange(5)[:, None] * 20.0)
        assert bs.reconfig == dataclasses.replace(base, **spec.overrides), name
        assert spec.origin in ('paper', 'ours') and spec.description


def test_strategy_entries_are_checked():
    with pytest.raises(ValueError, match="overrides: 'nuu' is not a ReconfigParams field"):
        Strategy(strategies.solve_misdp, 'tc', 'x', overrides={'nuu': 1.0})
    with pytest.raises(ValueError, match='overrides: nu'):
        Strategy(strategies.solve_misdp, 'tc', 'x', overrides={'nu': 0.0})          # 0 needs nu_rule 'exact'
    with pytest.raises(ValueError, match='overrides: nu_rule'):
        Strategy(strategies.solve_misdp, 'tc', 'x', overrides={'nu_rule': 'loose'})
    with pytest.raises(ValueError, match='origin'):
        Strategy(strategies.solve_misdp, 'tc', 'x', origin='them')
    with pytest.raises(ValueError, match='variants'):
        Strategy(strategies.solve_misdp, 'rc', 'x', variants={'arithmetic': 'tcamc_paper'})
    with pytest.raises(ValueError, match='variants'):
        Strategy(strategies.solve_misdp, 'tc', 'x', variants={'harmonic': 'tcamc_paper'})
    spec = Strategy(strategies.solve_misdp, 'tc', 'x', overrides={'edge_budget': 0})
    with pytest.raises(TypeError):
        spec.overrides['edge_budget'] = 3                            # read-only
    for name, spec in STRATEGIES.items():
        for fusion, model in MODELS.items():
            v = variant_for(name, fusion)
            assert v == (name if spec.misdp is None else spec.variants.get(model, spec.misdp + v[2:]))


@pytest.mark.parametrize('variant', ['rcgmc', 'tcgmc', 'rcamc', 'tcamc'])
def test_an_exact_margin_the_graph_in_force_misses_is_solved_over_the_graphs_that_reach_it(variant):
    n, degraded, nu = 5, 2, 0.3                                      # the 5-path's gap is below 0.3
    covs = random_covariances(np.random.default_rng(5), n, 2, degraded)
    stack, adj = stack_covariances(covs, n), line_graph(n)
    model = DenseGraphModel(variant, stack, degraded, nu, 1e-3)
    assert model.solve(adj)[0] == 'infeasible'
    values = {}
    for e in non_edges(adj):                                         # brute force over one addition
        status, value, _ = model.solve(with_edges(adj, [e]))
        if status == 'optimal':
            values[e] = value
    assert values and len(values) < len(non_edges(adj))
    res = generate_configuration(variant, covs, adj, degraded, ReconfigParams(nu=nu, nu_rule='exact'))
    assert res.status == 'optimal' and res.proven and res.nu == nu
    assert res.objective == pytest.approx(min(values.values()), rel=1e-6, abs=1e-9)
    assert tuple(res.added[0]) in values and consensus_gap(res.weights) >= nu * (1 - 1e-6)
