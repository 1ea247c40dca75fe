"""Garbage during a live run: the fuzzer node (``TeamRun.fuzz_rate_hz``, ``start_team.py --fuzz RATE``).

The fuzzer publishes malformed messages (:class:`mtt_bringup.fuzz_mutations.Garbage`, the decoder
fuzz's seeded mutator) on every topic the team decodes. Checked here:

* without ROS: the fuzzer's samples are valid for every decoder of their topic, and what it
  draws is rejected by every decoder, also in the stricter states a node can be in (a tracker
  expecting a later epoch); the draws are seeded; bad arguments are named;
* a team of 3 running 15 steps in-process beside the fuzzer equals the headless engine (the
  clean run of the same seed) step by step to 1e-9, keeps lockstep, and its summary counts the
  rejections under each node and subscription (``rejected_messages``), at most as many as
  the fuzzer sent on those topics;
* ``--fuzz`` and ``fuzz_rate_hz`` refuse rates outside ``(0, 1000]``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from mtt_msgs_py import convert as cv
from mtt_msgs_py import topics
from mtt_msgs_py.errors import DecodeError
from mtt_bringup.fuzz_mutations import Garbage, team_targets

N, ROUNDS, PERIOD_NS = 3, 2, 500_000_000


def _targets(seed: int = 0):
    rng = np.random.default_rng(seed)
    return team_targets(N, ROUNDS, PERIOD_NS, rng), rng


def test_the_targets_cover_every_decoded_topic_and_their_samples_are_valid():
    targets, _ = _targets()
    names = {t.topic for t in targets}
    per_robot = {f(i) for i in range(N) for f in (topics.tgc_topic, topics.measurements_topic,
                                                   topics.estimate_topic, topics.done_topic)}
    assert names == per_robot | {topics.CONFIGURATION, topics.BASE_STATION_DONE, topics.DIAGNOSTICS,
                                 topics.ROBOT_POSES, topics.WAYPOINTS, topics.DECISION, topics.LOSSES}
    for t in targets:
        for sample in t.samples:
            assert isinstance(sample, t.msg_type)
            for decode in t.decoders:
                decode(sample)          # raises if the sample (or the decoder call) were wrong
    raw_only = {t.topic for t in targets if t.raw_only}
    assert raw_only == {f(i) for i in range(N) for f in (topics.tgc_topic, topics.measurements_topic)}


def _stricter(topic: str):
    """Decoder calls of nodes in later states (a tracker that has seen epoch 2, ...)."""
    if topic == topics.CONFIGURATION:
        return [lambda m, e=e: cv.configuration_from_msg(m, N, min_epoch=e) for e in (1, 2, 5)]
    if topic.endswith('/tgc'):
        return [lambda m, e=e: cv.tgc_packet_from_msg(m, N, min_epoch=e, max_round=ROUNDS) for e in (1, 3)]
    if topic.endswith('/estimate'):
        return [lambda m: cv.estimate_from_msg(m, N, min_epoch=2)]
    return []


def test_every_draw_is_rejected_by_every_decoder_and_the_draws_are_seeded():
    targets, rng = _targets(3)
    garbage = Garbage(targets, rng, N, ROUNDS)
    for t in targets:
        for _ in range(60):
            data = garbage.draw(t)
            assert isinstance(data, bytes)
            # raw subscribers decode the bytes (payloads), the others what rclpy deserializes
            forms = [data] if t.msg_type is Float64MultiArray else []
            if not t.raw_only:
                forms.append(deserialize_message(data, t.msg_type))
            for msg in forms:
                for decode in list(t.decoders) + _stricter(t.topic):
                    with pytest.raises(DecodeError):
                        decode(msg)
    draws = []
    for seed in (3, 3, 4):
        targets, rng = _targets(seed)
        garbage = Garbage(targets, rng, N, ROUNDS)
        draws.append([_content(garbage.draw(t), t.msg_type) for t in targets for _ in range(3)])
    assert draws[0] == draws[1] and draws[0] != draws[2]


def _content(data: bytes, msg_type: type):
    """What a message says: rclpy leaves the CDR padding of what it serializes uninitialised."""
    try:
        return str(deserialize_message(data, msg_type))
    except Exception:  # noqa: BLE001 - bytes only a raw subscriber takes: compared as they are
        return data


@pytest.mark.parametrize('kwargs, needle', [({'n': 0}, 'n: must be a positive integer'),
                                            ({'rounds': 0}, 'rounds: must be a positive integer'),
                                            ({'period_ns': 0}, 'period_ns: must be a positive integer')])
def test_bad_target_arguments_are_named(kwargs, needle):
    args = {'n': N, 'rounds': ROUNDS, 'period_ns': PERIOD_NS, **kwargs}
    with pytest.raises(ValueError, match=needle):
        team_targets(args['n'], args['rounds'], args['period_ns'], np.random.default_rng(0))


def test_rejections_are_summed_per_node_and_nodes_without_any_left_out(tmp_path):
    import json

    from mtt_bringup.orchestration import read_rejections, with_rejections
    (tmp_path / 'robot_0_tracker.json').write_text(json.dumps({'node': '/robot_0/tracker',
                                                              'rejections': {'tgc': 4, 'meas': 0}}))
    (tmp_path / 'world.json').write_text(json.dumps({'node': '/world', 'rejections': {}}))
    (tmp_path / 'broken.json').write_text('{')
    counts = read_rejections(tmp_path)
    assert counts == {'/robot_0/tracker': {'tgc': 4, 'meas': 0}, '/world': {}}
    s = with_rejections({'mean_ospa': 1.0}, counts)
    assert s == {'mean_ospa': 1.0, 'rejected_messages': {'/robot_0/tracker': {'tgc': 4}}, 'rejected_total': 4}


# -- a live team ---------------------------------------------------------------------------

STEPS, SEED, RATE_HZ = 15, 5, 20.0
TIMEOUT_S = 120


def test_a_team_beside_the_fuzzer_equals_the_clean_run_and_counts_the_rejections(domain_id, make_scenario,
                                                                                   tmp_path):
    from mtt_bringup.engine import HeadlessTeam
    from mtt_bringup.orchestration import InProcessTeam, TeamRun
    sc = make_scenario([(4, 1)])
    run = TeamRun(scenario=sc, robots=N, steps=STEPS, seed=SEED, strategy='greedy', layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id, fuzz_rate_hz=RATE_HZ, log_level='error')
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=TIMEOUT_S)
        sent = dict(team.fuzzer.sent)
    clean = HeadlessTeam(sc, N, SEED, strategy='greedy').run(STEPS).summary

    assert summary['lockstep_kept'], (summary['late_steps'], summary['lost_packet_steps'])
    assert len(summary['per_step']) == len(clean['per_step']) == STEPS
    for x, y in zip(summary['per_step'], clean['per_step']):
        assert x['step'] == y['step'] and x['truth_count'] == y['truth_count']
        for key in ('ospa', 'cardinality'):
            np.testing.assert_allclose(x[key], y[key], rtol=0, atol=1e-9)
    assert summary['mean_ospa'] == pytest.approx(clean['mean_ospa'], rel=0, abs=1e-9)
    assert [(r['step'], r['added'], r['removed']) for r in summary['reconfigurations']] == \
        [(r['step'], r['added'], r['removed']) for r in clean['reconfigurations']]
    assert summary['final_edges'] == clean['final_edges']

    rejected = summary['rejected_messages']
    # every decoding subscriber saw garbage: each tracker on its scans, its neighbours' packets,
    # the configuration and the losses; the station on estimates, reports, poses and losses;
    # the world on the rest
    for i in range(N):
        assert {'meas', 'tgc', 'config', 'losses'} <= set(rejected[f'/robot_{i}/tracker']), rejected
    assert {'est', 'diag', 'poses', 'losses'} <= set(rejected['/base_station']), rejected
    # (the world's done markers are not reached while their readers ask for a liveliness lease)
    assert {'est', 'config', 'wp', 'decision'} <= set(rejected['/world']), rejected
    # no more rejections than garbage sent on the topics a subscription reads
    for i in range(N):
        got = rejected[f'/robot_{i}/tracker']
        assert got['meas'] <= sent[topics.measurements_topic(i)]
        assert got['tgc'] <= sum(sent[topics.tgc_topic(j)] for j in range(N) if j != i)
        assert got['config'] <= sent[topics.CONFIGURATION]
        assert got['losses'] <= sent[topics.LOSSES]
    assert rejected['/base_station']['losses'] <= sent[topics.LOSSES]
    world = rejected['/world']
    assert world['est'] <= sum(sent[topics.estimate_topic(i)] for i in range(N))
    assert world.get('done', 0) <= sum(sent[topics.done_topic(i)] for i in range(N)) + sent[topics.BASE_STATION_DONE]
    assert summary['rejected_total'] == sum(sum(c.values()) for c in rejected.values())
    assert min(sent.values()) >= 20                          # the fuzzer ran through the whole run


def test_a_bad_fuzz_rate_is_refused(tmp_path, make_scenario, script):
    from mtt_bringup.orchestration import TeamRun
    for bad in (0.0, -1.0, 1e4, float('nan')):
        with pytest.raises(ValueError, match='fuzz_rate_hz: expected a rate in'):
            TeamRun(scenario=make_scenario([]), robots=3, steps=2, fuzz_rate_hz=bad, out_dir=tmp_path)
    res = script('start_team.py', '--robots', '3', '--steps', '2', '--fuzz', '0', timeout=120)
    assert res.returncode == 2 and '--fuzz: expected a positive number' in res.stderr, res.stderr
    res = script('start_team.py', '--robots', '3', '--steps', '2', '--fuzz', '5000', timeout=120)
    assert res.returncode == 2 and '--fuzz: expected a number within 0.01..1000' in res.stderr, res.stderr


def test_the_fuzzer_is_a_team_node_with_its_parameters(tmp_path, make_scenario):
    import yaml

    from mtt_bringup.orchestration import TeamRun, team_nodes, write_files
    sc = make_scenario([])
    run = TeamRun(scenario=dataclasses.replace(sc), robots=4, steps=3, seed=9, out_dir=tmp_path, fuzz_rate_hz=7.5)
    assert [n.fqn for n in team_nodes(run)][-1] == '/fuzzer'
    params = yaml.safe_load(write_files(run).read_text())['/fuzzer']['ros__parameters']
    assert params == {'n_robots': 4, 'consensus_rounds': sc.filter.rounds(4), 'rate_hz': 7.5, 'seed': 9,
                      'step_period_ns': int(round(sc.world.dt * 1e9))}
    assert '/fuzzer' not in [n.fqn for n in team_nodes(dataclasses.replace(run, fuzz_rate_hz=None))]
