"""Topic names and QoS profiles."""

import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from mtt_msgs_py import qos, topics


def test_robot_namespaces_round_trip():
    for i in (0, 1, 9, 10, 29, 123):
        assert topics.robot_ns(i) == f'robot_{i}'
        assert topics.robot_index(topics.robot_ns(i)) == i
        assert topics.robot_index('/' + topics.robot_ns(i)) == i
        assert topics.tgc_topic(i) == f'/robot_{i}/tgc'
    for bad in ('robot_', 'robot_01', 'robot_-1', 'robo_1', 'robot_1x', 'base_station'):
        with pytest.raises(ValueError):
            topics.robot_index(bad)
    with pytest.raises(ValueError):
        topics.robot_ns(-1)
    with pytest.raises(ValueError):
        topics.robot_topic(0, 'nope')


def test_all_topics_unique_and_typed():
    pairs = topics.all_topics(5)
    names = [t for t, _ in pairs]
    assert len(names) == len(set(names)) == 13 + 5 * len(topics.PER_ROBOT)  # 13 global topics (README table)
    for name, ty in pairs:
        assert topics.topic_type(name) == ty
        assert name.startswith('/')
    with pytest.raises(ValueError):
        topics.topic_type('/robot_x/tgc')
    with pytest.raises(ValueError):
        topics.all_topics(0)


def test_profiles_per_topic():
    for name, _ in topics.all_topics(3):
        p = qos.qos_for_topic(name)
        assert p.reliability == ReliabilityPolicy.RELIABLE
    for name in (topics.CONFIGURATION, topics.WAYPOINTS, topics.DECISION, topics.SUMMARY, topics.LOSSES):
        assert qos.qos_for_topic(name).durability == DurabilityPolicy.TRANSIENT_LOCAL
    for name in (topics.measurements_topic(0), topics.done_topic(1), topics.DIAGNOSTICS):
        p = qos.qos_for_topic(name)
        assert p.durability == DurabilityPolicy.VOLATILE and p.depth >= 1000
    # T-GC packets keep a few steps of history for neighbours that subscribe late
    p = qos.qos_for_topic(topics.tgc_topic(2))
    assert p.durability == DurabilityPolicy.TRANSIENT_LOCAL and p.depth >= 2 * 15
