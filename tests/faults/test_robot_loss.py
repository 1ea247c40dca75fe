"""Scheduled robot losses (``failures``): the schedule, the headless engine, and both ROS layouts.

A robot lost at step ``k`` takes no part from ``k`` on. Checked here: the schedule's rules
(list and every, its prefix property, bad input named); a headless run in which the lost robot
sends nothing and is not updated, its neighbours fuse without it, and the metrics leave it out
(recomputed from the per-step rows); and a ROS team that really stops the robot (SIGKILL per
process, node destroyed in-process) and equals the headless engine to 1e-9.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.scenario import Scenario
from sim_world.config import ConfigError, FailuresConfig

TIMEOUT_S = 240


def _with_losses(scenario, events=(), mode='list', every=50):
    return dataclasses.replace(scenario, failures=FailuresConfig(mode=mode, events=tuple(map(tuple, events)),
                                                                 every=every))


# -- the schedule ----------------------------------------------------------------------------

def test_a_list_schedule_is_sorted_and_cut_at_the_run_length():
    f = FailuresConfig(mode='list', events=((9, 0), (4, 3), (30, 1)))
    assert f.schedule(5, 0, 20) == [(4, 3), (9, 0)]
    assert FailuresConfig().schedule(5, 0, 20) == []


def test_every_F_steps_a_remaining_robot_is_lost_until_one_is_left():
    f = FailuresConfig(mode='every', every=3)
    sched = f.schedule(5, 11, 1000)
    assert [k for k, _ in sched] == [3, 6, 9, 12]          # n - 1 losses, then one robot stays
    assert len({r for _, r in sched}) == 4
    assert f.schedule(5, 11, 10) == sched[:3]              # a prefix: the run length changes no draw
    assert f.schedule(5, 11, 1000) == sched                # deterministic for a seed
    draws = {tuple(r for _, r in f.schedule(5, s, 1000)) for s in range(40)}
    assert len(draws) > 20                                  # the seed picks the robots


@pytest.mark.parametrize('events, needle', [(((3, 5),), 'robot 5 is outside a team of 5'),
                                            (((3, 1), (6, 1)), 'robot 1 is lost twice'),
                                            (tuple((k + 1, k) for k in range(5)), 'one must stay')])
def test_a_schedule_the_team_cannot_have_is_refused(events, needle):
    with pytest.raises(ValueError, match=needle):
        FailuresConfig(mode='list', events=events).schedule(5, 0, 100)


@pytest.mark.parametrize('section, needle', [({'mode': 'sometimes'}, "failures.mode: expected one of"),
                                             ({'events': [[0, 1]]}, 'failures.events: entry 0'),
                                             ({'every': 0}, 'failures.every: must be an integer >= 1')])
def test_a_bad_failures_key_names_the_key_and_value(section, needle):
    with pytest.raises(ConfigError, match=needle):
        Scenario.from_dict({'failures': section})


def test_the_cli_refuses_a_loss_outside_the_team(script, tmp_path):
    cfg = tmp_path / 'loss.yaml'
    cfg.write_text('failures:\n  mode: list\n  events: [[3, 7]]\n')
    res = script('simulate.py', '--robots', '3', '--steps', '5', '--config', str(cfg), timeout=120)
    assert res.returncode == 2 and 'failures.events: robot 7 is outside a team of 3' in res.stderr, res.stderr


# -- headless --------------------------------------------------------------------------------

def test_a_headless_loss_removes_the_robot_from_the_team_and_the_metrics(make_scenario):
    """n = 5 on the line 0-1-2-3-4; the middle robot 2 is lost at step 6 (the graph splits)."""
    n, steps, k_loss = 5, 16, 6
    sc = _with_losses(make_scenario([(3, 4)]), [(k_loss, 2)])
    team = HeadlessTeam(sc, n, 3, strategy='greedy')
    sent, fused = [], []
    team.on_packets = lambda packets: sent.append((len(sent) // team.rounds, [p.sender for p in packets]))
    def wrap(fuse, robot):
        def fuse_and_log(weights, packets, last=True):
            fused.append(((len(sent) - 1) // team.rounds, robot, sorted(packets)))   # the round's step
            return fuse(weights, packets, last)
        return fuse_and_log

    for i, t in enumerate(team.trackers):
        t.fuse = wrap(t.fuse, i)
    result = team.run(steps, keep_steps=True)
    s = result.summary
    assert s['losses'] == [{'step': k_loss, 'robot': 2, 'detected': 'scheduled'}]
    for k, senders in sent:
        assert (2 in senders) == (k < k_loss), k
    for k, robot, senders in fused:
        assert robot != 2 or k < k_loss
        assert 2 not in senders or k < k_loss
    # the lost robot's tracker stopped: its estimate is the one of step k_loss - 1
    est = [rec.estimates[2] for rec in result.steps]
    assert all(e.step == k_loss - 1 for e in est[k_loss:])
    # the metrics: the lost robot is out from its loss step; the means are over the others
    rows = s['per_step']
    for row in rows:
        lost = row['step'] >= k_loss
        assert (row['ospa'][2] is None) == lost and row.get('lost', []) == ([2] if lost else [])
    values = [v for row in rows for v in row['ospa'] if v is not None]
    assert s['mean_ospa'] == pytest.approx(np.mean(values), rel=0, abs=1e-12)
    late = [v for row in rows[s['burn_in']:] for v in row['ospa'] if v is not None]
    assert s['mean_ospa_after_burn_in'] == pytest.approx(np.mean(late), rel=0, abs=1e-12)
    seg = s['loss_segments']
    assert [(g['first_step'], g['last_step'], g['robots']) for g in seg] == \
        [(0, k_loss - 1, [0, 1, 2, 3, 4]), (k_loss, steps - 1, [0, 1, 3, 4])]
    before = [v for row in rows[:k_loss] for v in row['ospa']]
    assert seg[0]['mean_ospa'] == pytest.approx(np.mean(before), rel=0, abs=1e-12)


def test_a_loss_leaves_the_other_robots_as_if_the_robot_had_never_sent(make_scenario):
    """Closed form of 'drop the lost neighbour and renormalise': with the end robot 4 of the line
    lost at step 1, robots 0..3 run exactly as a team whose robot 4 drops every packet, at step 1
    under the configuration in force and from step 2 under the station's reconfiguration around
    the loss (its configuration and waypoints given to the silent team too)."""
    sc = make_scenario([])
    lossy = HeadlessTeam(_with_losses(sc, [(1, 4)]), 5, 8)
    silent = HeadlessTeam(sc, 5, 8)
    def without_4(fuse):
        def fuse_without_4(weights, packets, last=True):
            return fuse(weights, {j: q for j, q in packets.items() if j != 4 or q.step < 1}, last)
        return fuse_without_4

    for t in silent.trackers:
        t.fuse = without_4(t.fuse)
    for _ in range(10):
        a, b = lossy.step(), silent.step()
        if a.decision is not None and a.decision.record['lost']:
            silent._pending = a.decision.configuration
            silent.world.set_waypoints(a.decision.waypoints)
        for i in range(4):
            assert a.estimates[i].cardinality == b.estimates[i].cardinality
            np.testing.assert_array_equal(a.estimates[i].tgcs.means, b.estimates[i].tgcs.means)


# -- ROS: both layouts equal the headless engine ---------------------------------------------

ROS_N, ROS_STEPS, ROS_SEED, LOSS = 5, 10, 2, (4, 2)


def _assert_same_run(a: dict, b: dict, tol: float = 1e-9) -> None:
    for summary in (a, b):
        assert summary['lockstep_kept'], (summary['late_steps'], summary['lost_packet_steps'])
        assert summary['late_steps'] == [] and summary['lost_packets'] == 0
    assert a['losses'] == b['losses'] == [{'step': LOSS[0], 'robot': LOSS[1], 'detected': 'scheduled'}]
    assert a['dropped_packets'] == b['dropped_packets']
    assert len(a['per_step']) == len(b['per_step'])
    for x, y in zip(a['per_step'], b['per_step']):
        assert x['step'] == y['step'] and x['truth_count'] == y['truth_count'] and x.get('lost') == y.get('lost')
        for key in ('ospa', 'cardinality'):
            assert [v is None for v in x[key]] == [v is None for v in y[key]]
            np.testing.assert_allclose([v or 0.0 for v in x[key]], [v or 0.0 for v in y[key]], rtol=0, atol=tol)
    assert a['mean_ospa'] == pytest.approx(b['mean_ospa'], rel=0, abs=tol)
    assert [(r['step'], r['added'], r['removed']) for r in a['reconfigurations']] == \
        [(r['step'], r['added'], r['removed']) for r in b['reconfigurations']]
    # the base station reconfigured around the lost middle robot at its loss step, alike in both
    at_loss = [[r for r in s['reconfigurations'] if r['lost']] for s in (a, b)]
    for recs in at_loss:
        assert [(r['step'], r['lost'], r['adopted']) for r in recs] == [(LOSS[0], [LOSS[1]], 'strategy')]
        assert recs[0]['epoch'] == recs[0]['previous_epoch'] + 1
    x, y = at_loss[0][0], at_loss[1][0]
    assert x['reconnected'] == y['reconnected'] and len(x['reconnected']) == 1 and x['team'] == y['team']
    np.testing.assert_allclose(x['weights'], y['weights'], rtol=0, atol=tol)
    assert np.asarray(x['weights'])[LOSS[1], LOSS[1]] == 1.0
    assert a['final_edges'] == b['final_edges'] and all(LOSS[1] not in e for e in a['final_edges'])


def _ros_scenario(make_scenario):
    sc = _with_losses(make_scenario([(6, 0)]), [LOSS])
    return dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, drop_rate=0.1))


def test_in_process_loss_destroys_the_node_and_equals_headless(domain_id, make_scenario, tmp_path, capfd):
    from mtt_bringup.orchestration import InProcessTeam, TeamRun
    sc = _ros_scenario(make_scenario)
    run = TeamRun(scenario=sc, robots=ROS_N, steps=ROS_STEPS, seed=ROS_SEED, strategy='greedy',
                  layout='in-process', out_dir=tmp_path / 'run', domain_id=domain_id)
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=TIMEOUT_S)
        assert team.stopped == {LOSS[1]}
        assert team.trackers[LOSS[1]] not in team.nodes
        assert team.trackers[LOSS[1]].protocol.last_step == LOSS[0] - 1
    assert f'robot {LOSS[1]} lost from step {LOSS[0]}' in capfd.readouterr().err
    ref = HeadlessTeam(sc, ROS_N, ROS_SEED, strategy='greedy').run(ROS_STEPS).summary
    _assert_same_run(summary, ref)


def test_process_per_node_loss_kills_the_process_and_equals_headless(domain_id, make_scenario, tmp_path, capfd):
    from mtt_bringup.orchestration import TeamRun, run_team
    sc = _ros_scenario(make_scenario)
    run = TeamRun(scenario=sc, robots=ROS_N, steps=ROS_STEPS, seed=ROS_SEED, strategy='greedy',
                  layout='process-per-node', out_dir=tmp_path / 'run', domain_id=domain_id)
    summary = run_team(run, timeout_s=TIMEOUT_S)
    assert f'robot_{LOSS[1]}/tracker killed (SIGKILL): robot {LOSS[1]} lost from step {LOSS[0]}' \
        in capfd.readouterr().err
    ref = HeadlessTeam(sc, ROS_N, ROS_SEED, strategy='greedy').run(ROS_STEPS).summary
    _assert_same_run(summary, ref)
