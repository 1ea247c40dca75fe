"""The centralised reference filter: one robot is the local filter; more scans only add information."""

from __future__ import annotations

import numpy as np

from mtt_msgs_py.types import Measurements
from tracker_node.centralised import CentralisedFilter
from tracker_node.params import FilterParams
from tracker_node.tracker import Tracker


def _scan(robot, step, z, position, fov=20.0):
    return Measurements(robot=robot, step=step, z=np.asarray(z, float).reshape(-1, 2),
                        H=np.hstack([np.eye(2), np.zeros((2, 2))]), R=np.eye(2) * 0.5,
                        position=np.asarray(position, float), fov_radius=fov)


def _scans(rng, step, n, targets, spacing=20.0):
    out = []
    for i in range(n):
        pos = np.array([-30.0 + spacing * i, 0.0, 30.0])
        near = [t for t in targets if np.hypot(*(t - pos[:2])) < 20.0]
        z = [t + rng.normal(0, 0.7, 2) for t in near] + [pos[:2] + rng.uniform(-10, 10, 2)]
        out.append(_scan(i, step, z, pos))
    return out


def test_with_one_robot_it_is_exactly_the_local_filter():
    params = FilterParams()
    rng = np.random.default_rng(0)
    central, local = CentralisedFilter(params), Tracker(0, params)
    targets = np.array([[-28.0, 3.0], [-35.0, -5.0]])
    for k in range(12):
        targets = targets + np.array([0.4, 0.1])
        (scan,) = _scans(rng, k, 1, targets)
        central.update([scan])
        local.local_update(scan)
        a, b = central.estimate(k), local.estimate(k, 0)
        assert a.cardinality == b.cardinality
        np.testing.assert_array_equal(a.tgcs.means, b.tgcs.means)
        np.testing.assert_array_equal(a.tgcs.covs, b.tgcs.covs)
        np.testing.assert_array_equal(a.tgcs.weights, b.tgcs.weights)


def test_it_tracks_the_targets_every_robot_sees_and_counts_them_once():
    import dataclasses
    targets = np.array([[-30.0, 2.0], [10.0, -3.0], [50.0, 4.0]])   # one under each robot, FOVs apart
    params = dataclasses.replace(FilterParams(), birth_means=tuple((x, y, 0.0, 0.0) for x, y in targets),
                                 birth_std=(3.0, 3.0, 0.5, 0.5), birth_weight=0.05)
    rng = np.random.default_rng(1)
    central = CentralisedFilter(params)
    for k in range(25):
        central.update(_scans(rng, k, 3, targets, spacing=40.0))
    est = central.estimate(24)
    assert abs(est.cardinality - 3.0) < 1.0                # births and clutter add some mass
    heavy = est.tgcs.weights > 0.5                        # the rank rule may add a light T-GC for the extra mass
    assert heavy.sum() == 3
    d = np.linalg.norm(est.positions[heavy][:, None] - targets[None], axis=2)
    assert d.min(axis=0).max() < 1.5                     # every target has an estimate near it
