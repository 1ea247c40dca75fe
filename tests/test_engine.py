"""The headless team engine and scripts/simulate.py (no ROS)."""

from __future__ import annotations

import json
import os
import re

import pytest

from mtt_bringup.scenario import load_scenario
from mtt_bringup.engine import HeadlessTeam

SUMMARY_KEYS = {'robots', 'steps', 'seed', 'fusion', 'strategy', 'mean_ospa', 'nmse', 'wall_s', 'per_step',
                'reconfigurations'}


def _run(scenario, n=5, steps=40, seed=3, fusion='gmf', strategy='none'):
    return HeadlessTeam(scenario, n, seed, fusion=fusion, strategy=strategy).run(steps).summary


def test_same_seed_same_numbers_and_other_seed_differs(make_scenario):
    sc = make_scenario([(10, 2)])
    a, b = _run(sc, steps=25, strategy='greedy'), _run(sc, steps=25, strategy='greedy')
    assert a['per_step'] == b['per_step']
    assert [r['weights'] for r in a['reconfigurations']] == [r['weights'] for r in b['reconfigurations']]
    c = _run(sc, steps=25, seed=4, strategy='greedy')
    assert c['per_step'] != a['per_step']


@pytest.mark.parametrize('fusion', ['gmf', 'amf', 'aa_merge', 'gmf_flood', 'scan_flood'])
def test_both_fusion_rules_run_and_report_per_robot_metrics(make_scenario, fusion):
    s = _run(make_scenario([]), n=4, steps=20, fusion=fusion)
    assert SUMMARY_KEYS <= set(s)
    assert s['fusion'] == fusion and len(s['per_step']) == 20
    for e in s['per_step']:
        assert len(e['ospa']) == 4 and len(e['cardinality']) == 4
        assert all(0.0 <= v <= 5.0 for v in e['ospa'])
        assert e['truth_count'] <= e['truth_total']


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_paper_settings_five_robots_track_well_after_burn_in(fusion):
    """5 robots, the paper's settings, no degradation: mean OSPA after burn-in below 2.5.

    Bound: OSPA (c = 5, p = 1) over the team's FOV is c times the fraction of unmatched
    targets/estimates plus the mean localisation error of the matched ones, so 2.5 is half the
    cut-off: a team that missed or invented half of the targets in view would sit at it even
    with perfect localisation, and a team that reports nothing scores 4-5. The mean over three
    seeds keeps one unlucky seed from deciding the test (docs/DECISIONS.md has the scores).
    """
    import dataclasses
    sc = load_scenario(None, preset='paper')
    sc = dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='none'))
    scores = [HeadlessTeam(sc, 5, seed, fusion=fusion, strategy='none').run(60, burn_in=15)
              .summary['mean_ospa_after_burn_in'] for seed in (1, 2, 3)]
    assert sum(scores) / 3 < 2.5, scores


def test_degradation_triggers_reconfiguration_from_next_step(make_scenario):
    team = HeadlessTeam(make_scenario([(6, 0)]), 3, 1, fusion='gmf', strategy='greedy')
    configs = [team.step().configuration for _ in range(10)]
    assert len(team.reconfigurations) == 1
    rec = team.reconfigurations[0]
    assert rec['step'] == 6 and rec['robot'] == 0 and rec['added'] == [[0, 2]]
    assert [c.epoch for c in configs] == [0] * 7 + [1] * 3
    assert configs[-1].neighbours(0) == [1, 2]


def test_simulate_cli_writes_summary(script, tmp_path):
    out = tmp_path / 's.json'
    res = script('simulate.py', '--robots', '3', '--steps', '12', '--seed', '5', '--fusion', 'amf',
                 '--strategy', 'random', '--fault-every', '5', '--summary', str(out))
    assert res.returncode == 0, res.stderr
    s = json.loads(out.read_text())
    assert SUMMARY_KEYS <= set(s)
    assert (s['robots'], s['steps'], s['seed'], s['fusion'], s['strategy']) == (3, 12, 5, 'amf', 'random')
    assert [r['step'] for r in s['reconfigurations']] == [5, 10]
    assert 'mean OSPA' in res.stdout


@pytest.mark.parametrize('args, needle', [
    (['--robots', '0'], '--robots'),
    (['--robots', 'x'], '--robots'),
    (['--steps', '-3'], '--steps'),
    (['--fusion', 'mean'], '--fusion'),
    (['--strategy', 'best'], '--strategy'),
    (['--robots', '31'], 'at most 30'),
    (['--config', '/no/such/file.yaml'], '--config'),
    (['--bogus'], 'unrecognized'),
    (['--threads', '0'], '--threads'),
    (['--threads', 'two'], '--threads'),
])
def test_simulate_cli_rejects_bad_flags_with_usage(script, args, needle):
    res = script('simulate.py', *args)
    assert res.returncode == 2
    assert 'usage:' in res.stderr and needle in res.stderr
    assert 'Traceback' not in res.stderr


def test_simulate_cli_rejects_bad_config_value(script, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('sensor:\n  p_detect: 1.5\n')
    res = script('simulate.py', '--config', str(bad))
    assert res.returncode == 2 and 'sensor.p_detect' in res.stderr and '1.5' in res.stderr
    assert 'Traceback' not in res.stderr


def test_greedy_without_candidate_keeps_the_configuration(make_scenario):
    """The middle robot of a 3-robot line has no non-neighbour: nothing changes, no new epoch."""
    team = HeadlessTeam(make_scenario([(4, 1)]), 3, 2, fusion='gmf', strategy='greedy')
    configs = [team.step().configuration for _ in range(7)]
    (rec,) = team.reconfigurations
    assert rec['robot'] == 1 and rec['added'] == [] and rec['epoch'] == rec['previous_epoch'] == 0
    assert rec.get('unchanged') is True
    assert {c.epoch for c in configs} == {0}


def test_simulate_gives_the_same_numbers_whatever_the_callers_blas_threading(script, tmp_path):
    # OpenBLAS with 2 threads rounds the formation synthesis differently, so every command pins one
    # BLAS thread (docs/DECISIONS.md): the caller's threading must not change a number
    args = ['--robots', '5', '--steps', '24', '--fault-every', '20', '--strategy', 'tc', '--quiet']
    runs = []
    for name, value in (('unset', None), ('one', '1')):
        env = {k: v for k, v in os.environ.items() if k not in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS')}
        if value is not None:
            env['OPENBLAS_NUM_THREADS'] = value
        out = tmp_path / f'{name}.json'
        res = script('simulate.py', *args, '--summary', str(out), env=env)
        assert res.returncode == 0, res.stderr
        runs.append(json.loads(out.read_text()))
    assert runs[0]['reconfigurations'], 'the scenario must reconfigure'
    for a, b in zip(runs[0]['per_step'], runs[1]['per_step']):
        assert a['ospa'] == b['ospa'] and a['cardinality'] == b['cardinality'], a['step']


def test_a_rule_added_to_the_fusion_table_runs_in_the_engine_the_cli_and_the_base_station(monkeypatch,
                                                                                          make_scenario):
    import argparse

    from base_station.strategies import variant_for
    from mtt_bringup.cli import add_run_arguments
    from tracker_node import fusion_rules
    from tracker_node.amf import AMFRule

    calls = []

    class KeepOwn(AMFRule):
        """No fusion: a robot keeps its own T-GCs (and counts the neighbours it was offered)."""

        def fuse(self, own, own_weight, neighbours, gate, kernel='numpy'):
            calls.append(len(neighbours))
            return own

    monkeypatch.setitem(fusion_rules.RULES, 'own', fusion_rules.FusionRuleSpec(KeepOwn(), 'arithmetic', 'no fusion'))
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    assert parser.parse_args(['--fusion', 'own']).fusion == 'own'
    assert variant_for('tc', 'own') == 'tcamc' and variant_for('rc', 'gmf') == 'rcgmc'
    # seed 3: targets from step 8 on, so there are T-GCs to fuse and to reconfigure with
    summary = HeadlessTeam(make_scenario([(16, 1)], preset='paper'), 3, 3, fusion='own', strategy='tc').run(18).summary
    rounds = summary['consensus_rounds']
    # robot 1 has two neighbours on the line, robots 0 and 2 one; a round with nothing to fuse
    # skips the rule
    assert 0 < len(calls) <= 18 * rounds * 3 and set(calls) <= {1, 2}
    assert [r['variant'] for r in summary['reconfigurations']] == ['tcamc']
    with pytest.raises(ValueError, match=re.escape(f"fusion: expected one of {list(fusion_rules.RULES)}, got 'nope'")):
        HeadlessTeam(make_scenario([]), 3, 0, fusion='nope')


def test_a_strategy_added_to_the_table_runs_in_the_engine_and_the_cli(monkeypatch, make_scenario, capsys):
    """A strategy linking the degraded robot to its *farthest* robot on the line (the largest index
    gap): in a 5-robot line robot 0 gets the edge (0, 4), whatever the sensors, through the table."""
    import argparse

    from base_station import strategies
    from base_station.baselines import none_configuration
    from base_station.graphs import with_edges
    from mtt_bringup.cli import add_run_arguments

    seen = []

    def link_farthest(problem):
        seen.append((problem.variant, problem.degraded))
        n = problem.adjacency.shape[0]
        far = max(range(n), key=lambda j: (abs(j - problem.degraded), -j))
        # Metropolis-Hastings weights on the new graph
        return none_configuration(with_edges(problem.adjacency, [(min(problem.degraded, far), max(problem.degraded, far))]))

    monkeypatch.setitem(strategies.STRATEGIES, 'far', strategies.Strategy(link_farthest, None, 'link the farthest robot'))
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    assert parser.parse_args(['--strategy', 'far']).strategy == 'far'
    with pytest.raises(SystemExit):
        parser.parse_args(['--strategy', 'farther'])
    assert "invalid choice: 'farther'" in capsys.readouterr().err
    team = HeadlessTeam(make_scenario([(6, 0)]), 5, 1, fusion='gmf', strategy='far')
    configs = [team.step().configuration for _ in range(9)]
    assert seen == [('far', 0)]
    (rec,) = team.reconfigurations
    assert rec['variant'] == 'far' and rec['added'] == [[0, 4]] and rec['proven'] is None
    assert [c.epoch for c in configs] == [0] * 7 + [1] * 2 and configs[-1].neighbours(0) == [1, 4]
    with pytest.raises(ValueError, match=re.escape(f"strategy: expected one of {list(strategies.STRATEGIES)}, got 'best'")):
        HeadlessTeam(make_scenario([]), 3, 0, strategy='best')


def test_a_run_on_three_threads_equals_the_run_on_one_to_the_bit(make_scenario):
    # the trackers of a phase read only their own state and the round's packets: no order matters
    import numpy as np
    sc = make_scenario([(6, 2)], preset='paper')
    runs = []
    for threads in (1, 3):
        team = HeadlessTeam(sc, 7, 4, fusion='gmf', strategy='tc', threads=threads)
        runs.append(team.run(14, keep_steps=True))
    (one, three) = runs
    assert one.summary['reconfigurations'] and one.summary['reconfigurations'][0]['added']
    drop = {'wall_s', 'reconfigurations'}
    assert {k: v for k, v in one.summary.items() if k not in drop} == {k: v for k, v in three.summary.items() if k not in drop}
    for r, q in zip(one.summary['reconfigurations'], three.summary['reconfigurations'], strict=True):
        assert (r['added'], r['removed'], r['weights']) == (q['added'], q['removed'], q['weights'])
    for a, b in zip(one.steps, three.steps):
        for ea, eb in zip(a.estimates, b.estimates):
            assert ea.cardinality == eb.cardinality
            np.testing.assert_array_equal(ea.tgcs.means, eb.tgcs.means)
            np.testing.assert_array_equal(ea.tgcs.weights, eb.tgcs.weights)


def test_a_bad_thread_count_is_refused_naming_it(make_scenario):
    for bad in (0, -1, 65, 2.0, True):
        with pytest.raises(ValueError, match='threads: expected an integer in 1..64'):
            HeadlessTeam(make_scenario([]), 3, 0, threads=bad)


@pytest.mark.parametrize('fusion, drop', [('gmf', 0.1), ('amf', 0.0)])
def test_the_whole_team_rounds_equal_the_trackers_fuse_calls_to_the_bit(make_scenario, monkeypatch, fusion, drop):
    # the same run through TeamRounds (one kernel call per round) and through every tracker's
    # fuse: dropped packets, a lost robot whose neighbours renormalise, a reconfiguration
    import dataclasses

    import numpy as np

    from tracker_node import kernels
    sc = make_scenario([(6, 2)], preset='paper')
    sc = dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, drop_rate=drop),
                             failures=dataclasses.replace(sc.failures, mode='list', events=((9, 4),)))
    calls = {'n': 0}
    real = kernels.team_round

    def counting(*args):
        calls['n'] += 1
        return real(*args)

    monkeypatch.setattr(kernels, 'team_round', counting)
    runs = []
    for batched in (True, False):
        before = calls['n']
        team = HeadlessTeam(sc, 7, 4, fusion=fusion, strategy='tc', team_rounds=batched)
        runs.append((team.run(16, keep_steps=True), team))
        assert (calls['n'] > before) == batched
    (one, a), (each, b) = runs
    assert one.summary['reconfigurations'] and a.dropped_packets == b.dropped_packets
    assert (a.dropped_packets > 0) == (drop > 0)
    drop_keys = {'wall_s', 'reconfigurations'}   # these hold solve times
    assert {k: v for k, v in one.summary.items() if k not in drop_keys} == \
        {k: v for k, v in each.summary.items() if k not in drop_keys}
    for r, q in zip(one.summary['reconfigurations'], each.summary['reconfigurations'], strict=True):
        assert (r['added'], r['removed'], r['weights']) == (q['added'], q['removed'], q['weights'])
    for x, y in zip(a.trackers, b.trackers):
        (px, dx, tx, cx), (py, dy, ty, cy) = x.round_state(), y.round_state()
        for u, v in ((px.weights, py.weights), (px.means, py.means), (px.covs, py.covs), (dx, dy), (tx, ty)):
            np.testing.assert_array_equal(u, v)
        assert cx == cy
    for s, t in zip(one.steps, each.steps):
        for ea, eb in zip(s.estimates, t.estimates):
            assert ea.cardinality == eb.cardinality
            np.testing.assert_array_equal(ea.tgcs.covs, eb.tgcs.covs)


def test_the_scripts_offer_every_strategy_of_the_table():
    """start_team.py and simulate.py share add_run_arguments: every entry (the attribution arms too) is a choice."""
    import argparse

    from base_station.strategies import STRATEGIES
    from mtt_bringup.cli import add_run_arguments
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    for name in STRATEGIES:
        assert parser.parse_args(['--strategy', name]).strategy == name
