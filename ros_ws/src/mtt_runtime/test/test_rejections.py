"""A node's rejected messages: counted per subscription apart from the throttled log, written at exit."""

import json

import pytest

from mtt_msgs_py.errors import DecodeError
from mtt_runtime.log_throttle import Throttle
from mtt_runtime.rejections import REJECTIONS_DIR_ENV, RejectionCounter, decode_or_drop, write_rejections


class FakeNode:
    def __init__(self, name='/robot_0/tracker'):
        self.throttle = Throttle(period_s=3600.0)
        self.rejections = RejectionCounter()
        self.lines = []
        self._name = name

    def get_logger(self):
        node = self

        class Logger:
            @staticmethod
            def warn(text):
                node.lines.append(text)
        return Logger()

    def get_fully_qualified_name(self):
        return self._name


def _reject(msg):
    raise DecodeError('preamble.sender', f'unknown sender in {msg!r}')


def test_every_rejection_counts_although_the_log_is_throttled():
    node = FakeNode()
    for i in range(5):
        assert decode_or_drop(node, 'tgc', 'T-GC packet', _reject, i) is None
    assert decode_or_drop(node, 'tgc', 'T-GC packet', lambda m: m + 1, 1) == 2
    assert dict(node.rejections) == {'tgc': 5}
    assert len(node.lines) == 1 and node.lines[0].startswith('dropped T-GC packet: ') and 'preamble.sender' in node.lines[0]
    assert node.throttle.counts == {'tgc': 5}


def test_a_subscription_that_rejected_nothing_is_absent():
    counter = RejectionCounter()
    assert 'meas' not in counter and counter.get('meas') is None and len(counter) == 0
    counter.add('meas')
    counter.add('meas')
    counter.add('config')
    assert counter['meas'] == 2 and sorted(counter) == ['config', 'meas'] and dict(counter) == {'meas': 2, 'config': 1}


def test_an_error_other_than_a_decode_error_is_not_swallowed():
    node = FakeNode()
    with pytest.raises(ZeroDivisionError):
        decode_or_drop(node, 'est', 'estimate', lambda: 1 / 0)
    assert len(node.rejections) == 0


def test_the_counts_are_written_where_the_environment_says(tmp_path, monkeypatch):
    node = FakeNode('/robot_3/tracker')
    node.rejections.add('tgc')
    monkeypatch.delenv(REJECTIONS_DIR_ENV, raising=False)
    write_rejections(node)
    assert not list(tmp_path.iterdir())
    monkeypatch.setenv(REJECTIONS_DIR_ENV, str(tmp_path / 'rej'))
    write_rejections(node)
    assert json.loads((tmp_path / 'rej' / 'robot_3_tracker.json').read_text()) == {
        'node': '/robot_3/tracker', 'rejections': {'tgc': 1}}
