"""config/foxglove_layout.json: a layout Foxglove imports, whose every message path selects data in a
recorded run (the headless recording, which has the ROS run's topics: tests/test_recording_runners.py)."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mtt_bringup.headless_recording import RecordedTeam
from mtt_bringup.scenario import load_scenario
from mtt_msgs_py import topics

PACKAGE = Path(__file__).resolve().parents[1]
LAYOUT = PACKAGE / 'config' / 'foxglove_layout.json'
PANEL_TYPES = {'3D', 'Plot', 'RawMessages'}
_FIELD = re.compile(r'\.([A-Za-z_][A-Za-z0-9_]*)|\[(-?\d+)\]')


def load_layout(path: Path = LAYOUT) -> dict:
    return json.loads(path.read_text(encoding='utf-8'))


def leaves(node) -> list:
    """Panel ids of a layout tree (a panel id, or a split ``{direction, first, second, ...}``)."""
    if isinstance(node, str):
        return [node]
    assert set(node) <= {'direction', 'first', 'second', 'splitPercentage'}, node
    assert node['direction'] in ('row', 'column') and 0 < node.get('splitPercentage', 50) < 100
    return leaves(node['first']) + leaves(node['second'])


def message_paths(layout: dict) -> list:
    """Every message path a panel names: 3D topics, plot series, the raw-message topic."""
    out = []
    for pid, cfg in layout['configById'].items():
        kind = pid.split('!')[0]
        if kind == '3D':
            out += list(cfg['topics'])
        elif kind == 'Plot':
            out += [p['value'] for p in cfg['paths']]
        elif kind == 'RawMessages':
            out.append(cfg['topicPath'])
    return out


def split_path(path: str) -> tuple:
    """``'/metrics.position[2]'`` -> ``('/metrics', [('field', 'position'), ('index', 2)])``."""
    topic, dot, rest = path.partition('.')
    steps, pos = [], 0
    rest = dot + rest
    while pos < len(rest):
        m = _FIELD.match(rest, pos)
        assert m, f'{path}: not a field/index path at {rest[pos:]!r}'
        steps.append(('field', m.group(1)) if m.group(1) else ('index', int(m.group(2))))
        pos = m.end()
    return topic, steps


def select(msg, steps):
    """What Foxglove's message path selects in ``msg`` (None: an index past the array's end)."""
    value = msg
    for kind, key in steps:
        if kind == 'field':
            value = getattr(value, key)
        elif -len(value) <= key < len(value):
            value = value[key]
        else:
            return None
    return value


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """A recorded 3-robot run with one decision (robot 0 degrades at step 3, greedy)."""
    sc = load_scenario(None)
    sc = dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='list', events=((3, 0),)))
    path = tmp_path_factory.mktemp('layout') / 'run.mcap'
    summary = RecordedTeam(path, sc, 3, 1, strategy='greedy').run(6).summary
    by_topic: dict = {}
    with open(path, 'rb') as fh:
        for _, channel, message, decoded in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message.log_time, decoded))
    return by_topic, summary


def test_the_layout_is_what_foxglove_imports():
    layout = load_layout()
    assert set(layout) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig', 'layout'}
    placed = leaves(layout['layout'])
    assert sorted(placed) == sorted(layout['configById'])   # every panel placed once
    for pid, cfg in layout['configById'].items():
        kind, sep, ident = pid.partition('!')
        assert sep and kind in PANEL_TYPES and re.fullmatch(r'[A-Za-z0-9]+', ident), pid
        assert isinstance(cfg.get('foxglovePanelTitle'), str)
    for p in (p for pid, cfg in layout['configById'].items() if pid.startswith('Plot!') for p in cfg['paths']):
        assert p['enabled'] is True and p['timestampMethod'] in ('receiveTime', 'headerStamp') and p['label']
    # installed with the package: setup.py's data_files take config/*.json
    assert "glob('config/*.json')" in (PACKAGE / 'setup.py').read_text() and LAYOUT.parent.name == 'config'


def test_the_panels_the_layout_promises():
    cfg = load_layout()['configById']
    three_d = [c for pid, c in cfg.items() if pid.startswith('3D!')]
    assert len(three_d) == 1 and three_d[0]['followTf'] == 'map'
    assert three_d[0]['topics'] == {topics.VISUALIZATION: {'visible': True}}
    raw = [c for pid, c in cfg.items() if pid.startswith('RawMessages!')]
    assert [c['topicPath'] for c in raw] == [topics.DECISION]
    plots = {c['foxglovePanelTitle']: [p['value'] for p in c['paths']] for pid, c in cfg.items() if pid.startswith('Plot!')}
    ospa = next(v for k, v in plots.items() if k.startswith('OSPA'))
    card = next(v for k, v in plots.items() if k.startswith('Cardinality'))
    assert ospa == [f'{topics.METRICS}.position[{i}]' for i in range(5)]
    assert card[:5] == [f'{topics.METRICS}.velocity[{i}]' for i in range(5)]
    assert card[5:] == [f'{topics.METRICS}.effort[0]', f'{topics.TRUTH}.layout.dim[0].size']


def test_every_path_selects_the_run_s_numbers(recording):
    by_topic, summary = recording
    paths = message_paths(load_layout())
    for path in paths:
        topic, _ = split_path(path)
        assert topic in by_topic, f'{path}: {topic} is not in the recording'
    per_step = summary['per_step']
    expected = {}
    for i in range(5):
        expected[f'{topics.METRICS}.position[{i}]'] = [s['ospa'][i] if i < 3 else None for s in per_step]
        expected[f'{topics.METRICS}.velocity[{i}]'] = [s['cardinality'][i] if i < 3 else None for s in per_step]
    expected[f'{topics.METRICS}.effort[0]'] = [float(s['truth_count']) for s in per_step]
    expected[f'{topics.TRUTH}.layout.dim[0].size'] = [s['truth_total'] for s in per_step]
    for path in paths:
        topic, steps = split_path(path)
        if not steps:
            continue
        got = [select(msg, steps) for _, msg in by_topic[topic]]
        assert got == expected[path], path
        assert [t for t, _ in by_topic[topic]] == [s['step'] * 10 ** 9 for s in per_step]   # sim time
    assert len(by_topic[topics.DECISION]) == len(summary['reconfigurations']) == 1
    assert json.loads(by_topic[topics.DECISION][0][1].data)['step'] == 3
