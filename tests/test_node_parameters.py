"""Every team node reads its parameters once, at start-up: a later set is refused, not ignored."""

from __future__ import annotations

import pytest
from rclpy.parameter import Parameter

#: rclpy's own parameter, which it reads while the node runs.
RCLPY_RUNTIME = {'use_sim_time'}


def _other_value(value):
    """A value of the same ROS type as ``value`` but different from it."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float, str)):
        return value + (1 if isinstance(value, int) else 1.0 if isinstance(value, float) else 'x')
    items = list(value)
    if items and isinstance(items[0], str):
        return items + ['x']
    return [float(v) for v in items] + [1.0]


def _plain(value):
    """A parameter value as a comparable Python value (arrays as lists)."""
    return value if isinstance(value, (bool, int, float, str)) else list(value)


def _team_nodes(context, tmp_path):
    from base_station.station_ros import BaseStationNode
    from mtt_bringup.team_recorder_ros import TeamRecorderNode
    from sim_world.world_ros import WorldNode
    from tracker_node.tracker_ros import TrackerNode
    team = [Parameter('n_robots', value=2)]
    return [TrackerNode(context=context, namespace='/robot_0', parameter_overrides=team),
            BaseStationNode(context=context, parameter_overrides=team),
            WorldNode(context=context, parameter_overrides=team),
            TeamRecorderNode(context=context, parameter_overrides=[Parameter('output', value=str(tmp_path / 'r.mcap')),
                                                                   Parameter('team_size', value=2)])]


def test_every_parameter_of_every_team_node_refuses_a_set_and_keeps_its_value(context, tmp_path):
    nodes = _team_nodes(context, tmp_path)
    try:
        for node in nodes:
            names = [n for n in node.list_parameters([], 0).names if n not in RCLPY_RUNTIME]
            assert len(names) > 5, (node.get_fully_qualified_name(), names)
            for name in names:
                before = node.get_parameter(name).value
                assert node.describe_parameter(name).read_only, (node.get_fully_qualified_name(), name)
                [result] = node.set_parameters([Parameter(name, value=_other_value(before))])
                assert not result.successful and 'read-only' in result.reason, (name, result.reason)
                assert _plain(node.get_parameter(name).value) == _plain(before), name
    finally:
        for node in nodes:
            node.destroy_node()


def test_ros2_param_set_through_the_parameter_service_is_refused_with_the_reason(context, tmp_path):
    # what `ros2 param set /world steps 5` does: a SetParameters request to the node's service
    import rclpy
    from rclpy.parameter_client import AsyncParameterClient

    from mtt_runtime.spinning import SliceSpinner, make_executor
    from sim_world.world_ros import WorldNode
    world = WorldNode(context=context, parameter_overrides=[Parameter('n_robots', value=1)])
    user = rclpy.create_node('ros2cli', context=context)
    executor = make_executor(context=context)
    for n in (world, user):
        executor.add_node(n)
    spinner = SliceSpinner(executor, user, 0.05)
    try:
        client = AsyncParameterClient(user, '/world')
        assert spinner.spin_until(lambda: client.services_are_ready(), timeout_s=20.0)
        future = client.set_parameters([Parameter('steps', value=5), Parameter('filter_none', value=1)])
        assert spinner.spin_until(future.done, timeout_s=20.0)
        steps, unknown = future.result().results
        assert not steps.successful and 'read-only' in steps.reason, steps
        assert not unknown.successful                     # an undeclared parameter, refused too
        assert world.get_parameter('steps').value == 60 and world.steps == 60
    finally:
        executor.shutdown()
        for n in (world, user):
            n.destroy_node()


def test_the_world_mode_is_one_of_its_values(context):
    from sim_world.world_ros import MODES, WorldNode
    assert MODES == ('lockstep', 'rate')
    with pytest.raises(ValueError, match=r"^mode: expected one of 'lockstep', 'rate', got 'fast'$"):
        WorldNode(context=context, parameter_overrides=[Parameter('mode', value='fast')])


#: Topics rcl itself creates on every node, with rclpy's default profiles.
RCL_TOPICS = {'/parameter_events', '/rosout'}


def test_every_endpoint_of_every_team_node_uses_its_topics_profile(context, tmp_path):
    # a subscriber asking transient_local does not match a volatile publisher: one table must hold
    from mtt_msgs_py import qos
    nodes = _team_nodes(context, tmp_path)
    try:
        seen, wrong = 0, []
        for node in nodes:
            for ep in list(node.publishers) + list(node.subscriptions):
                topic = getattr(ep, 'topic_name', None) or ep.topic
                if topic in RCL_TOPICS:
                    continue
                want, got = qos.qos_for_topic(topic), ep.qos_profile
                if want is qos.TGC and node.get_name() == 'recorder':
                    want = qos.LOCKSTEP            # a recording takes the live T-GCs, not a replayed history
                if (got.reliability, got.durability, got.history, got.depth) != \
                        (want.reliability, want.durability, want.history, want.depth):
                    wrong.append((node.get_fully_qualified_name(), topic, got.durability.name, got.depth))
                seen += 1
        assert wrong == [] and seen > 20, (wrong, seen)
    finally:
        for node in nodes:
            node.destroy_node()


def test_a_tracker_has_no_parameter_services_and_the_other_nodes_keep_theirs(context, tmp_path):
    # 30 trackers' services would be 30 x 14 endpoints every participant of the team discovers
    import time

    import rclpy
    nodes = _team_nodes(context, tmp_path)
    observer = rclpy.create_node('observer', context=context)
    try:
        def services(node):
            return {name for name, _ in observer.get_service_names_and_types_by_node(node.get_name(),
                                                                                      node.get_namespace())}
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not all(services(n) for n in nodes[1:]):
            time.sleep(0.1)
        tracker, *others = nodes
        assert services(tracker) == set()
        assert not tracker.has_parameter('start_type_description_service') or \
            tracker.get_parameter('start_type_description_service').value is False
        for node in others:
            name = node.get_fully_qualified_name()
            assert {f'{name}/set_parameters', f'{name}/get_parameters', f'{name}/get_type_description'} <= services(node)
    finally:
        observer.destroy_node()
        for node in nodes:
            node.destroy_node()
