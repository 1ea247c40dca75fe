"""SliceSpinner: slices end on time whether the executor is busy or idle."""

import random
import time

import pytest

pytestmark = pytest.mark.dds   # the nodes start DDS participants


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

    from mtt_runtime.spinning import SliceSpinner, make_executor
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
    per_slice = []
    for _ in range(5):
        before = got[0]
        spinner.spin_slice()              # returns at all: the queue never empties
        per_slice.append(got[0] - before)
    assert sum(per_slice) > 0, per_slice  # it was busy while every slice came back
    executor.shutdown()
    node.destroy_node()


def test_no_slice_is_shorter_than_its_length_while_the_queue_is_backlogged(context):
    # A backlog longer than a slice (callbacks that publish more work) must neither multiply the
    # slices (a timer reset per slice doubles them on every pass through the queue, growing the
    # queue without bound) nor starve the subscription: every message is delivered.
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from mtt_runtime.spinning import SliceSpinner, make_executor
    node = rclpy.create_node('backlog', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pub = node.create_publisher(Header, '/backlog', qos)
    got = [0]
    total = 2000

    def work(msg):
        got[0] += 1
        time.sleep(0.002)                        # 20 messages: 40 ms of work, most of a slice
        if got[0] % 20 == 0 and got[0] + 100 <= total:
            for _ in range(20):
                pub.publish(Header())

    node.create_subscription(Header, '/backlog', work, qos)
    spinner = SliceSpinner(executor, node, 0.05)
    for _ in range(100):
        pub.publish(Header())
    t0 = time.monotonic()
    stalled = 0                                  # slices in a row that delivered nothing
    while got[0] < total:
        before = got[0]
        spinner.spin_slice()
        stalled = 0 if got[0] > before else stalled + 1
        assert stalled < 100, f'starved: {got[0]} of {total} delivered'
    elapsed = time.monotonic() - t0
    assert spinner.slices * spinner.slice_s <= elapsed + spinner.slice_s, (spinner.slices, elapsed)
    executor.shutdown()
    node.destroy_node()


def test_spin_until_honours_done_and_timeout(context):
    import rclpy

    from mtt_runtime.spinning import SliceSpinner, make_executor
    node = rclpy.create_node('idle', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    spinner = SliceSpinner(executor, node, 0.05)
    t0 = time.monotonic()
    assert spinner.spin_until(lambda: False, timeout_s=0.3) is False
    assert time.monotonic() - t0 >= 0.3
    # every slice lasts at least slice_s and the deadline is checked before each: one slice past it at most
    assert spinner.slices <= round(0.3 / 0.05) + 1, spinner.slices
    t0 = time.monotonic()
    assert spinner.spin_until(lambda: time.monotonic() - t0 > 0.2) is True
    with pytest.raises(ValueError, match='slice_s'):
        SliceSpinner(executor, node, 0.0)
    executor.shutdown()
    node.destroy_node()


def test_a_slice_lasts_about_its_length_and_the_node_must_be_spun(context):
    import rclpy

    from mtt_runtime.spinning import SliceSpinner, make_executor
    node = rclpy.create_node('paced', context=context)
    other = rclpy.create_node('not_spun', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    with pytest.raises(ValueError, match='not spun'):
        SliceSpinner(executor, other, 0.05)
    spinner = SliceSpinner(executor, node, 0.2)
    spinner.spin_slice()
    time.sleep(0.3)               # longer than a slice: the timer must restart with the slice
    deadlines = []
    arm = spinner._ender.arm
    spinner._ender.arm = lambda future, deadline: (deadlines.append(deadline), arm(future, deadline))
    t0 = time.monotonic()
    spinner.spin_slice()
    t1 = time.monotonic()
    [deadline] = deadlines
    assert t0 + 0.2 <= deadline <= t1    # armed for a whole slice from its start, and ended after it
    spinner.close()
    spinner.close()               # idempotent
    executor.shutdown()
    node.destroy_node()
    other.destroy_node()


_BUSY_NODE = '''
import sys, time
import rclpy.node
from mtt_runtime.node_main import run_node

class Busy(rclpy.node.Node):
    def __init__(self):
        super().__init__('busy')
        self.create_timer(0.01, self.work)
        print('ready', flush=True)

    def work(self):
        end = time.monotonic() + 0.05      # Python work inside a callback most of the time
        while time.monotonic() < end:
            pass

sys.exit(run_node(Busy, 'busy'))
'''


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM', 'SIGINT twice'])
def test_a_signal_stops_a_node_in_order_not_inside_a_callback(sig, tmp_path):
    # rclpy's own handler raises KeyboardInterrupt inside whichever callback is running, which
    # the EventsExecutor logs as FATAL; StopSignal ends the spin between slices instead
    import os
    import signal
    import subprocess
    import sys
    script = tmp_path / 'busy.py'
    script.write_text(_BUSY_NODE)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)))
    for _ in range(3):
        proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                env=env)
        try:
            assert proc.stdout.readline().strip() == b'ready'
            time.sleep(0.5)
            for name in sig.split()[0:1] * (2 if sig.endswith('twice') else 1):
                proc.send_signal(getattr(signal, name))   # twice: the terminal's and the orchestrator's
            _, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
        text = err.decode(errors='replace')
        assert proc.returncode == 0, text
        assert 'FATAL' not in text and 'Traceback' not in text and 'Exception in' not in text, text


def test_a_node_stuck_in_a_callback_yields_to_sigterm_after_sigint(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    script = tmp_path / 'stuck.py'
    script.write_text(_BUSY_NODE.replace('0.05', '600.0'))      # one callback that never ends
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        assert proc.stdout.readline().strip() == b'ready'
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)        # only a request: the callback goes on
        time.sleep(1.0)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)       # the orchestrator's escalation
        proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0


def test_slices_reuse_one_helper_thread_until_closed(context):
    import gc
    import threading

    import rclpy

    from mtt_runtime.spinning import SliceSpinner, make_executor

    def enders():
        return [t for t in threading.enumerate() if t.name == 'slice-ender']

    node = rclpy.create_node('reused', context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    before = len(enders())
    spinner = SliceSpinner(executor, node, 0.02)
    t0 = time.monotonic()
    threads = set()
    for _ in range(10):
        spinner.spin_slice()
        threads.add(spinner._ender._thread)
    took = time.monotonic() - t0
    assert len(enders()) == before + 1     # one thread for every slice, not one per slice
    assert len(threads) == 1 and threads <= set(enders())
    assert took >= 10 * 0.02               # and each slice still lasted its length
    spinner.close()
    assert len(enders()) == before         # closing stops it
    spinner.spin_slice()                   # and a later slice starts a new one
    assert len(enders()) == before + 1
    del spinner                            # dropped without close(): its thread ends too
    gc.collect()
    deadline = time.monotonic() + 2.0
    while len(enders()) > before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(enders()) == before
    executor.shutdown()
    node.destroy_node()


def test_missing_readers_wants_every_named_reader_not_just_a_count(context):
    # a recorder's subscription must not stand in for a missing neighbour's
    import rclpy
    from std_msgs.msg import Header

    from mtt_msgs_py import qos
    from mtt_runtime.spinning import SliceSpinner, make_executor
    from mtt_runtime.ready_barrier import missing_readers
    writer = rclpy.create_node('writer', context=context)
    recorder = rclpy.create_node('recorder', context=context)
    executor = make_executor(context=context)
    for n in (writer, recorder):
        executor.add_node(n)
    spinner = SliceSpinner(executor, writer, 0.05)
    pub = writer.create_publisher(Header, '/robot_0/x', qos.LOCKSTEP)
    assert missing_readers(writer, pub, []) == []
    recorder.create_subscription(Header, '/robot_0/x', lambda m: None, qos.LOCKSTEP)
    assert spinner.spin_until(lambda: pub.get_subscription_count() >= 1, timeout_s=10.0)
    spinner.spin_until(lambda: False, timeout_s=0.5)
    assert missing_readers(writer, pub, ['/recorder']) == []
    assert missing_readers(writer, pub, ['/robot_1/tracker']) == ['/robot_1/tracker']   # the count alone is 1
    assert missing_readers(writer, pub, ['/robot_1/tracker', '/recorder']) == ['/robot_1/tracker']
    tracker = rclpy.create_node('tracker', namespace='/robot_1', context=context)
    executor.add_node(tracker)
    tracker.create_subscription(Header, '/robot_0/x', lambda m: None, qos.LOCKSTEP)
    assert spinner.spin_until(lambda: not missing_readers(writer, pub, ['/robot_1/tracker', '/recorder']),
                              timeout_s=10.0)
    assert missing_readers(writer, pub, ['/robot_1/tracker', '/recorder', '/world']) == ['/world']
    spinner.close()
    executor.shutdown()
    for n in (writer, recorder, tracker):
        n.destroy_node()


def test_an_expected_reader_the_writer_cannot_serve_is_reported_not_counted(context):
    # a matched echo must not stand in for an expected reader that asks for more than the
    # writer offers (transient_local from a volatile writer: it would never get a sample)
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from mtt_msgs_py import qos
    from mtt_runtime.spinning import SliceSpinner, make_executor
    from mtt_runtime.ready_barrier import missing_readers
    writer = rclpy.create_node('writer', context=context)
    echo = rclpy.create_node('echo', context=context)
    tracker = rclpy.create_node('tracker', namespace='/robot_1', context=context)
    executor = make_executor(context=context)
    for n in (writer, echo, tracker):
        executor.add_node(n)
    spinner = SliceSpinner(executor, writer, 0.05)
    pub = writer.create_publisher(Header, '/robot_0/x', qos.LOCKSTEP)
    echo.create_subscription(Header, '/robot_0/x', lambda m: None, qos.LOCKSTEP)
    latched = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    tracker.create_subscription(Header, '/robot_0/x', lambda m: None, latched)
    assert spinner.spin_until(lambda: len(writer.get_subscriptions_info_by_topic('/robot_0/x')) == 2
                              and pub.get_subscription_count() >= 1, timeout_s=10.0)
    spinner.spin_until(lambda: False, timeout_s=0.5)
    assert pub.get_subscription_count() == 1                       # the echo only
    assert missing_readers(writer, pub, ['/robot_1/tracker']) == ['/robot_1/tracker (incompatible QoS)']
    assert missing_readers(writer, pub, ['/echo']) == []
    spinner.close()
    executor.shutdown()
    for n in (writer, echo, tracker):
        n.destroy_node()


def test_serves_follows_the_request_offered_rules():
    from rclpy.qos import DurabilityPolicy as D
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy as R

    from mtt_runtime.ready_barrier import serves

    def p(r, d):
        return QoSProfile(depth=1, reliability=r, durability=d)
    assert serves(p(R.RELIABLE, D.TRANSIENT_LOCAL), p(R.BEST_EFFORT, D.VOLATILE))
    assert serves(p(R.RELIABLE, D.VOLATILE), p(R.RELIABLE, D.VOLATILE))
    assert not serves(p(R.BEST_EFFORT, D.VOLATILE), p(R.RELIABLE, D.VOLATILE))
    assert not serves(p(R.RELIABLE, D.VOLATILE), p(R.RELIABLE, D.TRANSIENT_LOCAL))


def test_the_barrier_log_names_only_items_missing_for_longer_than_the_grace(monkeypatch):
    from mtt_runtime import log_throttle, ready_barrier

    now = [0.0]
    monkeypatch.setattr(ready_barrier.time, 'monotonic', lambda: now[0])
    monkeypatch.setattr(log_throttle.time, 'monotonic', lambda: now[0])
    lines = []

    class FakeNode:
        throttle = log_throttle.Throttle(period_s=0.0)

        def get_logger(self):
            class L:
                info = staticmethod(lines.append)
            return L()

    log = ready_barrier.BarrierLog(FakeNode(), after_s=10.0)
    log(['/robot_0/tgc: /robot_1/tracker', '/team/ready: /world'])
    now[0] = 8.0
    log(['/robot_0/tgc: /robot_1/tracker', '/robot_0/done: /world'])    # a new item at 8 s
    assert lines == []
    now[0] = 12.0
    log(['/robot_0/tgc: /robot_1/tracker', '/robot_0/done: /world'])
    assert lines == ['ready barrier: waiting for /robot_0/tgc: /robot_1/tracker']
    now[0] = 30.0
    log([])                                                              # all there: nothing more
    log(['/robot_0/tgc: /robot_1/tracker'])                              # back again: its clock restarts
    assert len(lines) == 1


def _spin(context, nodes, slice_s=0.05):
    from mtt_runtime.spinning import SliceSpinner, make_executor
    executor = make_executor(context=context)
    for n in nodes:
        executor.add_node(n)
    return executor, SliceSpinner(executor, nodes[0], slice_s)


def test_a_ready_barrier_announces_once_ready_repeats_until_the_run_starts_and_is_heard(context):
    import rclpy
    from std_msgs.msg import Header

    from mtt_msgs_py import qos, topics
    from mtt_runtime.ready_barrier import REANNOUNCE_S, ReadyBarrier
    node = rclpy.create_node('tracker', namespace='/robot_0', context=context)
    world = rclpy.create_node('world', context=context)
    listener = rclpy.create_node('listener', context=context)
    heard = []
    listener.create_subscription(Header, topics.TEAM_READY, lambda m: heard.append((time.monotonic(), m.frame_id)),
                                 qos.TEAM_READY)
    pub = node.create_publisher(Header, '/robot_0/done', qos.LOCKSTEP)
    started = [False]
    barrier = ReadyBarrier(node, outputs=[(pub, ['/world'])], started=lambda: started[0])
    hears = ReadyBarrier(world, announce=False, wait_for_nodes={'/robot_0/tracker'})
    executor, spinner = _spin(context, [node, world, listener])
    try:
        spinner.spin_until(lambda: False, timeout_s=1.0)
        assert barrier.waiting() == ['/robot_0/done: /world'] and not barrier.passed
        assert barrier.announcements == 0 and heard == []
        assert hears.waiting() == ['/team/ready: /robot_0/tracker'] and not hears.passed
        world.create_subscription(Header, '/robot_0/done', lambda m: None, qos.LOCKSTEP)
        assert spinner.spin_until(lambda: barrier.passed and hears.passed, timeout_s=20.0)
        assert hears.announced == {'/robot_0/tracker'} and hears.waiting() == []
        assert spinner.spin_until(lambda: len(heard) >= 3, timeout_s=10.0)   # repeated while not started
        assert {name for _, name in heard} == {'/robot_0/tracker'}
        gaps = [b[0] - a[0] for a, b in zip(heard, heard[1:])]
        assert min(gaps) > REANNOUNCE_S - 0.1, gaps
        started[0] = True
        spinner.spin_until(lambda: False, timeout_s=0.3)
        count = barrier.announcements
        spinner.spin_until(lambda: False, timeout_s=1.5)
        assert barrier.announcements == count        # the run started: no more announcements
    finally:
        executor.shutdown()
        for n in (node, world, listener):
            n.destroy_node()


def test_a_ready_barrier_reports_its_stages_in_order(context):
    import rclpy
    from std_msgs.msg import Header

    from mtt_msgs_py import qos
    from mtt_runtime.ready_barrier import ReadyBarrier
    node = rclpy.create_node('world', context=context)
    other = rclpy.create_node('other', context=context)
    pub = node.create_publisher(Header, '/x', qos.LOCKSTEP)
    sub = node.create_subscription(Header, '/y', lambda m: None, qos.LOCKSTEP)
    needs = [['the configuration']]
    barrier = ReadyBarrier(node, outputs=lambda: [(pub, ['/other'])], inputs=[sub], announce=False,
                           wait_for_nodes={'/a', '/b'}, needs=lambda: needs[0])
    executor, spinner = _spin(context, [node, other])
    try:
        assert barrier.waiting() == ['the configuration']
        needs[0] = []
        assert barrier.waiting() == ['/team/ready: /a, /b']
        barrier.announced.update({'/a', '/b'})
        assert barrier.waiting() == ['/y: its publisher']
        other.create_publisher(Header, '/y', qos.LOCKSTEP)
        assert spinner.spin_until(lambda: sub.get_publisher_count() >= 1, timeout_s=20.0)
        assert barrier.waiting() == ['/x: /other']
        assert not barrier.passed
        other.create_subscription(Header, '/x', lambda m: None, qos.LOCKSTEP)
        assert spinner.spin_until(lambda: barrier.passed, timeout_s=20.0)
        assert barrier.announcements == 0                      # announce=False
    finally:
        executor.shutdown()
        for n in (node, other):
            n.destroy_node()
    with pytest.raises(ValueError, match='period_s'):
        ReadyBarrier(object(), period_s=0.0)


def test_declared_parameters_are_read_only_and_an_enum_names_its_values(context):
    import dataclasses

    import rclpy
    from rclpy.parameter import Parameter

    from mtt_runtime.node_params import declare, declare_dataclass

    @dataclasses.dataclass(frozen=True)
    class Params:
        """Test parameters.

        Attributes
        ----------
        gain : float
            A gain.
        """
        gain: float = 2.0

    node = rclpy.create_node('params', context=context,
                             parameter_overrides=[Parameter('mode', value='rate'), Parameter('bad', value='x')])
    try:
        assert declare(node, 'mode', 'lockstep', 'stepping', choices=('lockstep', 'rate')) == 'rate'
        with pytest.raises(ValueError, match=r"^bad: expected one of 'lockstep', 'rate', got 'x'$"):
            declare(node, 'bad', 'lockstep', 'stepping', choices=('lockstep', 'rate'))
        assert declare(node, 'n', 5, 'count', integer_range=(1, 9)) == 5
        assert declare(node, 'live', 1.0, 'read while running', read_only=False) == 1.0
        assert declare_dataclass(node, Params, 'p') == Params()
        for name, value in (('mode', 'lockstep'), ('n', 6), ('p.gain', 3.0)):
            assert node.describe_parameter(name).read_only
            [result] = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and 'read-only' in result.reason, (name, result)
        assert [node.get_parameter(p).value for p in ('mode', 'n', 'p.gain')] == ['rate', 5, 2.0]
        [result] = node.set_parameters([Parameter('live', value=4.0)])
        assert result.successful and node.get_parameter('live').value == 4.0
    finally:
        node.destroy_node()


def test_shut_down_node_destroys_the_entities_while_the_context_is_alive(context):
    # The EventsExecutor holds what it serves in use: destroy_node alone only marks the node's
    # subscriptions, which then die when the executor lets go (at its garbage collection, after
    # rclpy.shutdown in a node's main, where deleting a Fast DDS reader can hang).
    from rclpy.node import Node
    from std_msgs.msg import String

    from mtt_runtime.node_main import shut_down_node
    from mtt_runtime.spinning import SliceSpinner, make_executor

    def served_node(name):
        node = Node(name, context=context)
        sub = node.create_subscription(String, '/shutdown_probe', lambda msg: None, 10)
        executor = make_executor(context=context)
        executor.add_node(node)
        spinner = SliceSpinner(executor, node, 0.05)
        spinner.spin_slice()               # the executor takes the subscription in use
        assert sub.handle.pointer != 0
        return node, sub, executor, spinner

    node, sub, executor, spinner = served_node('naive_order')
    node.destroy_node()
    assert sub.handle.pointer != 0         # still alive: the executor holds it
    executor.shutdown()
    spinner.close()
    assert sub.handle.pointer == 0

    closed = []
    node, sub, executor, spinner = served_node('shut_down_node')
    node.close = lambda: closed.append(sub.handle.pointer != 0)
    shut_down_node(node, executor, spinner)
    assert closed == [True]                # close() ran first, with the node intact
    assert sub.handle.pointer == 0         # destroyed now, before any context shutdown
    assert context.ok()
    assert not spinner._ender              # and the spinner's helper thread is stopped


_TEARDOWN = '''
import sys, time
from mtt_runtime.node_main import shut_down_node

class Node:
    def close(self):
        print('closed', flush=True)

    def destroy_node(self):
        if sys.argv[1] == 'hang':
            hang_in_the_middleware()

def hang_in_the_middleware():
    time.sleep(60)

shut_down_node(Node(), None, None, limit_s=1.0)
print('torn down', flush=True)
sys.exit(0)
'''


@pytest.mark.parametrize('mode', ['hang', 'quick'])
def test_a_teardown_that_hangs_ends_the_process_with_its_stacks(tmp_path, mode):
    import subprocess
    import sys
    script = tmp_path / 'teardown.py'
    script.write_text(_TEARDOWN)
    res = subprocess.run([sys.executable, str(script), mode], capture_output=True, text=True, timeout=50)
    assert res.stdout.startswith('closed')             # close() ran before the watchdog was armed
    if mode == 'quick':
        assert res.returncode == 0 and 'torn down' in res.stdout, res.stderr
        return
    assert res.returncode == 1 and 'torn down' not in res.stdout   # the limit ended it, not the hang's end
    assert 'Timeout' in res.stderr and 'hang_in_the_middleware' in res.stderr, res.stderr
