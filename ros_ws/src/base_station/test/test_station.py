"""BaseStation: degradation detection, decisions, records, determinism and failure handling."""

import json
import re

import numpy as np
import pytest

from base_station import strategies
from base_station.branch_and_bound import ConfigResult
from base_station.graphs import connectivity_margin, consensus_gap, is_connected, line_graph, metropolis_hastings
from base_station.params import FormationParams, ReconfigParams
from base_station.station import NEAR_MARGIN, BaseStation
from base_station.strategies import variant_for
from mtt_msgs_py.types import Estimate, GaussianMixture, SensorQuality
from tracker_node.fusion_rules import RULES

N = 5


def estimates(rng, counts):
    out = []
    for i, m in enumerate(counts):
        if m == 0:
            out.append(Estimate(i, 0, 0, 0.0, GaussianMixture.empty()))
            continue
        covs = np.stack([np.eye(4) * (1.0 + i) + 0.1 * np.ones((4, 4)) for _ in range(m)]).reshape(m, 4, 4)
        out.append(Estimate(i, 0, 0, float(m), GaussianMixture(rng.uniform(0.5, 1, m), rng.normal(size=(m, 4)) * 10,
                                                               covs)))
    return out


def positions():
    return np.column_stack([np.arange(N) * 20.0 - 40.0, np.zeros(N), np.full(N, 30.0)])


def run(strategy, fusion='gmf', seed=0, counts=(2, 3, 2, 2, 4), degrade=(2,), reconfig=ReconfigParams()):
    rng = np.random.default_rng(42)
    bs = BaseStation(N, reconfig, FormationParams(), strategy, fusion, seed, positions())
    est = estimates(rng, counts)
    assert bs.observe(0, [SensorQuality(i, 0, 2.0) for i in range(N)], est, positions()) is None
    assert bs.observe(1, [SensorQuality(i, 1, 2.0) for i in range(N)], est, positions()) is None
    q = [SensorQuality(i, 2, 2.0 * (3.0 if i in degrade else 1.0) + (0.1 * i if i in degrade else 0)) for i in range(N)]
    return bs, bs.observe(2, q, est, positions())


@pytest.mark.parametrize('strategy,fusion', [('rc', 'gmf'), ('tc', 'gmf'), ('rc', 'amf'), ('tc', 'amf'),
                                             ('greedy', 'gmf'), ('random', 'amf'), ('fastmix', 'gmf')])
def test_decision_is_valid_and_record_complete(strategy, fusion):
    bs, d = run(strategy, fusion)
    cfg = d.configuration
    assert cfg.epoch == 1 and cfg.start_step == 3 and d.waypoints.epoch == 1
    assert bs.configuration is cfg
    assert is_connected(cfg.adjacency) and len(d.record['added']) == 1 and d.record['removed'] == []
    rec = json.loads(json.dumps(d.record, allow_nan=False))
    for key in ('step', 'robot', 'variant', 'added', 'removed', 'weights', 'objective', 'gap', 'nodes', 'solve_s',
                'formation_violation', 'covariances', 'previous_adjacency', 'status'):
        assert key in rec, key
    assert rec['robot'] == 2 and rec['step'] == 2 and rec['variant'] == variant_for(strategy, fusion)
    assert rec['status'] == 'optimal'
    assert rec['proven'] is (True if strategy in ('rc', 'tc', 'fastmix') else None)
    assert rec['failed_solves'] == 0
    assert np.array(rec['covariances']).shape == (N, 4, 4, 4)  # alpha = largest T-GC count = 4, others padded
    assert rec['padded'] == [2, 1, 2, 2, 0]
    np.testing.assert_allclose(np.array(rec['weights']), cfg.weights)
    assert rec['previous_adjacency'] == line_graph(N).astype(int).tolist()
    assert d.waypoints.positions.shape == (N, 3)
    # the gap from the spectrum: 1 is W's largest eigenvalue, simple on a connected graph
    gap = 1.0 - np.linalg.eigvalsh(cfg.weights)[-2]
    assert rec['consensus_gap'] == pytest.approx(gap, abs=1e-12)
    assert rec['connectivity_margin'] == connectivity_margin(N, ReconfigParams().nu)
    if strategy in ('rc', 'tc'):                                   # eqn:cons:connectivity holds
        assert gap >= rec['connectivity_margin'] * (1 - 1e-6)
    assert rec['near_isolating'] is bool(gap <= NEAR_MARGIN * rec['connectivity_margin'])


def test_consensus_gap_closed_forms():
    n = 6
    J = np.full((n, n), 1.0 / n)
    for t in (0.0, 1e-3, 0.4, 1.0):                                # (1 - t) I + t J/n has 1 - t on 1^perp
        assert consensus_gap((1 - t) * np.eye(n) + t * J) == pytest.approx(t, abs=1e-12)
    # the path's Metropolis weights 1/3 (end nodes 2/3): eigenvalues (1 + 2 cos(pi k / n)) / 3
    W = metropolis_hastings(line_graph(n))
    assert consensus_gap(W) == pytest.approx((2 - 2 * np.cos(np.pi / n)) / 3, abs=1e-12)
    assert consensus_gap(np.eye(1)) == 1.0


def test_a_configuration_at_the_connectivity_margin_is_adopted_and_flagged(monkeypatch):
    adj = line_graph(N)
    adj[0, 2] = adj[2, 0] = True
    mh = metropolis_hastings(adj)
    margin = connectivity_margin(N, ReconfigParams().nu)
    for scale, flagged in ((1.0, True), (3.0, False)):
        t = scale * margin / consensus_gap(mh)                    # (1 - t) I + t W scales the gap by t
        weights = (1 - t) * np.eye(N) + t * mh
        res = ConfigResult(adj, weights, 1.0, 1.0, 0.0, 1, 0.1, 'optimal', [[0, 2]])
        monkeypatch.setattr(strategies, 'generate_configuration', lambda *a, **k: res)
        bs, d = run('tc')
        assert d.configuration.epoch == 1 and d.record['near_isolating'] is flagged
        assert d.record['consensus_gap'] == pytest.approx(scale * margin, rel=1e-9)


def test_deterministic_for_a_seed():
    recs = []
    for _ in range(2):
        _, d = run('random', seed=7)
        recs.append((d.record['added'], d.waypoints.positions.copy()))
    assert recs[0][0] == recs[1][0]
    np.testing.assert_array_equal(recs[0][1], recs[1][1])


def test_several_degraded_handles_the_worst():
    _, d = run('greedy', degrade=(1, 3))
    assert d.record['robot'] == 3 and d.record['also_degraded'] == [1]  # ratio 3.15 > 3.05


def test_none_and_alpha_zero_keep_the_previous_configuration():
    bs, d = run('none')
    assert d.configuration.epoch == 0 and d.record['status'] == 'unchanged'
    np.testing.assert_allclose(d.configuration.weights, metropolis_hastings(line_graph(N)))
    bs, d = run('rc', counts=(0, 0, 0, 0, 0))
    assert d.record['status'] == 'no_tgcs' and d.record['alpha'] == 0
    assert d.configuration is bs.configuration and d.configuration.epoch == 0
    bs, d = run('rc', counts=(2, 0, 2, 2, 2), reconfig=ReconfigParams(short_tgcs='drop'))   # the paper's rule
    assert d.record['status'] == 'no_tgcs' and d.record['alpha'] == 0 and d.configuration.epoch == 0


@pytest.mark.parametrize('strategy', ['rc', 'tc'])
def test_a_robot_without_tgcs_stands_for_the_others_targets_with_the_prior(strategy):
    prior = ReconfigParams(prior_std=(7.0, 6.0, 0.5, 0.4))
    counts = (2, 0, 3, 2, 1)
    bs, d = run(strategy, counts=counts, reconfig=prior)
    assert d.record['status'] == 'optimal' and d.record['alpha'] == 3
    assert d.record['padded'] == [1, 3, 0, 1, 2]
    covs = np.array(d.record['covariances'])
    assert covs.shape == (N, 3, 4, 4)
    expected = np.diag(np.array([7.0, 6.0, 0.5, 0.4]) ** 2)
    for i, c in enumerate(counts):
        for k in range(c, 3):
            np.testing.assert_array_equal(covs[i, k], expected)       # the padding is the prior
        assert not any(np.array_equal(covs[i, k], expected) for k in range(c))
    assert d.configuration.epoch == 1


def test_short_tgcs_and_prior_std_are_checked():
    with pytest.raises(ValueError, match='short_tgcs'):
        ReconfigParams(short_tgcs='pad')
    with pytest.raises(ValueError, match='prior_std'):
        ReconfigParams(prior_std=(1.0, 0.0, 1.0, 1.0))
    np.testing.assert_array_equal(ReconfigParams(prior_std=(1.0, 2.0, 3.0, 4.0)).prior_covariance,
                                  np.diag([1.0, 4.0, 9.0, 16.0]))


def test_solver_failure_keeps_the_previous_configuration(monkeypatch):
    fail = ConfigResult(None, None, np.inf, -np.inf, np.inf, 3, 0.1, 'solver_error: boom')
    monkeypatch.setattr(strategies, 'generate_configuration', lambda *a, **k: fail)
    bs, d = run('tc')
    assert d.configuration.epoch == 0 and d.record['status'] == 'solver_error: boom'
    assert bs.configuration.epoch == 0
    json.dumps(d.record, allow_nan=False)


def test_an_unproven_decision_is_adopted_and_recorded_as_not_proven(monkeypatch):
    # the search ended with a gap (here 10 %): its best configuration is used, and the record says so
    adj = line_graph(N)
    adj[0, 2] = adj[2, 0] = True
    best = ConfigResult(adj, metropolis_hastings(adj), 1.0, 0.9, 0.1, 7, 0.1,
                        'numerical: solver_error: status InsufficientProgress', [[0, 2]], failed=1)
    monkeypatch.setattr(strategies, 'generate_configuration', lambda *a, **k: best)
    bs, d = run('rc')
    assert d.configuration.epoch == 1 and bs.configuration.epoch == 1
    assert d.record['proven'] is False and d.record['gap'] == pytest.approx(0.1)
    assert d.record['failed_solves'] == 1
    json.dumps(d.record, allow_nan=False)


def test_bad_arguments():
    with pytest.raises(ValueError, match=re.escape(f"strategy: expected one of {list(strategies.STRATEGIES)}, got 'best'")):
        BaseStation(N, ReconfigParams(), FormationParams(), 'best', 'gmf', 0, positions())
    with pytest.raises(ValueError, match=re.escape(f"fusion: expected one of {list(RULES)}, got 'xmf'")):
        BaseStation(N, ReconfigParams(), FormationParams(), 'rc', 'xmf', 0, positions())
    with pytest.raises(ValueError, match='initial_positions'):
        BaseStation(N, ReconfigParams(), FormationParams(), 'rc', 'gmf', 0, np.zeros((N, 2)))


def test_max_alpha_keeps_each_robots_heaviest_tgcs():
    # T-GCs in no particular weight order, every covariance distinct: the record's inputs must be
    # the covariances of the max_alpha largest weights of each robot, heaviest first
    rng = np.random.default_rng(7)
    counts = (4, 5, 4, 4, 6)
    est = []
    for i, m in enumerate(counts):
        w = rng.permutation(np.linspace(0.3, 0.95, m))
        covs = np.stack([np.eye(4) * (1.0 + i + 0.1 * k) for k in range(m)])
        est.append(Estimate(i, 0, 0, float(w.sum()), GaussianMixture(w, rng.normal(size=(m, 4)) * 10, covs)))
    bs = BaseStation(N, ReconfigParams(max_alpha=3), FormationParams(), 'tc', 'gmf', 0, positions())
    for k in (0, 1):
        assert bs.observe(k, [SensorQuality(i, k, 2.0) for i in range(N)], est, positions()) is None
    d = bs.observe(2, [SensorQuality(i, 2, 6.0 if i == 2 else 2.0) for i in range(N)], est, positions())
    got = np.array(d.record['covariances'])
    assert got.shape == (N, 3, 4, 4) and d.record['alpha'] == 3
    for i, e in enumerate(est):
        heaviest = np.argsort(-e.tgcs.weights, kind='stable')[:3]
        np.testing.assert_array_equal(got[i], e.tgcs.covs[heaviest])


def test_decisions_of_every_strategy_run_without_importing_cvxpy():
    """cvxpy is the tests' oracle and the relaxed arms' modeller only: the station's import and the
    decisions of every other strategy (both MISDP families with both rules, their arms, and the
    baselines) use numpy, scipy and Clarabel."""
    import subprocess
    import sys

    code = '''
import sys
import numpy as np
from base_station.params import FormationParams, ReconfigParams
from base_station.station import BaseStation
from base_station.strategies import STRATEGIES
from mtt_msgs_py.types import Estimate, GaussianMixture, SensorQuality
assert 'cvxpy' not in sys.modules, 'imported by the station'
n, rng = 4, np.random.default_rng(3)
pos = np.column_stack([np.arange(n) * 20.0, np.zeros(n), np.full(n, 30.0)])
est = [Estimate(i, 0, 0, 2.0, GaussianMixture(np.array([0.9, 0.8]), rng.normal(size=(2, 4)) * 10,
                                              np.stack([np.eye(4) * (1.0 + i + k) for k in range(2)])))
       for i in range(n)]
for strategy in [s for s in STRATEGIES if STRATEGIES[s].decide.__name__ != 'relaxed_misdp']:
    for fusion in ('gmf', 'amf'):
        bs = BaseStation(n, ReconfigParams(), FormationParams(), strategy, fusion, 0, pos)
        bs.observe(0, [SensorQuality(i, 0, 2.0) for i in range(n)], est, pos)
        d = bs.observe(1, [SensorQuality(i, 1, 6.0 if i == 1 else 2.0) for i in range(n)], est, pos)
        assert d.record['status'] in ('optimal', 'unchanged'), (strategy, fusion, d.record['status'])
        assert (d.configuration.epoch == 1) == (strategy != 'none'), (strategy, fusion)
assert 'cvxpy' not in sys.modules, 'imported by a decision'
print('decided without cvxpy')
'''
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert 'decided without cvxpy' in res.stdout
