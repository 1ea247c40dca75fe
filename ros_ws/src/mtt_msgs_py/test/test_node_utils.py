"""SliceSpinner: slices end on time whether the executor is busy or idle."""

import random
import time

import pytest


@pytest.fixture
def context(monkeypatch):
    import rclpy
    from rclpy.context import Context
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = Context()
    rclpy.init(context=ctx, domain_id=random.SystemRandom().randint(1, 101))
    yield ctx
    rclpy.shutdown(context=ctx)


def test_slices_return_while_the_executor_is_flooded(context):
    import rclpy
    from std_msgs.msg import Header

    from mtt_msgs_py.node_utils import SliceSpinner, make_executor
    node = rclpy.create_node('flood', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    pub = node.create_publisher(Header, '/flood', 10)
    got = [0]

    def echo(msg):                 # every message publishes the next: never idle
        got[0] += 1
        pub.publish(msg)

    node.create_subscription(Header, '/flood', echo, 10)
    spinner = SliceSpinner(executor, node, 0.05)
    start = time.monotonic()
    while got[0] == 0 and time.monotonic() - start < 5.0:
        pub.publish(Header())
        spinner.spin_slice()
    assert got[0] > 0
    before = got[0]
    t0 = time.monotonic()
    for _ in range(5):
        spinner.spin_slice()
    took = time.monotonic() - t0
    assert got[0] - before > 50           # it really was busy
    assert took < 5 * 0.05 + 1.0          # ...and still came back every slice
    executor.shutdown()
    node.destroy_node()


def test_spin_until_honours_done_and_timeout(context):
    import rclpy

    from mtt_msgs_py.node_utils import SliceSpinner, make_executor
    node = rclpy.create_node('idle', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    spinner = SliceSpinner(executor, node, 0.05)
    t0 = time.monotonic()
    assert spinner.spin_until(lambda: False, timeout_s=0.3) is False
    assert 0.3 <= time.monotonic() - t0 < 1.5
    t0 = time.monotonic()
    assert spinner.spin_until(lambda: time.monotonic() - t0 > 0.2) is True
    with pytest.raises(ValueError, match='slice_s'):
        SliceSpinner(executor, node, 0.0)
    executor.shutdown()
    node.destroy_node()


def test_a_slice_lasts_about_its_length_and_the_node_must_be_spun(context):
    import rclpy

    from mtt_msgs_py.node_utils import SliceSpinner, make_executor
    node = rclpy.create_node('paced', context=context)
    other = rclpy.create_node('not_spun', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    with pytest.raises(ValueError, match='not spun'):
        SliceSpinner(executor, other, 0.05)
    spinner = SliceSpinner(executor, node, 0.2)
    spinner.spin_slice()
    time.sleep(0.3)               # longer than a slice: the timer must restart with the slice
    t0 = time.monotonic()
    spinner.spin_slice()
    assert 0.15 <= time.monotonic() - t0 < 0.6
    spinner.close()
    spinner.close()               # idempotent
    executor.shutdown()
    node.destroy_node()
    other.destroy_node()
