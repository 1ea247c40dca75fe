"""scripts/inspect_bag.py on synthetic recordings, run as a user would, and mtt_bringup.bag as a module."""

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mtt_bringup import bag
from mtt_bringup.bag_plots import write_plots
from mtt_msgs_py import topics

SCRIPT = Path(__file__).resolve().parents[4] / 'scripts' / 'inspect_bag.py'
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_prints_topics_summary_decisions_and_writes_plots(synthetic_run, tmp_path):
    path, written = synthetic_run
    res = _run(path, '--plots', tmp_path / 'plots')
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    rows = {ln.split()[0]: ln.split() for ln in lines if ln.startswith('/')}
    for topic, msgs in written.items():
        if topic == 'summary':
            continue
        assert rows[topic][1] == topics.topic_type(topic)
        assert int(rows[topic][2]) == len(msgs)
    # 12 ticks over 11 s of sim time; two T-GC rounds per step: 23 packets over 11 s.
    assert float(rows[topics.CLOCK][3]) == pytest.approx(1.0)
    assert float(rows[topics.tgc_topic(0)][3]) == pytest.approx(23 / 11, abs=1e-3)
    assert rows[topics.DECISION][3] == '-'
    assert 'mean_ospa: 0.65' in res.stdout
    assert 'decision log (1 entries)' in res.stdout and '"robot": 2' in res.stdout and '"edges_added": [[0, 3]]' in res.stdout
    pngs = sorted(p.name for p in (tmp_path / 'plots').iterdir())
    assert pngs == ['metrics.png', 'reconfig_1_graph.png', 'reconfig_1_overhead.png']
    for p in (tmp_path / 'plots').iterdir():
        assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000


def _brute_ospa(X, Y, c=5.0):
    """OSPA (p = 1) by enumerating every assignment: the independent oracle."""
    if len(X) > len(Y):
        X, Y = Y, X
    m, n = len(X), len(Y)
    if n == 0:
        return 0.0
    best = min(sum(min(c, float(np.linalg.norm(X[i] - Y[perm[i]]))) for i in range(m))
               for perm in itertools.permutations(range(n), m))
    return (best + c * (n - m)) / n


def test_metrics_recomputed_without_summary(tmp_path, write_run):
    path = tmp_path / 'nosummary.mcap'
    write_run(path, seed=3, with_summary=False, with_metrics=False)
    run = bag.load(path)
    assert run.summary is None and run.n == 4 and run.dropped == 0
    m = bag.metric_series(run)
    assert m.source.startswith('recomputed') and m.region == 'all' and m.truth_in_region is None
    assert list(m.steps) == list(range(12))
    for k, s in enumerate(m.steps):
        for i in range(4):
            assert m.ospa[k, i] == pytest.approx(_brute_ospa(run.truth[s].positions, run.estimates[s][i].positions))
    assert list(m.truth_total) == [2, 2, 2] + [3] * 9
    assert m.cardinality[5, 2] == pytest.approx(3.2)
    assert sorted(run.configurations) == [0, 1] and run.degraded[6] == {2}
    out = write_plots(run, tmp_path / 'p')
    assert {p.name for p in out} == {'metrics.png', 'reconfig_1_graph.png', 'reconfig_1_overhead.png'}


def test_metrics_topic_without_summary(tmp_path, write_run):
    path = tmp_path / 'metrics.mcap'
    written = write_run(path, seed=3, with_summary=False)
    run = bag.load(path)
    m = bag.metric_series(run)
    assert m.source == topics.METRICS and list(m.steps) == list(range(12)) and run.dropped == 0
    for k, msg in enumerate(written[topics.METRICS]):
        assert list(m.ospa[k]) == list(msg.position) and list(m.cardinality[k]) == list(msg.velocity)
        assert m.truth_in_region[k] == msg.effort[0] == (2 if k < 3 else 3)
        assert m.truth_total[k] == run.truth[k].states.shape[0]      # the box's, from the recorded truth
    assert run.runner is None and 'recorded by: unknown' in bag.format_topics(run)


def test_the_cardinality_is_compared_with_the_whole_box_and_the_region_count_is_kept_apart(tmp_path, write_run):
    """The summary's in-region count (what the OSPA sees) is not the cardinality's truth: that is the box's."""
    path = tmp_path / 'region.mcap'
    write_run(path, seed=3)
    run = bag.load(path)
    fov_only = [dict(e, truth_count=1) for e in run.summary['per_step']]     # fewer targets seen than there are
    run.summary = dict(run.summary, per_step=fov_only, metric_region='team_fov')
    m = bag.metric_series(run)
    assert m.source == 'summary' and m.region == 'team_fov'
    assert list(m.truth_total) == [e['truth_total'] for e in fov_only] and list(m.truth_in_region) == [1] * 12
    older = [{k: v for k, v in e.items() if k != 'truth_total'} for e in fov_only]   # a summary without it
    run.summary = dict(run.summary, per_step=older)
    assert list(bag.metric_series(run).truth_total) == [run.truth[k].states.shape[0] for k in range(12)]
    run.summary = dict(run.summary, per_step=fov_only, metric_region='all')
    assert bag.metric_series(run).truth_in_region is None                  # the OSPA's region is the box
    assert 'metrics.png' in {p.name for p in write_plots(run, tmp_path / 'p')}


@pytest.mark.parametrize('kind', ['missing', 'directory', 'not_mcap', 'truncated', 'empty'])
def test_bad_input_exit_code_2_without_traceback(tmp_path, kind, synthetic_run):
    path = tmp_path / 'bad.mcap'
    if kind == 'directory':
        path.mkdir()
    elif kind == 'not_mcap':
        path.write_text('hello, not a bag\n')
    elif kind == 'truncated':
        path.write_bytes(synthetic_run[0].read_bytes()[:3000])
    elif kind == 'empty':
        path.write_bytes(b'')
    res = _run(path)
    assert res.returncode == 2
    assert 'Traceback' not in res.stderr and res.stderr.startswith('error: ')
    assert str(path) in res.stderr


def test_degraded_robots_and_abbreviated_records(tmp_path, write_run):
    path = tmp_path / 'r.mcap'
    write_run(path, with_summary=False)
    run = bag.load(path)
    # diagnostics carry no WARN here before step 6; the decision names robot 2 from step 6 on
    run.degraded.clear()
    assert bag.degraded_at(run, 5) == set()
    assert bag.degraded_at(run, 6) == {2} and bag.degraded_at(run, 11) == {2}
    rec = {'covariances': np.ones((4, 2, 4, 4)).tolist(), 'weights': np.eye(4).tolist(), 'ragged': [[1], [1, 2]],
           'nested': {'big': list(range(20))}, 'robot': 2}
    short = bag.abbreviate(rec)
    assert short['covariances'] == '<array 4x2x4x4>' and short['nested']['big'] == '<array 20>'
    assert short['weights'] == rec['weights'] and short['ragged'] == rec['ragged'] and short['robot'] == 2


def test_the_views_of_a_reconfiguration_stop_before_the_next_degradation(tmp_path, write_run):
    path = tmp_path / 'r.mcap'
    write_run(path, with_summary=False)
    run = bag.load(path)
    # robot 2 degrades at step 6, epoch 1 holds from step 7, the run ends at step 11
    assert bag.view_steps(run, 1, 11) == (6, 11)
    run.decisions.append((0, {'step': 9, 'robot': 0}))       # robot 0 degrades at step 9
    assert bag.degradation_steps(run) == [6, 9]
    assert bag.view_steps(run, 1, 11) == (6, 8)
    assert bag.degraded_at(run, 8) == {2}                   # the "after" views: robot 0 not yet red
    run.decisions.append((0, {'step': 7, 'robot': 1}))       # right after the switch: still show step 7
    assert bag.view_steps(run, 1, 11) == (6, 7)
