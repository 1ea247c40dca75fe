"""What a robot loss does to the bookkeeping around the run: the summary's printout, the edge
density of a configuration with a lost robot, and the headless recording after a loss."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from mcap.reader import make_reader

from mtt_msgs_py import topics
from mtt_msgs_py.types import Configuration
from sim_world.config import FailuresConfig
from sim_world.run_summary import format_summary


def _summary(records: list) -> dict:
    return {'robots': 5, 'steps': 10, 'seed': 0, 'fusion': 'gmf', 'strategy': 'tc', 'runner': 'headless',
            'mean_ospa': 1.0, 'burn_in': 2, 'mean_ospa_after_burn_in': 1.0, 'nmse': 0.1, 'wall_s': 1.0,
            'reconfigurations': records}


def test_the_printout_names_what_triggered_each_decision():
    base = {'variant': 'tcgmc', 'status': 'optimal', 'added': [[0, 2]], 'removed': [], 'objective': 1.0,
            'gap': 0.0, 'nodes': 3, 'solve_s': 0.1, 'formation_violation': 0.0, 'epoch': 1, 'previous_epoch': 0}
    text = format_summary(_summary([
        {**base, 'step': 3, 'robot': 1, 'degraded': True, 'lost': []},
        {**base, 'step': 5, 'robot': 4, 'degraded': False, 'lost': [2]},
        {**base, 'step': 7, 'robot': 0, 'degraded': True, 'lost': [3]},
    ]))
    lines = [line.strip() for line in text.splitlines() if line.strip().startswith('step ')]
    assert lines[0].startswith('step 3: robot 1 degraded -> tcgmc')
    assert lines[1].startswith('step 5: robots 2 lost -> tcgmc') and 'degraded' not in lines[1]
    assert lines[2].startswith('step 7: robot 0 degraded and robots 3 lost -> tcgmc')


def _mh(adj: np.ndarray) -> np.ndarray:
    deg = adj.sum(1)
    w = np.zeros(adj.shape)
    for i, j in zip(*np.nonzero(adj)):
        w[i, j] = 1.0 / (1 + max(deg[i], deg[j]))
    w[np.diag_indices(len(adj))] = 1.0 - w.sum(1)
    return w


@pytest.mark.parametrize('n, edges, lost', [(5, [(0, 1), (1, 3), (3, 4)], [2]),
                                            (6, [(0, 1), (1, 2), (0, 2), (2, 5)], [3, 4]),
                                            (4, [(0, 1), (1, 2), (2, 3)], []),
                                            (3, [], [0, 1])])
def test_edge_density_counts_the_pairs_of_the_remaining_robots(n, edges, lost):
    adj = np.zeros((n, n), dtype=bool)
    for i, j in edges:
        adj[i, j] = adj[j, i] = True
    config = Configuration(epoch=1, start_step=0, adjacency=adj, weights=_mh(adj))
    live = [i for i in range(n) if i not in lost]
    pairs = list(itertools.combinations(live, 2))          # brute force over the remaining robots
    expected = sum(bool(adj[i, j]) for i, j in pairs) / len(pairs) if pairs and edges else 0.0
    assert config.edge_density == pytest.approx(expected, rel=0, abs=1e-15)


def test_the_headless_recording_writes_nothing_of_a_lost_robot_after_its_loss(make_scenario, tmp_path):
    from mtt_bringup import bag
    from mtt_bringup.headless_recording import RecordedTeam
    n, steps, loss = 3, 8, (4, 1)
    sc = dataclasses.replace(make_scenario([]), failures=FailuresConfig(mode='list', events=(loss,)))
    path = tmp_path / 'loss.mcap'
    RecordedTeam(path, sc, n, seed=2).run(steps)
    counts: dict = {}
    with open(path, 'rb') as fh:
        for _, channel, _ in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    for i in range(n):
        alive = loss[0] if i == loss[1] else steps      # the steps the robot took part in
        for topic in (topics.measurements_topic(i), topics.estimate_topic(i), topics.done_topic(i)):
            assert counts.get(topic, 0) == alive, (topic, counts.get(topic))
    assert counts[topics.DIAGNOSTICS] == n * steps - (steps - loss[0])
    run = bag.load(path)
    assert sorted(k for k in run.estimates if loss[1] in run.estimates[k]) == list(range(loss[0]))
