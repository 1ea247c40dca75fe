"""MCAP recorder: files read back by mcap_ros2 (embedded schemas), rosbags and rclpy."""

import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader

from mtt_msgs_py import convert as cv
from mtt_recorder import mcap_recorder as mr
from mtt_msgs_py import qos, topics
from mtt_recorder.recorder_ros import message_class

pytestmark = pytest.mark.dds   # the nodes start DDS participants

PYTHON = sys.executable


def test_dependencies_match_hand_listed_truth():
    d = mr.DefinitionSource()
    assert d.dependencies('geometry_msgs/msg/PoseArray') == [
        'std_msgs/msg/Header', 'builtin_interfaces/msg/Time', 'geometry_msgs/msg/Pose',
        'geometry_msgs/msg/Point', 'geometry_msgs/msg/Quaternion']
    assert d.dependencies('std_msgs/Float64MultiArray') == [
        'std_msgs/msg/MultiArrayLayout', 'std_msgs/msg/MultiArrayDimension']
    assert d.dependencies('std_msgs/msg/String') == []
    full = d.full_definition('diagnostic_msgs/msg/DiagnosticArray')
    assert full.count('=' * 80 + '\nMSG: ') == 4  # Header, Time, DiagnosticStatus, KeyValue, once each
    assert 'MSG: diagnostic_msgs/msg/KeyValue\n' in full
    assert d.starts_with_time('geometry_msgs/msg/PoseStamped')
    assert not d.starts_with_time('visualization_msgs/msg/MarkerArray')
    with pytest.raises(mr.RecorderError):
        d.msg_text('std_msgs/msg/NoSuchType')


@pytest.mark.parametrize('msg', [cv.done_to_msg('robot_1', 7, period_ns=3), cv.clock_msg(2 ** 31 - 5),
                                 cv.robot_poses_to_msg(12, np.zeros((2, 3)), period_ns=333_333_333)],
                         ids=['header', 'clock', 'posearray'])
def test_header_stamp_from_cdr(msg):
    stamp = msg.clock if hasattr(msg, 'clock') else (msg.stamp if hasattr(msg, 'stamp') else msg.header.stamp)
    assert mr.header_stamp_ns(serialize_message(msg)) == cv.time_to_ns(stamp)
    assert mr.header_stamp_ns(b'\x00\x01\x00') is None


def _messages_by_topic(written):
    return {t: msgs for t, msgs in written.items() if t != 'summary'}


def test_every_type_reads_back_with_three_readers(synthetic_run):
    path, written = synthetic_run
    expected = {t: len(m) for t, m in _messages_by_topic(written).items()}
    assert len(expected) == len(topics.all_topics(4)) - 1  # all but /recorder/ready

    # mcap_ros2: dynamic decoding from the embedded schema (what Foxglove does).
    got, first = {}, {}
    for m in read_ros2_messages(str(path)):
        got[m.channel.topic] = got.get(m.channel.topic, 0) + 1
        first.setdefault(m.channel.topic, m)
        assert m.schema.encoding == 'ros2msg' and m.channel.message_encoding == 'cdr'
    assert got == expected
    pa = first[topics.ROBOT_POSES].ros_msg
    assert pa.poses[1].position.x == written[topics.ROBOT_POSES][0].poses[1].position.x
    arr = first[topics.tgc_topic(0)].ros_msg
    assert list(arr.data) == list(written[topics.tgc_topic(0)][0].data)
    assert first[topics.tgc_topic(0)].log_time_ns == 0

    # rosbags (reads the .mcap file directly), with QoS metadata parsed.
    got = {}
    with AnyReader([path]) as reader:
        for conn in reader.connections:
            assert conn.msgtype == topics.topic_type(conn.topic)
            if conn.topic == topics.CONFIGURATION:
                assert conn.ext.offered_qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'
        for conn, t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            got[conn.topic] = got.get(conn.topic, 0) + 1
    assert got == expected

    # rclpy: every stored message deserialises to one equal to what was written (CDR padding
    # bytes are not deterministic, so messages are compared, not bytes).
    with open(path, 'rb') as f:
        seen = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            i = seen.get(channel.topic, 0)
            seen[channel.topic] = i + 1
            original = written[channel.topic][i]
            cls = message_class(schema.name)
            decoded = deserialize_message(message.data, cls)
            # float32 fields (marker colours) are rounded by serialisation: compare to the
            # original as a subscriber would see it.
            assert decoded == deserialize_message(serialize_message(original), cls), channel.topic
    assert seen == expected


def test_log_time_is_sim_time_and_qos_metadata(synthetic_run):
    path, written = synthetic_run
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for ch in summary.channels.values():
            profiles = yaml.safe_load(ch.metadata['offered_qos_profiles'])
            assert profiles == [qos.to_rosbag2_dict(qos.qos_for_topic(ch.topic))]
        times = {}
        for _, channel, message in reader.iter_messages():
            times.setdefault(channel.topic, []).append(message.log_time)
    assert times[topics.CLOCK] == [k * cv.STEP_PERIOD_NS for k in range(12)]
    assert summary.statistics.message_end_time == 11 * cv.STEP_PERIOD_NS


def test_summary_metadata_and_rewrite(synthetic_run, tmp_path):
    path, written = synthetic_run
    assert mr.read_summary(path) == written['summary']
    before = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(open(path, 'rb')).iter_messages()]
    mr.add_summary(path, {'replaced': True})
    assert mr.read_summary(path) == {'replaced': True}
    after = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(open(path, 'rb')).iter_messages()]
    assert after == before
    with mr.McapRecorder(tmp_path / 'empty.mcap') as rec:
        rec.add_channel('/clock', 'rosgraph_msgs/msg/Clock')
    assert mr.read_summary(tmp_path / 'empty.mcap') is None
    with pytest.raises(ValueError):
        mr.McapRecorder(tmp_path / 'x.mcap').attach_summary('{not json')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    with pytest.raises(McapError):
        mr.add_summary(junk, {'a': 1})
    assert junk.read_bytes() == b'not an mcap file at all' and sorted(p.name for p in tmp_path.iterdir()
                                                                        if p.name.startswith('junk')) == ['junk.mcap']


def test_runner_metadata_names_who_wrote_the_recording(synthetic_run, tmp_path):
    path, _ = synthetic_run
    assert mr.read_runner(path) is None          # its summary names no runner
    mr.add_summary(path, {'runner': 'ros-in-process', 'steps': 3})
    assert mr.read_runner(path) == 'ros-in-process' and mr.read_summary(path)['steps'] == 3
    with mr.McapRecorder(tmp_path / 'h.mcap') as rec:
        rec.add_channel('/clock', 'rosgraph_msgs/msg/Clock')
        rec.attach_summary('{"runner": "headless"}')
    assert mr.read_runner(tmp_path / 'h.mcap') == 'headless'
    with open(tmp_path / 'h.mcap', 'rb') as fh:
        records = [(md.name, dict(md.metadata)) for md in make_reader(fh).iter_metadata()]
    assert records == [('summary', {'json': '{"runner": "headless"}', 'runner': 'headless'})]
    assert mr.summary_metadata('[1, 2]') == {'json': '[1, 2]'}


def _ros_env(tmp_path):
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)),
               ROS_LOG_DIR=str(tmp_path / 'log'))
    return env


def test_recorder_node_in_process_with_dds(tmp_path, monkeypatch):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String

    from mtt_recorder.recorder_ros import RecorderNode
    from mtt_msgs_py.types import GaussianMixture, TGCPacket

    for k, v in _ros_env(tmp_path).items():
        monkeypatch.setenv(k, v)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    out = tmp_path / 'dds.mcap'
    rec = pub_node = executor = None
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            rclpy.parameter.Parameter('output', value=str(out)),
            rclpy.parameter.Parameter('topics', value=[topics.tgc_topic(0), '/extra:std_msgs/msg/String']),
            rclpy.parameter.Parameter('discover', value=True),
            rclpy.parameter.Parameter('discovery_period', value=0.1),
        ])
        pub_node = Node('fake_team', context=ctx)
        clock_pub = pub_node.create_publisher(type(cv.clock_msg(0)), topics.CLOCK, qos.CLOCK)
        tgc_pub = pub_node.create_publisher(Float64MultiArray, topics.tgc_topic(0), qos.LOCKSTEP)
        # Not in the list: found by discovery, subscribed with a profile compatible with it.
        chatter_pub = pub_node.create_publisher(String, '/misc/chatter', QoSProfile(
            depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(rec)
        executor.add_node(pub_node)
        deadline = time.monotonic() + 15.0
        while (clock_pub.get_subscription_count() < 1 or tgc_pub.get_subscription_count() < 1
               or chatter_pub.get_subscription_count() < 1) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert tgc_pub.get_subscription_count() >= 1 and chatter_pub.get_subscription_count() >= 1
        sent = []
        for k in range(3):
            clock_pub.publish(cv.clock_msg(k))
            t0 = time.monotonic()
            while rec.recorder.counts.get(topics.CLOCK, 0) < k + 1 and time.monotonic() - t0 < 5:
                executor.spin_once(timeout_sec=0.05)
            msg = cv.tgc_packet_to_msg(TGCPacket(0, k, 0, 0, 1.0, GaussianMixture.empty()))
            sent.append(msg)
            tgc_pub.publish(msg)
        chatter_pub.publish(String(data='hello'))
        deadline = time.monotonic() + 10.0
        while (rec.recorder.counts.get(topics.tgc_topic(0), 0) < 3
               or rec.recorder.counts.get('/misc/chatter', 0) < 1) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        rec.close()
    finally:
        if executor is not None:
            executor.shutdown()
        for node in (rec, pub_node):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    msgs = [(m.channel.topic, m.log_time_ns, m.ros_msg) for m in read_ros2_messages(str(out))]
    tgc = [(t, m) for topic, t, m in msgs if topic == topics.tgc_topic(0)]
    assert [t for t, _ in tgc] == [0, cv.STEP_PERIOD_NS, 2 * cv.STEP_PERIOD_NS]  # logged at /clock time
    assert [list(m.data) for _, m in tgc] == [list(s.data) for s in sent]
    assert [t for topic, t, _ in msgs if topic == topics.CLOCK] == [0, 10 ** 9, 2 * 10 ** 9]
    assert [m.data for topic, _, m in msgs if topic == '/misc/chatter'] == ['hello']
    with open(out, 'rb') as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    offered = yaml.safe_load(channels['/misc/chatter'].metadata['offered_qos_profiles'])
    # the publisher's offered profile, as discovered (DDS does not announce the history depth)
    assert offered[0]['reliability'] == 'best_effort' and offered[0]['durability'] == 'volatile'


def test_recorder_process_records_and_finishes_file_on_sigint(tmp_path, monkeypatch):
    """The console entry point as the orchestrator runs it: ready, record, SIGINT, valid file."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Header

    out = tmp_path / 'proc.mcap'
    env = _ros_env(tmp_path)
    for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID', 'ROS_LOG_DIR'):
        monkeypatch.setenv(k, env[k])
    proc = subprocess.Popen([PYTHON, '-m', 'mtt_recorder.recorder_ros', '--ros-args', '-p', f'output:={out}',
                             '-p', 'team_size:=2'], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    node = executor = None
    try:
        node = Node('probe', context=ctx)
        ready = []
        node.create_subscription(Header, topics.RECORDER_READY, ready.append, qos.LATCHED)
        clock_pub = node.create_publisher(type(cv.clock_msg(0)), topics.CLOCK, qos.CLOCK)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        deadline = time.monotonic() + 120  # a cold first import under load can take tens of seconds
        while (not ready or clock_pub.get_subscription_count() < 1) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert ready and ready[0].frame_id == 'recorder'
        for k in range(3):
            clock_pub.publish(cv.clock_msg(k))
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=30)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, output.decode(errors='replace')
    with open(out, 'rb') as f:
        summary = make_reader(f).get_summary()
    expected = {t for t, _ in topics.all_topics(2)} - {topics.RECORDER_READY}
    assert {c.topic for c in summary.channels.values()} == expected
    clock_id = next(i for i, c in summary.channels.items() if c.topic == topics.CLOCK)
    assert summary.statistics.channel_message_counts.get(clock_id) == 3


def test_sim_time_reader_reads_each_message_own_time(synthetic_run):
    path, written = synthetic_run
    reader = mr.SimTimeReader(mr.DefinitionSource(), cv.STEP_PERIOD_NS)
    no_own_time = {topics.CONFIGURATION, topics.DECISION, topics.SUMMARY, topics.LOSSES}
    checked = 0
    with open(path, 'rb') as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            t = reader(channel.topic, schema.name, message.data)
            if channel.topic in no_own_time:
                assert t is None, channel.topic
            elif channel.topic != topics.WAYPOINTS:  # stamped at the decision step
                assert t == message.log_time, channel.topic
                checked += 1
    assert checked == 12 * 31  # every stamped or step-carrying message of the 12 steps
    assert reader('/other', 'std_msgs/msg/Float64MultiArray', serialize_message(written[topics.TRUTH][3])) is None
    assert mr.marker_array_stamp_ns(serialize_message(type(written[topics.VISUALIZATION][0])())) is None


def test_sim_time_reader_falls_back_on_bad_preamble_steps():
    """A step that is not a non-negative integer (or garbage bytes) gives None: the clock."""
    import numpy as np
    from mtt_msgs_py import cdr
    reader = mr.SimTimeReader(mr.DefinitionSource(), cv.STEP_PERIOD_NS)
    t = '/robot_1/tgc'
    kind = 'std_msgs/msg/Float64MultiArray'
    for step in (np.inf, -np.inf, np.nan, -1.0, 2.5, 1e300):
        pre = np.array([1.0, step, 0.0, 0.0, 1.0])
        assert reader(t, kind, cdr.encode(cv.TGC_LABELS, (0, 21), (0, 21), 5, pre)) is None, step
    assert reader(t, kind, cdr.encode(cv.TGC_LABELS, (0, 21), (0, 21), 5, np.array([1.0, 7.0]))) == 7 * cv.STEP_PERIOD_NS
    assert reader(t, kind, b'\x00\x01\x00\x00\x05') is None
