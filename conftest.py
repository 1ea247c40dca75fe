"""Loaded before every other conftest: fix the BLAS threading before numpy is imported.

Also the fixtures of more than one package's tests: a synthetic run written as MCAP with every
message type of the system (the recorder's tests and the bag inspector's).

The process-per-node tests compare child processes (one BLAS thread each) with this process
to the last bit; see :mod:`mtt_bringup.blas_threads`.
"""

from mtt_bringup import blas_threads

blas_threads.pin()

# --- test groups for parallel runs (pytest-xdist, ``--dist loadgroup``) ----------------------

import pytest  # noqa: E402

#: The fixtures that give a test a DDS domain (tests/conftest.py).
DDS_FIXTURES = frozenset({'domain_id', 'context'})


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Give every test that needs one exactly one ``xdist_group``.

    - ``dds``: the tests that start DDS participants (marked ``dds``, or taking a domain): they
      run one after another on one worker, so no test sees another's Fast DDS files in
      /dev/shm or its processes, and a test's timing shares the machine with one other test at
      most;
    - the module's name: the tests of a module with a module-scoped fixture, which is then
      built once.
    """
    for item in items:
        if item.get_closest_marker('dds') is not None or DDS_FIXTURES & set(item.fixturenames):
            group = 'dds'
        elif any(d.scope in ('module', 'class') for defs in item._fixtureinfo.name2fixturedefs.values() for d in defs):
            group = item.nodeid.split('::', 1)[0]
        else:
            continue
        item.add_marker(pytest.mark.xdist_group(group))

# --- a synthetic recorded run ------------------------------------------------------------

import json
from types import SimpleNamespace

import numpy as np
import pytest
from std_msgs.msg import String

from mtt_msgs_py import convert as cv
from mtt_msgs_py import markers, topics
from mtt_recorder.mcap_recorder import McapRecorder
from mtt_msgs_py.types import (Configuration, Estimate, GaussianMixture, Measurements, SensorQuality,
                               TGCPacket, TruthSnapshot, Waypoints)

N_ROBOTS = 4
N_STEPS = 12
ROUNDS = 2
RECONFIG_STEP = 6


def metropolis(adj):
    n = adj.shape[0]
    deg = adj.sum(1)
    w = np.zeros((n, n))
    for i, j in zip(*np.nonzero(adj)):
        w[i, j] = 1.0 / (1 + max(deg[i], deg[j]))
    w[np.diag_indices(n)] = 1.0 - w.sum(1)
    return w


def line_adjacency(n):
    adj = np.zeros((n, n), dtype=bool)
    for i in range(n - 1):
        adj[i, i + 1] = adj[i + 1, i] = True
    return adj


def _gm(means, rng):
    m = means.shape[0]
    covs = np.repeat((np.eye(4) * 0.5)[None], m, axis=0) + 0.01 * np.eye(4)
    return GaussianMixture(np.full(m, 0.9), means + 0.1 * rng.normal(size=means.shape), covs)


def write_synthetic_run(path, seed=0, with_summary=True, with_metrics=True):
    """Write a small fake run (all topics, sim time from /clock; ``/metrics`` unless not
    ``with_metrics``); return what was written.

    Returns a dict topic -> list of the Python messages written, and 'summary'.
    """
    rng = np.random.default_rng(seed)
    n = N_ROBOTS
    written = {}
    config0 = Configuration(0, 0, line_adjacency(n), metropolis(line_adjacency(n)))
    adj1 = line_adjacency(n)
    adj1[0, 3] = adj1[3, 0] = True
    config1 = Configuration(1, RECONFIG_STEP + 1, adj1, metropolis(adj1))
    start = np.array([[-30.0 + 20 * i, 8.0 * (i % 2), 40.0] for i in range(n)])
    goal = start + np.array([[5.0, -10.0, 0.0], [0.0, 6.0, 0.0], [0.0, -6.0, 0.0], [-5.0, -10.0, 0.0]])
    states = np.array([[-20.0, -20.0, 1.0, 0.5], [10.0, 15.0, -0.5, 0.2], [30.0, -10.0, 0.0, 1.0]])
    per_step = []
    with McapRecorder(path) as rec:
        def put(topic, msg, step):
            rec.write_message(topic, msg, step * cv.STEP_PERIOD_NS)
            written.setdefault(topic, []).append(msg)

        put(topics.CONFIGURATION, cv.configuration_to_msg(config0), 0)
        put(topics.LOSSES, cv.losses_to_msg([]), 0)
        put(topics.WAYPOINTS, cv.waypoints_to_msg(Waypoints(0, start), 0), 0)
        for k in range(N_STEPS):
            # The robots fly to the new formation over three steps after the reconfiguration.
            frac = min(max(k - RECONFIG_STEP, 0) / 3.0, 1.0)
            positions = start + frac * (goal - start)
            put(topics.CLOCK, cv.clock_msg(k), k)
            states = states.copy()
            states[:, :2] += states[:, 2:]
            m_live = 2 if k < 3 else 3
            truth = TruthSnapshot(k, states[:m_live], np.arange(m_live))
            put(topics.TRUTH, cv.truth_to_msg(truth), k)
            put(topics.ROBOT_POSES, cv.robot_poses_to_msg(k, positions), k)
            config = config0 if k <= RECONFIG_STEP else config1
            estimates, qualities = [], []
            for i in range(n):
                put(topics.pose_topic(i), cv.pose_to_msg(k, positions[i]), k)
                a = rng.normal(size=(2, 2))
                meas = Measurements(i, k, truth.states[:, :2] + rng.normal(size=(m_live, 2)),
                                    np.eye(2, 4), a @ a.T + np.eye(2), positions[i], 20.0)
                put(topics.measurements_topic(i), cv.measurements_to_msg(meas), k)
                for r in range(ROUNDS):
                    p = TGCPacket(i, k, r, config.epoch, float(m_live), _gm(truth.states, rng))
                    put(topics.tgc_topic(i), cv.tgc_packet_to_msg(p), k)
                e = Estimate(i, k, config.epoch, float(m_live) + 0.1 * i, _gm(truth.states, rng))
                estimates.append(e)
                put(topics.estimate_topic(i), cv.estimate_to_msg(e), k)
                trace = 2.0 + (8.0 if (i == 2 and k >= RECONFIG_STEP) else 0.0)
                qualities.append(SensorQuality(i, k, trace))
                put(topics.done_topic(i), cv.done_to_msg(topics.robot_ns(i), k), k)
            degraded = [2] if k >= RECONFIG_STEP else []
            put(topics.DIAGNOSTICS, cv.sensor_quality_to_msg(qualities, degraded=degraded), k)
            if k == RECONFIG_STEP:
                put(topics.CONFIGURATION, cv.configuration_to_msg(config1), k)
                put(topics.WAYPOINTS, cv.waypoints_to_msg(Waypoints(1, goal), k), k)
                put(topics.DECISION, cv.decision_to_msg({'step': k, 'epoch': 1, 'robot': 2,
                                                         'edges_added': [[0, 3]], 'strategy': 'rcgmc'}), k)
            put(topics.BASE_STATION_DONE, cv.done_to_msg(topics.BASE_STATION_NAME, k), k)
            put(topics.VISUALIZATION, markers.build_markers(k, positions, 20.0, truth, estimates, config,
                                                            degraded), k)
            per_step.append({'step': k, 'ospa': [0.5 + 0.1 * i for i in range(n)],
                             'cardinality': [e.cardinality for e in estimates],
                             'truth_count': m_live, 'truth_total': m_live})
            if with_metrics:
                put(topics.METRICS, cv.metrics_to_msg(SimpleNamespace(**per_step[-1])), k)
        summary = {'n_robots': n, 'steps': N_STEPS, 'mean_ospa': 0.65, 'per_step': per_step}
        if with_summary:
            rec.attach_summary(summary)
            put(topics.SUMMARY, String(data=json.dumps(summary)), N_STEPS - 1)
    written['summary'] = summary if with_summary else None
    return written


@pytest.fixture
def synthetic_run(tmp_path):
    """Path of a synthetic MCAP and what it holds."""
    path = tmp_path / 'run.mcap'
    return path, write_synthetic_run(path)


@pytest.fixture
def write_run():
    """The synthetic-run writer itself, for variants (seed, with_summary, with_metrics)."""
    return write_synthetic_run
