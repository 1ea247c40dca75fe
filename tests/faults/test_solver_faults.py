"""Solver faults: the MISDP's solver stops at its time limit, calls every graph infeasible, or fails.

Each fault is injected where it happens, in the Clarabel call of
:class:`base_station.fixed_graph.FixedGraphSolver` (every solve of the search, the retries
included, gets the injected status), so the branch and bound, the strategy and the station
handle it as they would a real one. What must hold: the configuration in force stays (same
epoch, same waypoints), the decision is recorded with the fault's status, a run with the fault
equals a run of strategy ``none`` step by step (the configuration never changed), a loss still
gets its reconnected graph, and the next decision without the fault is solved again. A real
time limit (Clarabel's own, with a limit too short for more than the current graph) keeps the
best configuration found, not proven. Once in an in-process ROS team, which equals headless.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from base_station import fixed_graph
from base_station.graphs import is_connected
from base_station.params import FormationParams, ReconfigParams
from base_station.station import BaseStation
from mtt_bringup.engine import HeadlessTeam
from mtt_msgs_py.types import Estimate, GaussianMixture, SensorQuality

N = 5
#: Clarabel's status -> the status the decision records.
FAULTS = {'MaxTime': 'solver_error: time_limit', 'PrimalInfeasible': 'infeasible',
          'NumericalError': 'solver_error: status NumericalError'}


def inject(monkeypatch, status: str) -> None:
    """Every Clarabel solve of the base station ends with ``status`` and NaN iterates."""

    class FailingSolver:
        def __init__(self, P, q, A, b, cones, settings):
            self.nvar, self.m = len(q), len(b)

        def solve(self):
            nan = [float('nan')]
            return types.SimpleNamespace(status=status, x=nan * self.nvar, z=nan * self.m, s=nan * self.m,
                                         obj_val=float('nan'), obj_val_dual=float('nan'), iterations=0,
                                         solve_time=0.0)

    monkeypatch.setattr(fixed_graph.clarabel, 'DefaultSolver', FailingSolver)


def _positions() -> np.ndarray:
    return np.column_stack([np.arange(N) * 20.0 - 40.0, np.zeros(N), np.full(N, 30.0)])


def _estimates(rng: np.random.Generator, step: int, robots=range(N)) -> list:
    out = []
    for i in robots:
        M = rng.normal(size=(3, 4, 4))
        covs = M @ np.transpose(M, (0, 2, 1)) + (1.0 + i) * np.eye(4)
        out.append(Estimate(i, step, 0, 3.0, GaussianMixture(rng.uniform(0.5, 1.0, 3), rng.normal(size=(3, 4)) * 10,
                                                             covs)))
    return out


def _degrade(bs: BaseStation, step: int, robot: int, robots=range(N), lost=()):
    q = [SensorQuality(i, step, 2.0 * (10.0 ** step if i == robot else 1.0)) for i in robots]
    return bs.observe(step, q, _estimates(np.random.default_rng(step), step, robots), _positions(), lost=lost)


def _station(strategy: str, reconfig: ReconfigParams = ReconfigParams()) -> BaseStation:
    bs = BaseStation(N, reconfig, FormationParams(), strategy, 'gmf', 0, _positions())
    assert _degrade(bs, 0, -1) is None
    return bs


@pytest.mark.parametrize('strategy', ['tc', 'rc'])
@pytest.mark.parametrize('status', list(FAULTS))
def test_a_solver_fault_keeps_the_configuration_in_force_and_records_its_status(monkeypatch, strategy, status):
    bs = _station(strategy)
    before = bs.configuration
    with monkeypatch.context() as m:
        inject(m, status)
        d = _degrade(bs, 1, 3)
    rec = d.record
    assert rec['status'] == FAULTS[status] and rec['adopted'] == 'previous' and rec['robot'] == 3
    assert d.configuration is before and bs.configuration is before and rec['epoch'] == 0
    assert rec['added'] == [] and rec['removed'] == [] and rec['proven'] is False
    assert rec['objective'] is None and rec['nodes'] >= 1
    assert (rec['failed_solves'] > 0) == (status == 'NumericalError')
    np.testing.assert_array_equal(d.waypoints.positions, _positions())
    # the fault passed: the next degradation is solved and adopted
    d2 = _degrade(bs, 2, 1)
    assert d2.record['status'] == 'optimal' and d2.record['adopted'] == 'strategy' and d2.configuration.epoch == 1


@pytest.mark.parametrize('status', ['NumericalError', 'PrimalInfeasible'])
def test_a_solver_fault_at_a_loss_leaves_the_reconnected_graph(monkeypatch, status):
    bs = _station('rc')
    team = [0, 1, 3, 4]
    with monkeypatch.context() as m:
        inject(m, status)
        d = _degrade(bs, 1, -1, team, lost=[2])
    rec = d.record
    assert rec['status'] == FAULTS[status] and rec['adopted'] == 'reconnected' and rec['reconnected'] == [[1, 3]]
    cfg = d.configuration
    assert cfg.epoch == 1 and cfg.weights[2, 2] == 1.0 and is_connected(cfg.adjacency[np.ix_(team, team)])


def test_a_real_time_limit_keeps_the_best_found_not_proven():
    """Clarabel's own time limit (1 ns): the search has the current graph only (solved without a limit,
    so there is always an answer): its optimal weights are adopted, not proven."""
    bs = _station('rc', ReconfigParams(time_limit_s=1e-9))
    before = bs.configuration
    d = _degrade(bs, 1, 3)
    rec = d.record
    assert rec['status'] == 'time_limit' and rec['proven'] is False and rec['adopted'] == 'strategy'
    assert rec['added'] == [] and rec['nodes'] == 1
    np.testing.assert_array_equal(d.configuration.adjacency, before.adjacency)
    assert d.configuration.epoch == 1 and (rec['gap'] is None or rec['gap'] > 0)


# -- headless: a run with the fault is a run whose configuration never changed ----------------

STEPS, SEED, DEGRADE = 14, 3, (12, 1)


def _scenario(make_scenario):
    return make_scenario([DEGRADE], preset='paper')


@pytest.mark.parametrize('status', list(FAULTS))
def test_a_headless_run_with_a_solver_fault_equals_strategy_none(monkeypatch, make_scenario, status):
    sc = _scenario(make_scenario)
    reference = HeadlessTeam(sc, 4, SEED, strategy='none').run(STEPS).summary
    inject(monkeypatch, status)
    result = HeadlessTeam(sc, 4, SEED, strategy='rc').run(STEPS, keep_steps=True)
    s = result.summary
    assert [(r['step'], r['robot'], r['status'], r['adopted']) for r in s['reconfigurations']] == \
        [(DEGRADE[0], DEGRADE[1], FAULTS[status], 'previous')]
    assert s['reconfigurations'][0]['alpha'] > 0              # there was an MISDP to solve
    assert s['final_epoch'] == 0 and all(rec.configuration.epoch == 0 for rec in result.steps)
    for x, y in zip(s['per_step'], reference['per_step']):
        assert x['ospa'] == y['ospa'] and x['cardinality'] == y['cardinality']


def test_in_process_team_with_a_solver_fault_equals_headless(monkeypatch, domain_id, make_scenario, tmp_path):
    from mtt_bringup.orchestration import InProcessTeam, TeamRun
    sc = _scenario(make_scenario)
    inject(monkeypatch, 'NumericalError')
    run = TeamRun(scenario=sc, robots=4, steps=STEPS, seed=SEED, strategy='rc', layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id)
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=240)
    ref = HeadlessTeam(sc, 4, SEED, strategy='rc').run(STEPS).summary
    assert summary['lockstep_kept'] and summary['final_epoch'] == ref['final_epoch'] == 0
    assert [(r['step'], r['status'], r['adopted'], r['epoch']) for r in summary['reconfigurations']] == \
        [(r['step'], r['status'], r['adopted'], r['epoch']) for r in ref['reconfigurations']] == \
        [(DEGRADE[0], FAULTS['NumericalError'], 'previous', 0)]
    for x, y in zip(summary['per_step'], ref['per_step']):
        np.testing.assert_allclose(x['ospa'], y['ospa'], rtol=0, atol=1e-9)
