"""Message loss: a seeded ``--drop-rate P`` drops T-GC packets at the sender, in every runner alike.

The rule (:mod:`tracker_node.packet_drop`) is keyed by ``(seed, step, round, sender)``. Checked
here: the hash against SplitMix64's published outputs and its drop frequency; headless runs
for P in {0.01, 0.1, 0.3} that finish, send exactly the packets the rule keeps, count exactly
the ones it drops, and renormalise every round (the cardinality consensus in closed form); the
scenario key and the flags refuse bad values; and a ROS team, in-process and process per node,
equals the headless engine to 1e-9 at P = 0.1 without any round timeout.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

import numpy as np
import pytest

from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.scenario import Scenario
from tracker_node.packet_drop import count_dropped, drop_draw, packet_dropped, splitmix64
from sim_world.config import ConfigError

TIMEOUT_S = 240


def _with_drop_rate(scenario, rate: float):
    return dataclasses.replace(scenario, faults=dataclasses.replace(scenario.faults, drop_rate=rate))


# -- the rule -------------------------------------------------------------------------------

def test_splitmix64_gives_the_generators_published_outputs():
    """The first three outputs of SplitMix64 from seed 0 (the state advances by the golden gamma)."""
    gamma = 0x9E3779B97F4A7C15
    outputs = [splitmix64((i * gamma) & (2 ** 64 - 1)) for i in range(3)]
    assert outputs == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]


@pytest.mark.parametrize('rate', [0.01, 0.1, 0.3])
def test_the_rule_drops_a_fraction_rate_of_the_keys(rate):
    """Over 40,000 keys the dropped fraction is within 5 binomial standard deviations of P."""
    keys = [(seed, k, r, j) for seed in (0, 7) for k in range(200) for r in range(4) for j in range(25)]
    dropped = sum(packet_dropped(*key, rate) for key in keys)
    sd = math.sqrt(len(keys) * rate * (1 - rate))
    assert abs(dropped - rate * len(keys)) < 5 * sd, (dropped, rate * len(keys))


def test_every_field_of_the_key_changes_the_decision():
    """Changing any one field of the key gives an uncorrelated draw (correlation ~ 0 over 5000 keys)."""
    rng = np.random.default_rng(3)
    base = rng.integers(0, 1000, size=(5000, 4))
    u = np.array([drop_draw(*map(int, key)) for key in base])
    for field in range(4):
        moved = base.copy()
        moved[:, field] += 1
        v = np.array([drop_draw(*map(int, key)) for key in moved])
        assert abs(np.corrcoef(u, v)[0, 1]) < 0.06, field
    assert 0.0 <= u.min() and u.max() < 1.0


def test_the_rule_refuses_a_negative_key_field():
    with pytest.raises(ValueError, match='drop key'):
        drop_draw(0, -1, 0, 0)


# -- headless ---------------------------------------------------------------------------------

class _Probe:
    """Wraps every tracker's ``fuse`` of a team: records who was fused, checks the cardinality
    consensus of each round in closed form, ``c_i' = sum_{j in S} A_ij c_j / sum_{j in S} A_ij``
    over ``S`` = the robot and the neighbours whose packets it got."""

    def __init__(self, team: HeadlessTeam) -> None:
        self.rounds = team.rounds
        self.sent: list = []    # per round, in order: the senders whose packets were sent
        self.fused: dict = {}   # (step, round, robot) -> senders fused
        self.worst = 0.0        # largest relative error of the closed-form cardinality
        team.on_packets = lambda packets: self.sent.append([p.sender for p in packets])
        for tracker in team.trackers:
            tracker.fuse = self._wrap(tracker, tracker.fuse)

    def _wrap(self, tracker, fuse):
        def wrapped(weights, packets, last=True):
            k, r = divmod(len(self.sent) - 1, self.rounds)
            own = tracker.packet(0, 0, 0).cardinality
            present = {j: w for j, w in weights.items() if j == tracker.robot or j in packets}
            values = {j: own if j == tracker.robot else packets[j].cardinality for j in present}
            expected = sum(present[j] * values[j] for j in present) / sum(present.values())
            fuse(weights, packets, last)
            got = tracker.packet(0, 0, 0).cardinality
            self.worst = max(self.worst, abs(got - expected) / max(1.0, abs(expected)))
            self.fused[(k, r, tracker.robot)] = (sorted(weights), sorted(packets))
        return wrapped


@pytest.mark.parametrize('rate', [0.01, 0.1, 0.3])
def test_a_headless_run_drops_exactly_the_rules_packets_and_renormalises(make_scenario, rate):
    """n = 5 on a line, 20 steps, a degradation and a greedy reconfiguration at step 6."""
    n, steps, seed = 5, 20, 4
    sc = _with_drop_rate(make_scenario([(6, 2)]), rate)
    team = HeadlessTeam(sc, n, seed, strategy='greedy')
    probe = _Probe(team)
    summary = team.run(steps).summary
    assert len(summary['per_step']) == steps    # every step ran, none waited for a dropped packet
    rounds = sc.filter.rounds(n)
    expected = sum(packet_dropped(seed, k, r, j, rate) for k in range(steps) for r in range(rounds)
                   for j in range(n))
    assert expected > 0    # the seed gives every rate at least one drop
    assert summary['dropped_packets'] == expected == count_dropped(seed, steps, rounds, range(n), rate)
    assert summary['lost_packets'] == 0 and summary['lockstep_kept'] is True
    assert len(summary['per_step']) == steps and len(summary['reconfigurations']) == 1
    assert len(probe.sent) == steps * rounds
    for idx, senders in enumerate(probe.sent):
        k, r = divmod(idx, rounds)
        assert senders == [j for j in range(n) if not packet_dropped(seed, k, r, j, rate)], (k, r)
    assert sum(map(len, probe.sent)) == steps * rounds * n - expected
    # each robot fused exactly its neighbours whose packets were not dropped, renormalising
    assert len(probe.fused) == steps * rounds * n
    for (k, r, i), (row, senders) in probe.fused.items():
        assert senders == [j for j in row if j != i and not packet_dropped(seed, k, r, j, rate)], (k, r, i)
    assert probe.worst < 1e-12
    for row in summary['per_step']:
        assert all(math.isfinite(v) for v in row['ospa'] + row['cardinality'])


def test_a_drop_rate_of_one_leaves_every_robot_alone():
    """P = 1: no packet is ever sent, so every tracker equals a team of one (its local filter fed
    the same scans): the rounds renormalise onto the robot itself."""
    from mtt_bringup.scenario import load_scenario
    from tracker_node.tracker import Tracker
    sc = _with_drop_rate(load_scenario(None), 1.0)
    sc = dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='none'))
    team = HeadlessTeam(sc, 3, 5)
    alone = [Tracker(i, sc.filter, 'gmf') for i in range(3)]
    for _ in range(12):
        rec = team.step()
        for i, tracker in enumerate(alone):
            tracker.local_update(rec.world.measurements[i])
            for _ in range(team.rounds):
                tracker.fuse({i: 1.0}, {})
            est = tracker.estimate(rec.world.step, 0)
            assert est.cardinality == pytest.approx(rec.estimates[i].cardinality, rel=0, abs=1e-12)
            np.testing.assert_allclose(est.tgcs.means, rec.estimates[i].tgcs.means, rtol=0, atol=1e-12)
    assert team.dropped_packets == 12 * team.rounds * 3


def test_without_a_drop_rate_the_run_is_unchanged(make_scenario):
    """P = 0 (the presets' value) drops nothing and keeps the run bit for bit."""
    sc = make_scenario([(5, 1)])
    a = HeadlessTeam(sc, 4, 2).run(12).summary
    b = HeadlessTeam(_with_drop_rate(sc, 0.0), 4, 2).run(12).summary
    assert a['dropped_packets'] == b['dropped_packets'] == 0
    assert [r['ospa'] for r in a['per_step']] == [r['ospa'] for r in b['per_step']]
    c = HeadlessTeam(_with_drop_rate(sc, 0.3), 4, 2).run(12).summary
    assert [r['cardinality'] for r in c['per_step']] != [r['cardinality'] for r in a['per_step']]


# -- settings and flags -----------------------------------------------------------------------

@pytest.mark.parametrize('value, needle', [(1.5, '1.5'), (-0.1, '-0.1'), ('high', "'high'"), (float('nan'), 'nan')])
def test_a_bad_drop_rate_in_the_scenario_names_the_key_and_value(value, needle):
    with pytest.raises(ConfigError, match=r'faults\.drop_rate') as err:
        Scenario.from_dict({'faults': {'drop_rate': value}})
    assert needle in str(err.value)


def test_the_drop_rate_is_a_scenario_key_of_both_presets(tmp_path):
    from mtt_bringup.scenario import PRESETS, load_scenario
    for preset in PRESETS:
        assert load_scenario(None, preset=preset).faults.drop_rate == 0.0
    path = tmp_path / 'lossy.yaml'
    path.write_text('preset: paper\nfaults:\n  drop_rate: 0.2\n')
    sc = load_scenario(str(path))
    assert sc.faults.drop_rate == 0.2 and Scenario.from_dict(sc.to_dict()) == sc


@pytest.mark.parametrize('name', ['simulate.py', 'start_team.py'])
@pytest.mark.parametrize('value', ['1.5', '-0.2', 'nan', 'x'])
def test_the_drop_rate_flag_refuses_a_bad_value(script, name, value):
    res = script(name, '--drop-rate', value, '--steps', '1', timeout=120)
    assert res.returncode == 2
    assert '--drop-rate' in res.stderr and repr(value) in res.stderr, res.stderr


def test_simulate_reports_the_dropped_packets(script, tmp_path):
    out = tmp_path / 'summary.json'
    res = script('simulate.py', '--robots', '4', '--steps', '10', '--seed', '3', '--drop-rate', '0.2',
                 '--summary', str(out), timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads(out.read_text())
    rounds = summary['consensus_rounds']
    assert summary['scenario']['faults']['drop_rate'] == 0.2
    assert summary['dropped_packets'] == count_dropped(3, 10, rounds, range(4), 0.2) > 0
    assert f"{summary['dropped_packets']} T-GC packets dropped at the sender" in res.stdout


# -- ROS: both layouts equal the headless engine -------------------------------------------

def _assert_same_run(a: dict, b: dict, tol: float = 1e-9) -> None:
    for summary in (a, b):
        assert summary['lockstep_kept'], (summary['late_steps'], summary['lost_packet_steps'])
        assert summary['late_steps'] == [] and summary['lost_packets'] == 0
    assert a['dropped_packets'] == b['dropped_packets'] > 0
    assert len(a['per_step']) == len(b['per_step'])
    for x, y in zip(a['per_step'], b['per_step']):
        assert x['step'] == y['step'] and x['truth_count'] == y['truth_count']
        np.testing.assert_allclose(x['ospa'], y['ospa'], rtol=0, atol=tol)
        np.testing.assert_allclose(x['cardinality'], y['cardinality'], rtol=0, atol=tol)
    assert [(r['step'], r['added'], r['removed']) for r in a['reconfigurations']] == \
        [(r['step'], r['added'], r['removed']) for r in b['reconfigurations']]


ROS_N, ROS_STEPS, ROS_SEED, ROS_RATE = 5, 10, 6, 0.1


def _ros_scenario(make_scenario):
    return _with_drop_rate(make_scenario([(4, 2)]), ROS_RATE)


def test_in_process_team_with_drops_equals_headless(domain_id, make_scenario, tmp_path):
    """n = 5, P = 0.1: the trackers publish no dropped packet, fuse each round with exactly the
    neighbours whose packets the rule kept, and never wait for a dropped one (a wait would end in
    a round timeout, counted as a lost packet)."""
    from mtt_bringup.orchestration import InProcessTeam, TeamRun
    sc = _ros_scenario(make_scenario)
    run = TeamRun(scenario=sc, robots=ROS_N, steps=ROS_STEPS, seed=ROS_SEED, strategy='greedy',
                  layout='in-process', out_dir=tmp_path / 'run', domain_id=domain_id)
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=TIMEOUT_S)
        dropped = [t.protocol.dropped_total for t in team.trackers]
        logs = [list(t.protocol.fusion_log) for t in team.trackers]
        configs = {c.epoch: c for t in team.trackers for c in t.protocol.configs}
    ref = HeadlessTeam(sc, ROS_N, ROS_SEED, strategy='greedy').run(ROS_STEPS).summary
    _assert_same_run(summary, ref)
    assert sum(dropped) == summary['dropped_packets']
    for i, log in enumerate(logs):
        assert len(log) == ROS_STEPS * sc.filter.rounds(ROS_N)
        for step, rnd, epoch, senders in log:
            kept = [j for j in configs[epoch].neighbours(i) if not packet_dropped(ROS_SEED, step, rnd, j, ROS_RATE)]
            assert list(senders) == kept, (i, step, rnd)


@pytest.mark.parametrize('fusion', ['gmf', 'gmf_flood', 'scan_flood'])
def test_process_per_node_team_with_drops_equals_headless(domain_id, make_scenario, tmp_path, fusion):
    """Also the relaying rule: a dropped packet takes the sets it relays with it, alike in both."""
    from mtt_bringup.orchestration import TeamRun, run_team
    sc = _ros_scenario(make_scenario)
    run = TeamRun(scenario=sc, robots=ROS_N, steps=ROS_STEPS, seed=ROS_SEED, strategy='greedy', fusion=fusion,
                  layout='process-per-node', out_dir=tmp_path / 'run', domain_id=domain_id)
    summary = run_team(run, timeout_s=TIMEOUT_S)
    assert summary['runner'] == 'ros-process-per-node'
    ref = HeadlessTeam(sc, ROS_N, ROS_SEED, fusion=fusion, strategy='greedy').run(ROS_STEPS).summary
    _assert_same_run(summary, ref)
