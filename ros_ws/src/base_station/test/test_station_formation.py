"""BaseStation's formation step: the target centroid from the T-GCs in the box, and no infeasible formation flown."""

from pathlib import Path

import numpy as np

from base_station.graphs import line_graph, metropolis_hastings
from base_station.params import FormationParams, ReconfigParams
from base_station.station import BaseStation
from mtt_msgs_py.types import Configuration, Estimate, GaussianMixture, SensorQuality

N = 5
BOX_LO, BOX_HI = np.array([-50.0, -50.0]), np.array([50.0, 100.0])  # FormationParams' ground box


def _positions():
    return np.column_stack([np.arange(N) * 20.0 - 40.0, np.zeros(N), np.full(N, 30.0)])


def _estimate(robot, means_xy):
    m = len(means_xy)
    means = np.column_stack([np.asarray(means_xy, float).reshape(m, 2), np.zeros((m, 2))])
    covs = np.stack([np.eye(4) * (1.0 + robot + 0.1 * c) for c in range(m)]).reshape(m, 4, 4)
    return Estimate(robot, 0, 0, float(m), GaussianMixture(np.linspace(1.0, 0.5, m), means, covs))


def _decide(degraded_means, formation=FormationParams(), strategy='tc', lost=()):
    """A decision for robot 2's degradation; robot 2's T-GC means are ``degraded_means``."""
    bs = BaseStation(N, ReconfigParams(edge_budget=1), formation, strategy, 'gmf', 0, _positions())
    est = [_estimate(i, degraded_means if i == 2 else [[10.0 * i - 20.0, 5.0], [0.0, -10.0]]) for i in range(N)]
    team = [i for i in range(N) if i not in lost]
    assert bs.observe(0, [SensorQuality(i, 0, 2.0) for i in team], est, _positions(), lost=lost[:0]) is None
    d = bs.observe(1, [SensorQuality(i, 1, 6.0 if i == 2 else 2.0) for i in team], est, _positions(), lost=lost)
    return bs, d


def _assert_flyable(d, p, team):
    """The waypoints realise the decision's graph: every constraint of the formation holds, from the distances."""
    X = d.waypoints.positions[team]
    adj = d.configuration.adjacency[np.ix_(team, team)]
    dist = np.linalg.norm(X[:, None] - X[None], axis=-1)
    off = ~np.eye(len(team), dtype=bool)
    tol = 1e-6
    assert dist[off].min() >= p.d_safe - tol and dist[adj].max() <= p.d_comm + tol
    assert np.all(X >= np.array(p.box_min) - tol) and np.all(X <= np.array(p.box_max) + tol)
    assert np.linalg.norm(X[:, :2].mean(axis=0) - d.record['target_centroid']) <= p.team_target_distance + tol


def test_the_target_centroid_leaves_out_the_tgc_means_outside_the_box():
    inside = [[-40.0, -45.0], [20.0, 90.0], [50.0, -50.0]]        # the last one on the box's corner
    outside = [[-97.9, -70.7], [60.0, 0.0], [0.0, 100.5]]
    _, d = _decide(inside + outside)
    rec = d.record
    assert rec['target_source'] == 'tgcs' and rec['tgcs_outside_box'] == 3
    np.testing.assert_allclose(rec['target_centroid'], np.mean(inside, axis=0), rtol=0, atol=1e-12)
    assert rec['adopted'] == 'strategy' and rec['status'] == 'optimal' and rec['formation_feasible'] is True
    assert d.configuration.epoch == 1
    _assert_flyable(d, FormationParams(), list(range(N)))


def test_with_every_tgc_mean_outside_the_box_the_target_is_the_team_centroid():
    _, d = _decide([[-97.9, -70.7], [-120.0, -60.0]])             # targets that left the box
    rec = d.record
    assert rec['target_source'] == 'team' and rec['tgcs_outside_box'] == 2
    np.testing.assert_allclose(rec['target_centroid'], _positions()[:, :2].mean(axis=0), rtol=0, atol=1e-12)
    assert rec['formation_feasible'] is True and rec['adopted'] == 'strategy'
    _assert_flyable(d, FormationParams(), list(range(N)))


def test_the_team_centroid_is_clipped_to_the_box():
    bs = BaseStation(N, ReconfigParams(), FormationParams(), 'greedy', 'gmf', 0, _positions())
    far = _positions() + np.array([-200.0, 0.0, 0.0])             # a team west of the box
    centroid, source, outside = bs._target_centroid(None, far)
    assert source == 'team' and outside == 0
    np.testing.assert_array_equal(centroid, [-50.0, 0.0])


def test_a_configuration_without_a_feasible_formation_is_not_flown():
    # a box whose diagonal is shorter than d_s: no two robots fit (formation.infeasibility_reasons)
    tight = FormationParams(box_min=(0.0, 0.0, 30.0), box_max=(5.0, 5.0, 30.0))
    bs, d = _decide([[1.0, 1.0]], formation=tight)
    rec = d.record
    assert rec['status'] == 'formation_infeasible' and rec['solver_status'] == 'optimal'
    assert rec['adopted'] == 'previous' and rec['proven'] is True
    assert d.configuration.epoch == 0 and bs.configuration is d.configuration
    np.testing.assert_array_equal(d.configuration.adjacency, line_graph(N))
    np.testing.assert_allclose(d.configuration.weights, metropolis_hastings(line_graph(N)))
    np.testing.assert_array_equal(d.waypoints.positions, _positions())   # the robots hold their waypoints
    assert rec['added'] == [] and rec['formation_violation'] is None
    rej = rec['rejected']
    assert len(rej['added']) == 1 and rej['formation_feasible'] is False and rej['formation_violation'] > 0
    assert 'box diagonal' in rej['formation_message']


def test_after_a_loss_the_reconnected_graph_is_flown_when_the_strategys_formation_is_infeasible():
    tight = FormationParams(box_min=(0.0, 0.0, 30.0), box_max=(5.0, 5.0, 30.0))
    _, d = _decide([[1.0, 1.0]], formation=tight, lost=[4])
    rec = d.record
    assert rec['status'] == 'formation_infeasible' and rec['adopted'] == 'reconnected'
    assert d.configuration.epoch == 1 and not d.configuration.adjacency[4].any()
    assert rec['formation_feasible'] is False          # the reconnected graph's own formation: flagged
    np.testing.assert_array_equal(d.waypoints.positions[4], _positions()[4])


def test_a_formation_fault_keeps_the_configuration_in_force(monkeypatch):
    from base_station import formation

    def boom(*a, **k):
        raise RuntimeError('kernel fault')
    monkeypatch.setattr(formation, 'synthesize_formation', boom)
    bs, d = _decide([[1.0, 1.0]])
    rec = d.record
    assert rec['status'] == 'formation_infeasible' and rec['adopted'] == 'previous' and d.configuration.epoch == 0
    assert rec['rejected']['formation_message'].startswith('formation_error: RuntimeError: kernel fault')


RECORDED = Path(__file__).parent / 'data' / 'decision_step700_tgcs_outside_box.npz'


def _replay(data):
    """The recorded decision's inputs through a station resumed on the configuration then in force."""
    n = data['positions'].shape[0]
    bs = BaseStation(n, ReconfigParams(), FormationParams(), 'tc', 'gmf', 3, data['positions'])
    bs.resume(Configuration(int(data['epoch']), int(data['start_step']), data['adjacency'], data['weights']))
    k = int(data['step'])
    est = [Estimate(i, k, int(data['epoch']), float(data[f'cardinality_{i}']),
                    GaussianMixture(data[f'tgc_weights_{i}'], data[f'tgc_means_{i}'], data[f'tgc_covs_{i}']))
           for i in range(n)]
    # the first report of a robot only sets its reference: the step before, as the run reported it
    assert bs.observe(k - 1, [SensorQuality(i, k - 1, t) for i, t in enumerate(data['trace_before'])],
                      est, data['positions']) is None
    return bs.observe(k, [SensorQuality(i, k, t) for i, t in enumerate(data['trace'])], est, data['positions'])


def test_the_recorded_decision_with_tgcs_that_left_the_box_flies_a_feasible_formation():
    """``simulate.py --robots 5 --steps 720 --seed 3 --strategy tc --fusion gmf --fault-every 100``,
    step 700: robot 0 degraded, and most of its T-GC means are targets that left the box (one
    600 m away). The decision's inputs were recorded from that run."""
    data = np.load(RECORDED)
    d = _replay(data)
    rec = d.record
    assert rec['robot'] == 0 and rec['status'] == 'optimal' and rec['added'] == []   # the complete graph, reweighted
    xy = data['tgc_means_0'][:, :2]
    inside = np.all((xy >= BOX_LO) & (xy <= BOX_HI), axis=1)
    assert 0 < inside.sum() < len(xy)
    # the mean of all of them (what the run aimed at) is farther than E from the box: out of reach
    c = xy.mean(axis=0)
    assert np.linalg.norm(np.maximum(0.0, np.maximum(BOX_LO - c, c - BOX_HI))) > FormationParams().team_target_distance
    assert rec['target_source'] == 'tgcs' and rec['tgcs_outside_box'] == int((~inside).sum())
    np.testing.assert_allclose(rec['target_centroid'], xy[inside].mean(axis=0), rtol=0, atol=1e-12)
    assert rec['adopted'] == 'strategy' and rec['formation_feasible'] is True and d.configuration.epoch == 7
    _assert_flyable(d, FormationParams(), list(range(5)))
