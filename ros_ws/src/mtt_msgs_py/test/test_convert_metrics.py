"""``/metrics`` (sensor_msgs/JointState): round trips, the other readers, and validation.

What Foxglove's message paths select in a recording is checked with the recorder
(``mtt_recorder/test/test_recorded_payloads.py``)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from mtt_msgs_py import convert as cv
from mtt_msgs_py import qos, topics
from mtt_msgs_py.errors import DecodeError


def cdr(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def bits(values):
    return np.asarray(values, dtype=np.float64).view(np.uint64)


def random_metrics(rng, n, step=7):
    return cv.StepMetrics(step=step, truth_count=int(rng.integers(0, 9)), ospa=tuple(rng.random(n) * 5.0),
                          cardinality=tuple(rng.random(n) * 6.0))


@pytest.mark.parametrize('n', [1, 3, 30])
def test_round_trip_bit_exact_through_cdr(n):
    m = random_metrics(np.random.default_rng(n), n)
    back = cv.metrics_from_msg(cdr(cv.metrics_to_msg(m, period_ns=250_000_000)), n, period_ns=250_000_000)
    assert back.step == m.step and back.truth_count == m.truth_count
    assert (bits(back.ospa) == bits(m.ospa)).all() and (bits(back.cardinality) == bits(m.cardinality)).all()


def test_an_evaluation_of_the_world_encodes():
    """Any object with the fields (``sim_world.evaluation.StepEvaluation`` also has ``truth_total``)."""
    ev = SimpleNamespace(step=4, truth_count=2, truth_total=3, ospa=[0.25, 5.0], cardinality=[1.5, 2.0])
    msg = cv.metrics_to_msg(ev)
    assert cv.time_to_step(msg.header.stamp) == 4 and msg.header.frame_id == ''
    assert list(msg.name) == ['robot_0', 'robot_1'] and list(msg.effort) == [2.0, 2.0]


def test_rosbags_reads_every_metrics_message():
    """rosbags, the third reader of our recordings, refuses a CDR message whose float64 array is
    empty (rclpy pads it): no array of /metrics ever is."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.LATEST)
    for n in (1, 4):
        m = random_metrics(np.random.default_rng(n), n)
        out = store.deserialize_cdr(serialize_message(cv.metrics_to_msg(m)), topics.TYPE_JOINT_STATE)
        assert list(out.position) == list(m.ospa) and list(out.velocity) == list(m.cardinality)
        assert list(out.effort) == [float(m.truth_count)] * n


def test_topic_type_and_qos():
    assert topics.topic_type(topics.METRICS) == topics.TYPE_JOINT_STATE == 'sensor_msgs/msg/JointState'
    assert (topics.METRICS, topics.TYPE_JOINT_STATE) in topics.all_topics(2)
    assert qos.qos_for_topic(topics.METRICS) is qos.METRICS


@pytest.mark.parametrize('change, field', [
    (dict(ospa=(0.1,)), 'ospa'),
    (dict(ospa=(0.1, math.nan)), r'ospa\[1\]'),
    (dict(cardinality=(1.0, -0.5)), r'cardinality\[1\]'),
    (dict(cardinality=()), 'cardinality'),
    (dict(truth_count=2.0), 'truth_count'),
    (dict(truth_count=-1), 'truth_count'),
    (dict(truth_count=True), 'truth_count'),
    (dict(step=-1), 'step'),
])
def test_encoder_rejections_name_the_field(change, field):
    base = dict(step=1, truth_count=1, ospa=(0.1, 0.2), cardinality=(1.0, 2.0))
    with pytest.raises(ValueError, match=f'^{field}: '):
        cv.metrics_to_msg(SimpleNamespace(**{**base, **change}))


def _msg(**fields):
    msg = cv.metrics_to_msg(cv.StepMetrics(step=3, truth_count=1, ospa=(0.1, 0.2), cardinality=(1.0, 2.0)))
    for key, value in fields.items():
        obj, _, attr = key.rpartition('__')
        setattr(getattr(msg, obj) if obj else msg, attr, value)
    return msg


@pytest.mark.parametrize('msg, field', [
    (_msg(header__frame_id='map'), 'header.frame_id'),
    (_msg(header__stamp=cv.Time(sec=1, nanosec=5)), 'header.stamp'),
    (_msg(name=['robot_0']), 'name'),
    (_msg(name=['robot_0', 'robot_2']), r'name\[1\]'),
    (_msg(position=[0.1]), 'position'),
    (_msg(position=[0.1, math.inf]), r'position\[1\]'),
    (_msg(velocity=[1.0, -2.0]), r'velocity\[1\]'),
    (_msg(effort=[]), 'effort'),
    (_msg(effort=[1.5, 1.5]), r'effort\[0\]'),
    (_msg(effort=[1.0, 2.0]), r'effort\[1\]'),
    (_msg(effort=[1.0, math.nan]), r'effort\[1\]'),
    (Header(), 'message'),
], ids=lambda v: v if isinstance(v, str) else '')
def test_decoder_rejections_name_the_field(msg, field):
    with pytest.raises(DecodeError) as info:
        cv.metrics_from_msg(msg, 2)
    assert info.value.field == field.replace('\\', '')


def test_decoder_rejects_another_team_size():
    with pytest.raises(DecodeError) as info:
        cv.metrics_from_msg(_msg(), 3)
    assert info.value.field == 'name'
    with pytest.raises(ValueError, match='team size'):
        cv.metrics_from_msg(_msg(), 0)
