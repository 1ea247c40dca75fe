"""``simulate.py --record``: a headless run written as the ROS team records it (no DDS)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader

from mtt_bringup import bag
from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.headless_recording import RecordedTeam, recorded_topics
from mtt_bringup.scenario import load_scenario
from mtt_msgs_py import convert as cv
from mtt_msgs_py import qos, topics
from mtt_recorder.mcap_recorder import read_runner, read_summary
from mtt_recorder.recorder_ros import message_class

SCRIPTS = Path(__file__).resolve().parents[4] / 'scripts'


def scenario(events=((4, 0),)):
    sc = load_scenario(None)
    return dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='list', events=tuple(events)))


def _script(name, *args):
    return subprocess.run([sys.executable, str(SCRIPTS / name), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """A 3-robot greedy run of 10 steps with a degradation at step 4, recorded, and the same run
    unrecorded with every step kept."""
    path = tmp_path_factory.mktemp('rec') / 'run.mcap'
    sc = scenario()
    result = RecordedTeam(path, sc, 3, 5, strategy='greedy').run(10)
    plain = HeadlessTeam(sc, 3, 5, strategy='greedy').run(10, keep_steps=True)
    return path, result, plain, sc


def test_recording_does_not_change_the_run(recorded):
    _, result, plain, _ = recorded
    assert result.summary['per_step'] == plain.summary['per_step']
    for key in ('step', 'added', 'removed', 'weights', 'epoch'):   # not the solve times
        assert [r[key] for r in result.summary['reconfigurations']] == [r[key] for r in plain.summary['reconfigurations']]
    assert [r['step'] for r in plain.summary['reconfigurations']] == [4]


def test_the_recording_holds_the_engine_s_run_bit_exactly(recorded):
    path, result, plain, sc = recorded
    run = bag.load(path)
    assert run.n == 3 and run.dropped == 0 and run.runner == 'headless' == read_runner(path)
    assert read_summary(path) == result.summary
    for rec in plain.steps:
        k = rec.world.step
        np.testing.assert_array_equal(run.truth[k].states, rec.world.truth.states)
        np.testing.assert_array_equal(run.truth[k].ids, rec.world.truth.ids)
        np.testing.assert_array_equal(run.poses[k], rec.world.positions)
        for i, est in enumerate(rec.estimates):
            got = run.estimates[k][i]
            assert (got.epoch, got.cardinality) == (est.epoch, est.cardinality)
            np.testing.assert_array_equal(got.tgcs.means, est.tgcs.means)
            np.testing.assert_array_equal(got.tgcs.covs, est.tgcs.covs)
        m = run.metrics[k]
        assert list(m.ospa) == rec.evaluation.ospa and list(m.cardinality) == rec.evaluation.cardinality
        assert m.truth_count == rec.evaluation.truth_count
    assert sorted(run.configurations) == [0, 1] and run.configurations[1].start_step == 5
    np.testing.assert_array_equal(run.configurations[1].weights, plain.steps[5].configuration.weights)
    assert [r for _, r in run.decisions] == result.summary['reconfigurations']
    assert bag.degraded_at(run, 4) == {0}


def test_counts_log_times_and_channels_are_the_ros_recorder_s(recorded):
    path, _, plain, sc = recorded
    steps, rounds, n = 10, sc.filter.rounds(3), 3
    times: dict = {}
    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            cls = message_class(schema.name)
            assert isinstance(deserialize_message(message.data, cls), cls)
            times.setdefault(channel.topic, []).append(message.log_time)
    # the recorder node's channels: every topic of the team but /recorder/ready
    assert sorted(channels) == sorted(t for t, _ in topics.all_topics(n) if t != topics.RECORDER_READY)
    assert [t for t, _ in recorded_topics(n)][:2] == [topics.CLOCK, topics.SUMMARY]
    import yaml
    for topic, ch in channels.items():
        offered = yaml.safe_load(ch.metadata['offered_qos_profiles'])
        assert offered == [qos.to_rosbag2_dict(qos.qos_for_topic(topic))] * (n if topic == topics.DIAGNOSTICS else 1)
    step_ns = [k * cv.STEP_PERIOD_NS for k in range(steps)]
    per_step = [topics.CLOCK, topics.TRUTH, topics.ROBOT_POSES, topics.BASE_STATION_DONE, topics.METRICS,
                topics.VISUALIZATION] + [topics.robot_topic(i, t) for i in range(n)
                                         for t in (topics.POSE, topics.MEASUREMENTS, topics.ESTIMATE, topics.DONE)]
    for topic in per_step:
        assert times[topic] == step_ns, topic
    for i in range(n):
        assert times[topics.tgc_topic(i)] == [t for t in step_ns for _ in range(rounds)]
    assert times[topics.DIAGNOSTICS] == [t for t in step_ns for _ in range(n)]
    # configuration 0 before the clock starts; the decision and its configuration and waypoints
    # at the decision step (no stamp: the latest /clock; the waypoints' stamp is that step)
    assert times[topics.CONFIGURATION] == [0, 4 * cv.STEP_PERIOD_NS]
    assert times[topics.DECISION] == times[topics.WAYPOINTS] == [4 * cv.STEP_PERIOD_NS]
    assert times[topics.SUMMARY] == [(steps - 1) * cv.STEP_PERIOD_NS]
    with AnyReader([path]) as other:
        seen: dict = {}
        for conn, _, raw in other.messages():
            other.deserialize(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
    assert seen == {t: len(v) for t, v in times.items()}


def test_simulate_record_as_a_user_would(tmp_path):
    path = tmp_path / 'out' / 'run.mcap'
    res = _script('simulate.py', '--robots', '2', '--steps', '3', '--record', path)
    assert res.returncode == 0, res.stderr
    assert f'recording: {path}' in res.stdout
    res = _script('inspect_bag.py', path)
    assert res.returncode == 0, res.stderr
    assert 'recorded by: headless' in res.stdout and '/metrics' in res.stdout


@pytest.mark.parametrize('args, needle', [
    (['--record', 'out.txt'], '--record: expected a path ending in .mcap'),
    (['--record', '/proc/no/run.mcap'], 'simulate: --record: cannot write'),
])
def test_simulate_rejects_a_bad_record_path(args, needle):
    res = _script('simulate.py', '--robots', '2', '--steps', '2', *args)
    assert res.returncode == 2 and needle in res.stderr and 'Traceback' not in res.stderr
