"""A headless recording (``simulate.py --record``) and a ROS run's recording (``start_team.py
--record``) of one seed and scenario: the same topics, the same counts, the same sim times and the
same decoded run, told apart only by the ``runner`` metadata."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from mtt_bringup import bag
from mtt_msgs_py import topics

LAYOUT = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src' / 'mtt_bringup' / 'config' / 'foxglove_layout.json'
#: Topics whose messages carry no time of their own: their log time is the recorder's latest
#: /clock, which in a ROS run depends on delivery order across topics.
UNTIMED = {topics.CONFIGURATION, topics.DECISION, topics.SUMMARY}


def _log_times(path: Path) -> dict:
    out: dict = {}
    with open(path, 'rb') as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(message.log_time)
    return {t: sorted(v) for t, v in out.items()}


def test_headless_and_ros_recordings_match(domain_id, make_scenario, script, tmp_path):
    import yaml
    sc = make_scenario([(3, 0)])
    cfg = tmp_path / 'scenario.yaml'
    cfg.write_text(yaml.safe_dump(sc.to_dict()))
    flags = ['--robots', '3', '--steps', '8', '--seed', '3', '--strategy', 'greedy', '--config', str(cfg), '--quiet']
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    ros_path, headless_path = tmp_path / 'ros.mcap', tmp_path / 'headless.mcap'
    res = script('start_team.py', *flags, '--record', str(ros_path), '--out', str(tmp_path / 'team'),
                 timeout=240, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    res = script('simulate.py', *flags, '--record', str(headless_path))
    assert res.returncode == 0, res.stderr

    ros, headless = bag.load(ros_path), bag.load(headless_path)
    assert (ros.runner, headless.runner) == ('ros-process-per-node', 'headless')
    assert ros.dropped == headless.dropped == 0 and ros.n == headless.n == 3
    assert set(ros.stats) == set(headless.stats)
    assert {t: s.count for t, s in ros.stats.items()} == {t: s.count for t, s in headless.stats.items()}
    assert len(ros.decisions) == 1 and topics.WAYPOINTS in ros.stats and topics.METRICS in ros.stats
    a, b = _log_times(ros_path), _log_times(headless_path)
    assert {t: v for t, v in a.items() if t not in UNTIMED} == {t: v for t, v in b.items() if t not in UNTIMED}
    assert sorted(ros.truth) == sorted(headless.truth) == list(range(8))
    for k in range(8):
        np.testing.assert_allclose(ros.truth[k].states, headless.truth[k].states, rtol=0, atol=1e-9)
        assert list(ros.truth[k].ids) == list(headless.truth[k].ids)
        np.testing.assert_allclose(ros.poses[k], headless.poses[k], rtol=0, atol=1e-9)
        for i in range(3):
            x, y = ros.estimates[k][i], headless.estimates[k][i]
            assert x.epoch == y.epoch and abs(x.cardinality - y.cardinality) <= 1e-9
            np.testing.assert_allclose(x.tgcs.weights, y.tgcs.weights, rtol=0, atol=1e-9)
            np.testing.assert_allclose(x.tgcs.means, y.tgcs.means, rtol=0, atol=1e-9)
            np.testing.assert_allclose(x.tgcs.covs, y.tgcs.covs, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ros.metrics[k].ospa, headless.metrics[k].ospa, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ros.metrics[k].cardinality, headless.metrics[k].cardinality, rtol=0, atol=1e-9)
        assert ros.metrics[k].truth_count == headless.metrics[k].truth_count
    assert sorted(ros.configurations) == sorted(headless.configurations) == [0, 1]
    np.testing.assert_allclose(ros.configurations[1].weights, headless.configurations[1].weights, rtol=0, atol=1e-9)
    assert [r['added'] for _, r in ros.decisions] == [r['added'] for _, r in headless.decisions]
    # the Foxglove layout names only topics a ROS run records
    layout = json.loads(LAYOUT.read_text())
    named = {p.partition('.')[0] for c in layout['configById'].values()
             for p in list(c.get('topics', {})) + [s['value'] for s in c.get('paths', [])] + [c.get('topicPath', '')] if p}
    assert named <= set(ros.stats), named - set(ros.stats)
