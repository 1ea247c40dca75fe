"""The codec's payloads as the readers of a recording see them: the channels' offered QoS YAML read
by ``rosbags``, and ``/metrics`` decoded from the embedded schema as Foxglove does."""

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2.metadata import parse_qos

from mtt_msgs_py import convert as cv
from mtt_msgs_py import qos, topics
from mtt_recorder.mcap_recorder import McapRecorder, qos_yaml


def test_rosbag2_qos_yaml_parsed_by_rosbags():
    profiles = [qos.to_rosbag2_dict(qos.LATCHED), qos.to_rosbag2_dict(qos.LOCKSTEP)]
    parsed = parse_qos(qos_yaml(profiles))
    assert [p.durability.name for p in parsed] == ['TRANSIENT_LOCAL', 'VOLATILE']
    assert [p.reliability.name for p in parsed] == ['RELIABLE', 'RELIABLE']
    assert [p.history.name for p in parsed] == ['KEEP_LAST', 'KEEP_LAST']
    assert [p.depth for p in parsed] == [qos.LATCHED_DEPTH, qos.LOCKSTEP_DEPTH]


def _decoded_from_mcap(tmp_path, msg):
    """``msg`` written to an MCAP and decoded from the embedded schema, as Foxglove does."""
    path = tmp_path / 'm.mcap'
    with McapRecorder(path) as rec:
        rec.write_message(topics.METRICS, msg, 2 * cv.STEP_PERIOD_NS)
    with open(path, 'rb') as fh:
        decoded = [d for _, _, _, d in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert len(decoded) == 1
    return decoded[0]


def test_foxglove_message_paths_select_robot_i_at_index_i(tmp_path):
    m = cv.StepMetrics(step=2, truth_count=3, ospa=(0.5, 1.75, 4.0), cardinality=(2.5, 3.0, 3.25))
    d = _decoded_from_mcap(tmp_path, cv.metrics_to_msg(m))
    for i in range(3):
        assert d.name[i] == f'robot_{i}' and d.position[i] == m.ospa[i] and d.velocity[i] == m.cardinality[i]
        assert d.effort[i] == 3.0
    # a series of a robot the team does not have selects nothing (no other entry takes its place)
    assert len(d.position) == len(d.velocity) == len(d.effort) == 3
    assert d.header.stamp.sec == 2
