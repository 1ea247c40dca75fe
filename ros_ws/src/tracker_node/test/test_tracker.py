"""Tracker: determinism, missing packets, input validation, team-level behaviour."""

import numpy as np
import pytest

from mtt_msgs_py.types import Measurements
from tracker_node.params import FilterParams
from tracker_node.tracker import Tracker

H = np.hstack([np.eye(2), np.zeros((2, 2))])
R = 0.5 * np.eye(2)
# four robots over the four birth corners (every birth region is watched), a line graph 0-1-2-3
POS = np.array([[-30.0, -30.0, 10.0], [30.0, -30.0, 10.0], [30.0, 30.0, 10.0], [-30.0, 30.0, 10.0]])
A = np.array([[2 / 3, 1 / 3, 0, 0], [1 / 3, 1 / 3, 1 / 3, 0], [0, 1 / 3, 1 / 3, 1 / 3], [0, 0, 1 / 3, 2 / 3]])
N = 4


def _scans(seed, steps, n=N, fov=30.0):
    """Measurements of three static targets (robots 0-2 see one each, robot 3 none), per step."""
    rng = np.random.default_rng(seed)
    truth = np.array([[-40.0, -42.0], [42.0, -40.0], [35.0, 38.0]])
    out = []
    for k in range(steps):
        row = []
        for i in range(n):
            vis = np.linalg.norm(truth - POS[i, :2], axis=1) <= fov
            det = vis & (rng.random(len(truth)) < 0.95)
            z = truth[det] + rng.normal(0, np.sqrt(0.5), (det.sum(), 2))
            nc = rng.poisson(1.0)
            r, th = fov * np.sqrt(rng.random(nc)), 2 * np.pi * rng.random(nc)
            z = np.vstack([z, POS[i, :2] + np.c_[r * np.cos(th), r * np.sin(th)]])
            row.append(Measurements(i, k, z, H, R, POS[i], fov))
        out.append(row)
    return truth, out


def _run(fusion, scans, drop=None, reverse_dicts=False):
    # a small birth weight: each robot's PHD accumulates birth mass w_b / (1 - p_S) at every
    # corner outside its own FOV (P_D = 0 there) and partial (T-GC) fusion cannot tell it that a
    # neighbour sees nothing there; 1e-3 keeps that unobservable mass below 0.05 per corner
    params = FilterParams(process_noise=0.01, clutter_rate=1.0, birth_weight=1e-3)
    team = [Tracker(i, params, fusion) for i in range(N)]
    for k, row in enumerate(scans):
        for t, m in zip(team, row):
            t.local_update(m)
        for l in range(2):
            pk = {i: t.packet(k, l, 0) for i, t in enumerate(team)}
            for i, t in enumerate(team):
                keys = [j for j in range(N) if A[i, j] > 0]
                if reverse_dicts:
                    keys = keys[::-1]
                w = {j: A[i, j] for j in keys}
                t.fuse(w, {j: pk[j] for j in keys if j != i and (drop is None or drop(k, l, j))})
    return team


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_identical_inputs_give_bit_identical_outputs(fusion):
    _, scans = _scans(30, 12)
    a = _run(fusion, scans)
    b = _run(fusion, scans, reverse_dicts=True)     # dict order must not matter
    for ta, tb in zip(a, b):
        ea, eb = ta.estimate(11, 0), tb.estimate(11, 0)
        assert ea.cardinality == eb.cardinality
        for x, y in ((ea.tgcs.weights, eb.tgcs.weights), (ea.tgcs.means, eb.tgcs.means),
                     (ta.intensity.covs, tb.intensity.covs)):
            assert x.shape == y.shape and np.array_equal(x, y)


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_team_spreads_targets_and_agrees_on_cardinality(fusion):
    truth, scans = _scans(31, 30)
    team = _run(fusion, scans)
    cards = np.array([t.cardinality for t in team])
    # AMF keeps a neighbour's T-GC next to an own sub-cut fragment of the same target for a few
    # rounds (neighbour T-GCs are matched with own T-GCs only, tracker.py), hence its wider margin
    assert np.all(np.abs(cards - 3.0) < (0.6 if fusion == 'gmf' else 0.75))
    # robot 3 sees no target, yet estimates all three through fusion
    pos = team[3].estimate(29, 0).positions
    d = np.linalg.norm(pos[:, None] - truth[None], axis=2).min(axis=0)
    assert np.all(d < 2.0)


def test_missing_packet_renormalises_remaining_weights():
    _, scans = _scans(32, 1)
    params = FilterParams()
    team = [Tracker(i, params) for i in range(3)]
    for t, m in zip(team, scans[0]):
        t.local_update(m)
    cards = [t.cardinality for t in team]
    pk = {i: t.packet(0, 0, 0) for i, t in enumerate(team)}
    team[1].fuse({0: 1 / 3, 1: 1 / 3, 2: 1 / 3}, {0: pk[0]})          # robot 2 timed out
    assert team[1].cardinality == pytest.approx(0.5 * cards[0] + 0.5 * cards[1], rel=1e-12)
    assert team[1].intensity.total_weight == pytest.approx(team[1].cardinality, rel=1e-9)
    team[0].fuse({0: 2 / 3, 1: 1 / 3}, {})                              # nobody heard
    assert team[0].cardinality == pytest.approx(cards[0], rel=1e-12)


def test_bad_inputs_rejected():
    params = FilterParams()
    with pytest.raises(ValueError, match='fusion'):
        Tracker(0, params, 'median')
    with pytest.raises(ValueError, match='robot'):
        Tracker(-1, params)
    t = Tracker(0, params)
    with pytest.raises(ValueError, match='quality'):
        t.quality(0)
    _, scans = _scans(33, 1)
    with pytest.raises(ValueError, match='meas.robot'):
        t.local_update(scans[0][1])
    t.local_update(scans[0][0])
    assert t.quality(0).trace_r == pytest.approx(1.0)
    other = Tracker(1, params)
    other.local_update(scans[0][1])
    with pytest.raises(ValueError, match='weights'):
        t.fuse({1: 1.0}, {1: other.packet(0, 0, 0)})
    with pytest.raises(ValueError, match='packets'):
        t.fuse({0: 1.0}, {1: other.packet(0, 0, 0)})
    with pytest.raises(ValueError, match='sender'):
        t.fuse({0: 0.5, 2: 0.5}, {2: other.packet(0, 0, 0)})


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_round_without_any_tgc_is_consensus_and_rescaling_only(fusion):
    # no target anywhere yet: only birth mass, so no robot has a T-GC
    params = FilterParams()
    team = [Tracker(i, params, fusion) for i in range(3)]
    for i, t in enumerate(team):
        t.local_update(Measurements(i, 0, np.zeros((0, 2)), H, R, POS[i], 30.0))
    assert all(len(t.tgcs) == 0 for t in team)
    before = team[1].intensity
    cards = [t.cardinality for t in team]
    pk = {i: t.packet(0, 0, 0) for i, t in enumerate(team)}
    team[1].fuse({0: 0.25, 1: 0.5, 2: 0.25}, {0: pk[0], 2: pk[2]})
    want = 0.25 * cards[0] + 0.5 * cards[1] + 0.25 * cards[2]
    after = team[1].intensity
    assert team[1].cardinality == pytest.approx(want, rel=1e-12)
    np.testing.assert_allclose(after.weights, before.weights * want / before.total_weight, rtol=1e-12)
    np.testing.assert_array_equal(after.means, before.means)
    np.testing.assert_array_equal(after.covs, before.covs)
