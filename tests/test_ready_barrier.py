"""The ready barrier: a tracker announces itself only once every reader of its outputs is matched.

Lockstep topics are reliable and volatile, so a sample published before a reader matched is
lost for that reader; with T-GC packets that is a round waiting for its timeout.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from rclpy.parameter import Parameter

from mtt_msgs_py import convert, qos, topics
from mtt_msgs_py.types import Configuration


@contextlib.contextmanager
def spun(context, nodes):
    """A SliceSpinner over ``nodes`` on one executor; every node is destroyed afterwards."""
    from mtt_runtime.spinning import SliceSpinner, make_executor
    executor = make_executor(context=context)
    for n in nodes:
        executor.add_node(n)
    spinner = SliceSpinner(executor, nodes[-1], 0.05)
    try:
        yield spinner
    finally:
        spinner.close()
        executor.shutdown()
        for n in nodes:
            n.destroy_node()


def test_a_tracker_waits_for_its_neighbour_even_when_the_recorder_is_matched(context):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray, Header

    from tracker_node.tracker_ros import TrackerNode

    def sub(node, msg_type, topic, profile=qos.LOCKSTEP):
        node.create_subscription(msg_type, topic, lambda m: None, profile)

    # no recorder expected, but one is there: its subscription to robot 0's T-GCs makes the
    # matched count equal to the number of neighbours
    tracker = TrackerNode(context=context, namespace='/robot_0',
                          parameter_overrides=[Parameter('n_robots', value=2)])
    base = rclpy.create_node('base_station', context=context)
    world = rclpy.create_node('world', context=context)
    recorder = rclpy.create_node('recorder', context=context)
    neighbour = rclpy.create_node('tracker', namespace='/robot_1', context=context)
    with spun(context, [tracker, base, world, recorder, neighbour]) as spinner:
        adj = np.array([[False, True], [True, False]])
        config_pub = base.create_publisher(Float64MultiArray, topics.CONFIGURATION, qos.LATCHED)
        config_pub.publish(convert.configuration_to_msg(Configuration(0, 0, adj, np.full((2, 2), 0.5))))
        sub(base, Float64MultiArray, topics.estimate_topic(0))
        sub(base, DiagnosticArray, topics.DIAGNOSTICS)
        world.create_publisher(Float64MultiArray, topics.measurements_topic(0), qos.LOCKSTEP)
        sub(world, Float64MultiArray, topics.estimate_topic(0))
        sub(world, Header, topics.done_topic(0))
        for topic, msg_type in ((topics.tgc_topic(0), Float64MultiArray), (topics.estimate_topic(0), Float64MultiArray),
                                (topics.done_topic(0), Header), (topics.DIAGNOSTICS, DiagnosticArray)):
            sub(recorder, msg_type, topic)
        neighbour.create_publisher(Float64MultiArray, topics.tgc_topic(1), qos.TGC)

        # everything but the neighbour's subscription to robot 0's T-GCs
        assert spinner.spin_until(lambda: tracker.pub_tgc.get_subscription_count() >= 1
                                  and tracker.pub_done.get_subscription_count() >= 2
                                  and 1 in tracker.neighbour_subs
                                  and tracker.neighbour_subs[1].get_publisher_count() >= 1, timeout_s=20.0)
        spinner.spin_until(lambda: False, timeout_s=1.0)
        assert tracker.barrier.waiting() == ['/robot_0/tgc: /robot_1/tracker']

        sub(neighbour, Float64MultiArray, topics.tgc_topic(0), qos.TGC)
        assert spinner.spin_until(lambda: tracker.barrier.passed, timeout_s=20.0)


def test_the_world_waits_for_each_trackers_scan_reader_even_when_another_reader_is_matched(context):
    import rclpy
    from geometry_msgs.msg import PoseArray
    from std_msgs.msg import Float64MultiArray

    from sim_world.world_ros import WorldNode

    world = WorldNode(context=context, parameter_overrides=[Parameter('n_robots', value=1)])
    base = rclpy.create_node('base_station', context=context)
    echo = rclpy.create_node('echo', context=context)           # e.g. a `ros2 topic echo`
    tracker = rclpy.create_node('tracker', namespace='/robot_0', context=context)
    with spun(context, [world, base, echo, tracker]) as spinner:
        world.barrier.announced.update(world.barrier.wait_for_nodes)   # the announcements are not under test
        base.create_subscription(PoseArray, topics.ROBOT_POSES, lambda m: None, qos.LOCKSTEP)
        echo.create_subscription(Float64MultiArray, topics.measurements_topic(0), lambda m: None, qos.LOCKSTEP)
        assert spinner.spin_until(lambda: world.pub_meas[0].get_subscription_count() >= 1
                                  and world.pub_poses.get_subscription_count() >= 1, timeout_s=20.0)
        spinner.spin_until(lambda: False, timeout_s=1.0)
        assert world.barrier.waiting() and not world.barrier.passed
        tracker.create_subscription(Float64MultiArray, topics.measurements_topic(0), lambda m: None, qos.LOCKSTEP)
        assert spinner.spin_until(lambda: world.barrier.passed, timeout_s=20.0)


@pytest.mark.parametrize('world_node', ['/world', '/sim/world'])
def test_the_reader_names_come_from_parameters(context, world_node):
    # a world started under another name or namespace: the trackers are told its name
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray, Header

    from tracker_node.tracker_ros import TrackerNode

    tracker = TrackerNode(context=context, namespace='/robot_0',
                          parameter_overrides=[Parameter('n_robots', value=1), Parameter('world_node', value=world_node)])
    base = rclpy.create_node('base_station', context=context)
    world = rclpy.create_node('world', namespace='/sim', context=context)
    with spun(context, [tracker, base, world]) as spinner:
        config_pub = base.create_publisher(Float64MultiArray, topics.CONFIGURATION, qos.LATCHED)
        config_pub.publish(convert.configuration_to_msg(Configuration(0, 0, np.zeros((1, 1), bool), np.ones((1, 1)))))
        for node, msg_type, topic in ((base, Float64MultiArray, topics.estimate_topic(0)),
                                      (base, DiagnosticArray, topics.DIAGNOSTICS),
                                      (world, Float64MultiArray, topics.estimate_topic(0)),
                                      (world, Header, topics.done_topic(0))):
            node.create_subscription(msg_type, topic, lambda m: None, qos.LOCKSTEP)
        world.create_publisher(Float64MultiArray, topics.measurements_topic(0), qos.LOCKSTEP)
        if world_node == '/sim/world':
            assert spinner.spin_until(lambda: tracker.barrier.passed, timeout_s=20.0)
        else:
            assert spinner.spin_until(lambda: tracker.pub_done.get_subscription_count() >= 1, timeout_s=20.0)
            spinner.spin_until(lambda: False, timeout_s=0.5)
            assert tracker.barrier.waiting() == ['/robot_0/estimate: /world', '/robot_0/done: /world']


def test_the_barrier_log_delay_is_a_node_parameter_and_a_team_run_setting(context, tmp_path):
    from mtt_bringup.orchestration import TeamRun, write_files
    from mtt_bringup.scenario import load_scenario
    from tracker_node.tracker_ros import TrackerNode

    tracker = TrackerNode(context=context, namespace='/robot_0',
                          parameter_overrides=[Parameter('n_robots', value=1), Parameter('barrier_log_after_s', value=0.5)])
    try:
        assert tracker.get_parameter('barrier_log_after_s').value == 0.5
        assert tracker.barrier._log.after_s == 0.5
    finally:
        tracker.destroy_node()
    with pytest.raises(ValueError, match='barrier_log_after_s'):
        TrackerNode(context=context, namespace='/robot_1',
                    parameter_overrides=[Parameter('n_robots', value=2), Parameter('barrier_log_after_s', value=-1.0)])
    sc = load_scenario(None)
    with pytest.raises(ValueError, match='barrier_log_after_s: expected a time in'):
        TeamRun(scenario=sc, robots=2, steps=1, barrier_log_after_s=0.0)
    import yaml
    params = yaml.safe_load(write_files(TeamRun(scenario=sc, robots=2, steps=1, out_dir=tmp_path, record=tmp_path / 'r.mcap',
                                                barrier_log_after_s=3.0)).read_text())
    assert {name: p['ros__parameters']['barrier_log_after_s'] for name, p in params.items()} == \
        {'/world': 3.0, '/base_station': 3.0, '/**/tracker': 3.0, '/recorder': 3.0}
    default = yaml.safe_load(write_files(TeamRun(scenario=sc, robots=2, steps=1, out_dir=tmp_path / 'd')).read_text())
    assert not any('barrier_log_after_s' in p['ros__parameters'] for p in default.values())
