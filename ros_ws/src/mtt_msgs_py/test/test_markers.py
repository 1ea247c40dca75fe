"""MarkerArray of a step: DELETEALL first, stable namespaces/ids, geometry from the inputs."""

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from mtt_msgs_py.markers import build_markers
from mtt_msgs_py.types import Configuration, Estimate, GaussianMixture, TruthSnapshot


def _config(n, edges):
    adj = np.zeros((n, n), dtype=bool)
    for i, j in edges:
        adj[i, j] = adj[j, i] = True
    deg = adj.sum(1)
    w = np.zeros((n, n))
    for i, j in zip(*np.nonzero(adj)):
        w[i, j] = 1.0 / (1 + max(deg[i], deg[j]))
    w[np.diag_indices(n)] = 1 - w.sum(1)
    return Configuration(0, 0, adj, w)


def _build(step, n_targets, edges, seed=0):
    rng = np.random.default_rng(seed)
    n = 3
    pos = rng.normal(size=(n, 3)) * 20
    truth = TruthSnapshot(step, rng.normal(size=(n_targets, 4)), np.arange(n_targets))
    ests = [Estimate(i, step, 0, 1.0, GaussianMixture(np.ones(2), rng.normal(size=(2, 4)),
                                                        np.repeat(np.eye(4)[None], 2, 0))) for i in range(n)]
    return pos, build_markers(step, pos, [20.0, 21.0, 22.0], truth, ests, _config(n, edges), degraded=[1],
                              birth_centres=np.array([[-40, -40], [40, 40]]), birth_radius=5.0,
                              waypoints=pos + 1.0)


def test_deleteall_first_and_ids_stable_across_steps():
    pos, a = _build(3, 4, [(0, 1), (1, 2)])
    _, b = _build(4, 1, [(0, 1), (0, 2), (1, 2)], seed=1)
    for arr in (a, b):
        assert arr.markers[0].action == Marker.DELETEALL
        assert all(m.action == Marker.ADD and m.header.frame_id == 'map' for m in arr.markers[1:])
    keys = lambda arr: [(m.ns, m.id) for m in arr.markers[1:]]  # noqa: E731
    assert keys(a) == keys(b)
    assert len(set(keys(a))) == len(keys(a))
    assert b.markers[1].header.stamp.sec == 4
    # survives CDR (valid field types and sizes)
    deserialize_message(serialize_message(a), MarkerArray)


def test_marker_geometry_matches_inputs():
    pos, arr = _build(2, 4, [(0, 1), (1, 2)])
    by = {(m.ns, m.id): m for m in arr.markers[1:]}
    for i in range(3):
        fov = by[('fov', i)]
        assert fov.type == Marker.CYLINDER and fov.scale.x == 2 * (20.0 + i)
        assert (fov.pose.position.x, fov.pose.position.y, fov.pose.position.z) == (pos[i, 0], pos[i, 1], 0.0)
        assert len(by[('robots', i)].points) == 3
        assert len(by[('estimates', i)].points) == 2
    assert by[('robots', 1)].color.r > 0.5 and by[('robots', 0)].color.b > 0.5  # degraded robot is red
    edges = by[('edges', 0)]
    assert edges.type == Marker.LINE_LIST and len(edges.points) == 4
    assert (edges.points[0].x, edges.points[1].x) == (pos[0, 0], pos[1, 0])
    assert len(by[('targets', 0)].points) == 4 * 4  # a '+' is two segments
    assert {('births', 0), ('births', 1), ('waypoints', 0)} <= set(by)
