"""TeamRounds (whole-team rounds in one kernel call) against the trackers' own fuse calls."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from mtt_msgs_py.types import GaussianMixture, Measurements
from tracker_node import kernels
from tracker_node.consensus import normalise_weights, rescale
from tracker_node.params import FilterParams
from tracker_node.team_rounds import TeamRounds
from tracker_node.tgc import select_tgc_indices
from tracker_node.tracker import Tracker

H = np.hstack([np.eye(2), np.zeros((2, 2))])
R = 0.5 * np.eye(2)
N = 6
# a ring of six robots around the box's centre, each FOV overlapping its two neighbours'
ANGLES = 2 * np.pi * np.arange(N) / N
POS = np.c_[30 * np.cos(ANGLES), 30 * np.sin(ANGLES), np.full(N, 10.0)]
RING = {i: sorted({i, (i - 1) % N, (i + 1) % N}) for i in range(N)}
PARAMS = FilterParams(process_noise=0.01, clutter_rate=1.0, birth_weight=1e-3)


def _scans(seed, steps):
    rng = np.random.default_rng(seed)
    truth = np.c_[35 * np.cos(ANGLES + 0.3), 35 * np.sin(ANGLES + 0.3)]
    out = []
    for k in range(steps):
        row = []
        for i in range(N):
            vis = np.linalg.norm(truth - POS[i, :2], axis=1) <= 30.0
            det = vis & (rng.random(len(truth)) < 0.95)
            z = truth[det] + rng.normal(0, np.sqrt(0.5), (det.sum(), 2))
            nc = rng.poisson(1.0)
            r, th = 30.0 * np.sqrt(rng.random(nc)), 2 * np.pi * rng.random(nc)
            row.append(Measurements(i, k, np.vstack([z, POS[i, :2] + np.c_[r * np.cos(th), r * np.sin(th)]]),
                                    H, R, POS[i], 30.0))
        out.append(row)
    return out


def _weights(i):
    # unequal weights: the row's own entry heavier than the neighbours'
    return {j: (0.5 if j == i else 0.25) for j in RING[i]}


def _dropped(k, rnd):
    return {(k + rnd) % N} if (k + rnd) % 3 == 0 else set()


def _run(fusion, scans, rounds, batched, blocks=1):
    team = [Tracker(i, PARAMS, fusion) for i in range(N)]
    pool = ThreadPoolExecutor(blocks) if blocks > 1 else None
    for k, row in enumerate(scans):
        for t, m in zip(team, row):
            t.local_update(m)
        if batched:
            tr = TeamRounds(team, blocks=blocks)
            for rnd in range(rounds):
                gone = _dropped(k, rnd)
                rows = [normalise_weights({j: v for j, v in _weights(i).items() if j == i or j not in gone})
                        for i in range(N)]
                tr.run_round(rows, (lambda work, bl: list(pool.map(work, bl))) if pool else
                             (lambda work, bl: [work(b) for b in bl]))
            tr.finish()
        else:
            for rnd in range(rounds):
                gone = _dropped(k, rnd)
                pk = {i: t.packet(k, rnd, 0) for i, t in enumerate(team) if i not in gone}
                for i, t in enumerate(team):
                    t.fuse(_weights(i), {j: pk[j] for j in RING[i] if j != i and j in pk})
    if pool:
        pool.shutdown()
    return team


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
@pytest.mark.parametrize('blocks', [1, 2, 4])
def test_team_rounds_equal_every_trackers_fuse_to_the_bit(fusion, blocks):
    scans = _scans(5, 10)
    a = _run(fusion, scans, 3, batched=False)
    b = _run(fusion, scans, 3, batched=True, blocks=blocks)
    assert sum(len(t.tgcs) for t in a) > 0
    for x, y in zip(a, b):
        (px, dx, tx, cx), (py, dy, ty, cy) = x.round_state(), y.round_state()
        for u, v in ((px.weights, py.weights), (px.means, py.means), (px.covs, py.covs), (dx, dy), (tx, ty)):
            np.testing.assert_array_equal(u, v)
        assert cx == cy


def test_a_round_without_neighbour_tgcs_is_the_rescaling_and_the_rank_rule():
    rng = np.random.default_rng(2)
    for m in (0, 1, 7, 40):
        w = rng.random(m) * 0.6
        det = rng.random(m) < 0.7
        for card in (0.0, 2.5, 11.0):
            got_w, got_t = kernels.rescale_select(w.copy(), det, card)
            mix = GaussianMixture.unchecked(w, np.zeros((m, 4)), np.tile(np.eye(4), (m, 1, 1)))
            ref = rescale(mix, card)
            np.testing.assert_allclose(got_w, ref.weights, rtol=1e-14, atol=0)
            np.testing.assert_array_equal(got_t, select_tgc_indices(ref, det))
            if m:
                assert got_w.sum() == pytest.approx(card, rel=1e-12)
    # a zero total stays zero whatever the cardinality (nothing to scale)
    got_w, got_t = kernels.rescale_select(np.zeros(3), np.ones(3, dtype=bool), 4.0)
    assert not got_w.any() and got_t.size == 0
    with pytest.raises(ValueError, match='cardinality'):
        kernels.rescale_select(np.ones(2), np.ones(2, dtype=bool), float('nan'))


def test_only_trackers_whose_fuse_is_the_round_kernel_are_supported():
    assert TeamRounds.supported([Tracker(i, PARAMS, 'gmf') for i in range(3)])
    assert TeamRounds.supported([Tracker(i, PARAMS, 'amf') for i in range(3)])
    assert not TeamRounds.supported([])
    for fusion in ('gmf_flood', 'scan_flood'):
        assert not TeamRounds.supported([Tracker(i, PARAMS, fusion) for i in range(3)])
    numpy_params = FilterParams(kernel='numpy')
    assert not TeamRounds.supported([Tracker(i, numpy_params, 'gmf') for i in range(3)])
    mixed = [Tracker(0, PARAMS, 'gmf'), Tracker(1, PARAMS, 'amf')]
    assert not TeamRounds.supported(mixed)
    probed = [Tracker(i, PARAMS, 'gmf') for i in range(3)]
    probed[1].fuse = lambda *a, **k: None       # a probe that must see every call
    assert not TeamRounds.supported(probed)
    with pytest.raises(ValueError, match='round kernel'):
        TeamRounds(probed)
    with pytest.raises(ValueError, match='ascending distinct robot ids'):
        TeamRounds([Tracker(1, PARAMS, 'gmf'), Tracker(0, PARAMS, 'gmf')])


def test_set_round_state_refuses_state_that_does_not_fit_naming_the_field():
    t = Tracker(0, PARAMS, 'gmf')
    mix = GaussianMixture.unchecked(np.ones(2), np.zeros((2, 4)), np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(ValueError, match=r'detected: expected shape \(2,\)'):
        t.set_round_state(mix, np.ones(3, dtype=bool), np.array([0]), 1.0)
    with pytest.raises(ValueError, match='tgc_idx: expected indices into 2 components'):
        t.set_round_state(mix, np.ones(2, dtype=bool), np.array([2]), 1.0)
    with pytest.raises(ValueError, match='cardinality: must be finite'):
        t.set_round_state(mix, np.ones(2, dtype=bool), np.array([0]), float('inf'))
    t.set_round_state(mix, np.ones(2, dtype=bool), np.array([1]), 2.0)
    assert t.cardinality == 2.0 and np.array_equal(t.tgcs.weights, [1.0])


def test_a_patched_class_fuse_turns_the_team_rounds_off(monkeypatch):
    plain = Tracker.fuse
    monkeypatch.setattr(Tracker, 'fuse', lambda self, *a, **k: plain(self, *a, **k))
    assert not TeamRounds.supported([Tracker(i, PARAMS, 'gmf') for i in range(3)])


def test_a_row_without_its_own_robot_or_with_a_stranger_is_refused_naming_it():
    team = [Tracker(i, PARAMS, 'gmf') for i in range(3)]
    for t, m in zip(team, _scans(1, 1)[0]):
        t.local_update(m)
    tr = TeamRounds(team)
    with pytest.raises(ValueError, match=r'rows\[1\]: must hold its own robot 1'):
        tr.run_round([{0: 1.0}, {0: 1.0}, {2: 1.0}])
    with pytest.raises(ValueError, match=r'rows\[2\]: robot 7 is not in the team \[0, 1, 2\]'):
        tr.run_round([{0: 1.0}, {1: 1.0}, {2: 0.5, 7: 0.5}])
    with pytest.raises(ValueError, match='rows: expected 3 rows, got 2'):
        tr.run_round([{0: 1.0}, {1: 1.0}])
    # the refused rounds left the state as it was: a valid round still runs
    tr.run_round([{0: 0.5, 1: 0.5}, {0: 0.25, 1: 0.5, 2: 0.25}, {1: 0.5, 2: 0.5}])
    tr.finish()
    assert all(np.isfinite(t.cardinality) for t in team)
