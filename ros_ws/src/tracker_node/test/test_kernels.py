"""The compiled kernels against their numpy references, on identical inputs, to 1e-9.

The numpy functions of ``tracker_node.gmphd``, ``tracker_node.assignment``,
``tracker_node.association``, ``tracker_node.coverage`` and the fusion rules' numpy methods are the oracle: random cases, edge cases (empty mixtures, one
component, nothing detectable, contested assignments, ties, components exactly at the merge
threshold, the cap). Recorded inputs of paper-preset runs are replayed in
``tests/test_kernels_runs.py``.
"""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from mtt_msgs_py.types import GaussianMixture, Measurements
from tracker_node import association, coverage, fusion_rules, gmphd, kernels
from tracker_node.assignment import min_cost_assignment
from tracker_node.params import FilterParams
from tracker_node.tracker import Tracker

H = np.hstack([np.eye(2), np.zeros((2, 2))])
RTOL = 1e-9
ATOL = 1e-12


def assert_mixture_close(got: GaussianMixture, ref: GaussianMixture) -> None:
    """Same number of components, weights, means and covariances within 1e-9 (relative)."""
    assert len(got) == len(ref)
    np.testing.assert_allclose(got.weights, ref.weights, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(got.means, ref.means, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(got.covs, ref.covs, rtol=RTOL, atol=ATOL)


def _spd(rng, m, scale):
    """``m`` random SPD 4x4 matrices with eigenvalues of order ``scale``."""
    a = rng.normal(size=(m, 4, 4)) * np.sqrt(scale)
    return a @ np.swapaxes(a, 1, 2) / 4.0 + 0.05 * scale * np.eye(4)


def _scene_mixture(rng, m, spread=25.0):
    """Tight (tracked) and diffuse (birth-like) components scattered around an FOV at the origin."""
    means = np.c_[rng.uniform(-spread, spread, (m, 2)), rng.normal(0.0, 1.0, (m, 2))]
    scale = np.where(rng.random(m) < 0.3, rng.uniform(20.0, 200.0, m), rng.uniform(0.2, 3.0, m))
    covs = _spd(rng, m, 1.0) * scale[:, None, None]
    return GaussianMixture.unchecked(rng.uniform(1e-4, 1.0, m), means, covs)


def _clustered_mixture(rng, m, clusters):
    """Components in a few tight clusters, so that many pairs fall under the merge threshold."""
    centres = rng.uniform(-30.0, 30.0, (clusters, 4))
    which = rng.integers(0, clusters, m)
    covs = _spd(rng, m, 1.0)
    means = centres[which] + rng.normal(0.0, 0.4, (m, 4))
    return GaussianMixture.unchecked(rng.uniform(0.01, 1.0, m), means, covs)


def _meas(rng, q, fov=20.0, position=(0.0, 0.0, 20.0), R=None):
    z = rng.uniform(-fov, fov, (q, 2))
    R = np.array([[1.0, 0.2], [0.2, 0.8]]) if R is None else R
    return Measurements(0, 0, z, H, R, np.asarray(position, dtype=float), fov)


# -- coverage ---------------------------------------------------------------------------------------

def test_i0e_kernel_equals_numpy_on_both_series():
    z = np.concatenate([np.linspace(0.0, 40.0, 801), [19.999999, 20.0, 20.000001, 1e3, 1e6]])
    np.testing.assert_allclose(kernels.i0e(z), coverage.i0e(z), rtol=1e-13)


def test_disc_coverage_kernel_equals_numpy():
    rng = np.random.default_rng(1)
    dist = np.r_[rng.uniform(0.0, 60.0, 400), 0.0, 20.0]
    var = np.r_[rng.uniform(0.01, 400.0, 400), 1.0, 1.0]
    got = kernels.disc_coverage(dist, var, 20.0, coverage._NODES, coverage._WEIGHTS)
    np.testing.assert_allclose(got, coverage.disc_coverage(dist, var, 20.0), rtol=RTOL, atol=ATOL)


def test_detection_probability_kernel_equals_numpy():
    rng = np.random.default_rng(2)
    mix = _scene_mixture(rng, 300, spread=60.0)
    pos = np.array([3.0, -2.0, 20.0])
    got = kernels.detection_probability(mix.means, mix.covs, pos, 20.0, 0.95, coverage._NODES, coverage._WEIGHTS)
    ref = gmphd.detection_probability(mix.means, pos, 20.0, 0.95, mix.covs)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    assert (ref == 0.0).any() and (ref == 0.95).any() and ((ref > 0) & (ref < 0.95)).any()


# -- update -----------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', range(6))
def test_update_kernel_equals_numpy_on_random_scenes(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(8):
        mix = _scene_mixture(rng, int(rng.integers(1, 60)))
        meas = _meas(rng, int(rng.integers(0, 12)), position=(rng.uniform(-5, 5), rng.uniform(-5, 5), 20.0))
        clutter = float(rng.uniform(0.0, 5.0))
        ref = gmphd.update(mix, meas, 0.95, clutter)
        got = gmphd.update(mix, meas, 0.95, clutter, 'compiled')
        assert_mixture_close(got, ref)


def test_update_kernel_edge_cases():
    rng = np.random.default_rng(3)
    empty = GaussianMixture.empty()
    for mix, meas in [
        (empty, _meas(rng, 4)),                                            # no component
        (_scene_mixture(rng, 5), _meas(rng, 0)),                           # no measurement
        (_scene_mixture(rng, 1, spread=5.0), _meas(rng, 1)),               # one of each
        (GaussianMixture.unchecked(np.ones(3), np.array([[200.0, 0, 0, 0]] * 3),
                                   np.repeat(np.eye(4)[None], 3, axis=0)), _meas(rng, 3)),   # nothing detectable
    ]:
        for clutter in (0.0, 2.0):
            assert_mixture_close(gmphd.update(mix, meas, 0.95, clutter, 'compiled'),
                                 gmphd.update(mix, meas, 0.95, clutter))


def test_update_kernel_with_zero_clutter_and_underflowing_likelihoods():
    # every likelihood underflows to 0 and kappa = 0: the denominator is 0, the weights 0, no NaN
    mix = GaussianMixture.unchecked(np.array([0.5]), np.array([[0.0, 0.0, 0.0, 0.0]]), (1e-4 * np.eye(4))[None])
    meas = Measurements(0, 0, np.array([[15.0, 15.0]]), H, 1e-4 * np.eye(2), np.zeros(3), 30.0)
    got = gmphd.update(mix, meas, 0.9, 0.0, 'compiled')
    assert_mixture_close(got, gmphd.update(mix, meas, 0.9, 0.0))
    assert np.all(np.isfinite(got.weights))


def test_update_accepts_read_only_and_strided_inputs():
    # decoded messages give read-only buffers; slices give strided views
    rng = np.random.default_rng(4)
    mix = _scene_mixture(rng, 10, spread=10.0)
    big = np.zeros((10, 8))
    big[:, ::2] = mix.means
    ro_w = mix.weights.copy()
    ro_w.setflags(write=False)
    strided = GaussianMixture.unchecked(ro_w, big[:, ::2], mix.covs)
    meas = _meas(rng, 3)
    assert_mixture_close(gmphd.update(strided, meas, 0.95, 2.0, 'compiled'), gmphd.update(mix, meas, 0.95, 2.0))


def test_unknown_kernel_is_refused_with_its_name():
    with pytest.raises(ValueError, match="kernel: expected one of .*'numba'"):
        gmphd.update(GaussianMixture.empty(), _meas(np.random.default_rng(0), 1), 0.9, 1.0, 'numba')
    with pytest.raises(ValueError, match='kernel'):
        min_cost_assignment(np.zeros((2, 2)), kernel='fast')
    with pytest.raises(ValueError, match="kernel: expected one of \\('numpy', 'compiled'\\), got 'C'"):
        FilterParams(kernel='C')


# -- merge, prune, cap ------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', range(6))
def test_merge_kernel_equals_numpy(seed):
    rng = np.random.default_rng(200 + seed)
    merged = 0
    for trial in range(12):
        m = int(rng.integers(2, 24)) if trial % 2 else int(rng.integers(25, 160))   # both numpy paths
        mix = _clustered_mixture(rng, m, int(rng.integers(1, 8)))
        for U in (0.2, 2.0, 13.0):
            ref = gmphd.merge(mix, U)
            assert_mixture_close(gmphd.merge(mix, U, 'compiled'), ref)
            merged += len(ref) < m
    assert merged >= 20                      # the cases do merge


def test_merge_kernel_edge_cases():
    rng = np.random.default_rng(5)
    one = _scene_mixture(rng, 1)
    cases = [GaussianMixture.empty(), one]
    # equal weights (ties by index), identical components, a zero-weight group
    P = np.repeat(np.eye(4)[None], 4, axis=0)
    cases.append(GaussianMixture.unchecked(np.full(4, 0.5), np.zeros((4, 4)), P))
    cases.append(GaussianMixture.unchecked(np.array([0.0, 0.0, 1.0]), np.array([[0.0] * 4, [0.1, 0, 0, 0], [50.0, 0, 0, 0]]),
                                           np.repeat(np.eye(4)[None], 3, axis=0)))
    for mix in cases:
        for U in (0.0, 0.2, 4.0):
            assert_mixture_close(gmphd.merge(mix, U, 'compiled'), gmphd.merge(mix, U))


def test_merge_kernel_at_the_threshold_exactly():
    # P_a + P_b = I and a difference of 0.5 along x: d^2 = 0.25 exactly, so U = 0.25 merges
    # (d^2 <= U) and the next float below does not, in both implementations
    P = np.repeat((0.5 * np.eye(4))[None], 2, axis=0)
    mix = GaussianMixture.unchecked(np.array([0.6, 0.3]), np.array([[0.0, 0, 0, 0], [0.5, 0, 0, 0]]), P)
    for U, groups in ((0.25, 1), (np.nextafter(0.25, 0.0), 2)):
        ref = gmphd.merge(mix, U)
        got = gmphd.merge(mix, U, 'compiled')
        assert len(ref) == groups
        assert_mixture_close(got, ref)


@pytest.mark.parametrize('reduce_undetected', [True, False])
def test_reduce_parts_kernel_equals_numpy(reduce_undetected):
    rng = np.random.default_rng(6 + reduce_undetected)
    for trial in range(30):
        d_part = _clustered_mixture(rng, int(rng.integers(0, 120)), 6)
        u_part = _scene_mixture(rng, int(rng.integers(0, 40)))
        # some weights under the prune threshold
        d_part.weights[rng.random(len(d_part)) < 0.2] = 1e-8
        params = FilterParams(max_components=int(rng.integers(1, 130)), merge_threshold=float(rng.choice([0.2, 2.0])),
                              prune_threshold=1e-6)
        ref_mix, ref_flags = gmphd.reduce_parts(d_part, u_part, dataclasses.replace(params, kernel='numpy'),
                                                reduce_undetected)
        got_mix, got_flags = gmphd.reduce_parts(d_part, u_part, params, reduce_undetected)
        assert params.kernel == 'compiled'
        assert_mixture_close(got_mix, ref_mix)
        np.testing.assert_array_equal(got_flags, ref_flags)


@pytest.mark.parametrize('reduce_undetected', [True, False])
def test_update_reduce_kernel_equals_the_numpy_update_then_reduction(reduce_undetected):
    rng = np.random.default_rng(16 + reduce_undetected)
    for trial in range(25):
        mix = _scene_mixture(rng, int(rng.integers(0, 60)), spread=15.0)
        flags = rng.random(len(mix)) < 0.5
        meas = _meas(rng, int(rng.integers(0, 9)), position=(float(rng.normal(0, 5)), float(rng.normal(0, 5)), 20.0))
        params = FilterParams(max_components=int(rng.integers(5, 200)), merge_threshold=float(rng.choice([0.2, 4.0])))
        ref, ref_flags = gmphd.reduce_partitioned(
            *gmphd.update_partitioned(mix, flags, meas, params.p_detect, params.clutter_rate, 'numpy'),
            dataclasses.replace(params, kernel='numpy'), reduce_undetected)
        got, got_flags = gmphd.update_reduce_partitioned(mix, flags, meas, params, reduce_undetected)
        assert params.kernel == 'compiled'
        assert_mixture_close(got, ref)
        np.testing.assert_array_equal(got_flags, ref_flags)
        # the numpy route of the same function is the composition itself
        num, num_flags = gmphd.update_reduce_partitioned(mix, flags, meas, dataclasses.replace(params, kernel='numpy'),
                                                         reduce_undetected)
        assert_mixture_close(num, ref)
        np.testing.assert_array_equal(num_flags, ref_flags)


def test_cap_and_reduce_mixture_kernels_equal_numpy():
    rng = np.random.default_rng(8)
    for trial in range(20):
        mix = _clustered_mixture(rng, int(rng.integers(0, 80)), 10)
        if trial % 3 == 0 and len(mix):
            mix.weights[: len(mix) // 2] = 0.25       # ties at the cut
        for cap in (1, 5, 40, 100):
            assert_mixture_close(gmphd.cap(mix, cap, 'compiled'), gmphd.cap(mix, cap))
        num = FilterParams(kernel='numpy', max_components=20)
        assert_mixture_close(gmphd.reduce_mixture(mix, FilterParams(max_components=20)), gmphd.reduce_mixture(mix, num))


def test_cap_kernel_with_all_kept_weights_zero():
    mix = GaussianMixture.unchecked(np.zeros(5), np.zeros((5, 4)), np.repeat(np.eye(4)[None], 5, axis=0))
    assert_mixture_close(gmphd.cap(mix, 2, 'compiled'), gmphd.cap(mix, 2))


def test_filter_step_with_both_kernels():
    rng = np.random.default_rng(9)
    comp, ref = gmphd.GMPHDFilter(FilterParams()), gmphd.GMPHDFilter(FilterParams(kernel='numpy'))
    a = b = GaussianMixture.empty()
    truth = np.array([[5.0, 3.0], [-8.0, 2.0], [0.0, -12.0]])
    for k in range(15):
        z = np.vstack([truth + rng.normal(0, 0.7, truth.shape), rng.uniform(-20, 20, (2, 2))])
        meas = Measurements(0, k, z, H, 0.5 * np.eye(2), np.array([0.0, 0.0, 20.0]), 20.0)
        a, b = comp.step(a, meas), ref.step(b, meas)
        assert_mixture_close(a, b)
    assert 2.5 < a.total_weight < 3.5


# -- assignment ----------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', range(4))
def test_assignment_kernel_gives_the_same_matching(seed):
    # the same steps and tie-breaking: identical rows and columns, ties and contested rows included
    rng = np.random.default_rng(300 + seed)
    for trial in range(300):
        r, c = (int(v) for v in rng.integers(1, 14, size=2))
        kind = trial % 3
        if kind == 0:
            cost = rng.integers(0, 3, size=(r, c)).astype(float)            # many ties
        elif kind == 1:
            cost = rng.normal(size=(r, c))
        else:
            # contested: every row prefers the same column
            cost = rng.uniform(1.0, 2.0, size=(r, c))
            cost[:, int(rng.integers(0, c))] = 0.0
        ref_r, ref_c = min_cost_assignment(cost)
        got_r, got_c = min_cost_assignment(cost, kernel='compiled')
        np.testing.assert_array_equal(got_r, ref_r)
        np.testing.assert_array_equal(got_c, ref_c)


def test_assignment_kernel_edge_cases():
    for cost in (np.zeros((0, 3)), np.zeros((2, 0)), np.array([[4.0]]), np.zeros((3, 3)), np.ones((1, 5)), np.ones((5, 1))):
        ref = min_cost_assignment(cost)
        got = min_cost_assignment(cost, kernel='compiled')
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
    with pytest.raises(ValueError, match='finite'):
        min_cost_assignment(np.array([[np.inf]]), kernel='compiled')


# -- gated assignment and fusion rounds ----------------------------------------------------------

def _tracked_mixture(rng, m, centres, jitter=0.6, scale=1.0):
    """One component near each of ``m`` of the ``centres`` (a robot's view of tracked targets)."""
    pick = rng.choice(len(centres), size=m, replace=False)
    means = centres[pick] + rng.normal(0.0, jitter, (m, 4))
    covs = _spd(rng, m, scale) * rng.uniform(0.3, 3.0, m)[:, None, None]
    return GaussianMixture.unchecked(rng.uniform(0.05, 1.0, m), means, covs)


def _same_matching(a, b, gate):
    ref = association.gated_assignment(a.means, a.covs, b.means, b.covs, gate)
    got = association.gated_assignment(a.means, a.covs, b.means, b.covs, gate, kernel='compiled')
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    return ref


@pytest.mark.parametrize('seed', range(4))
def test_gated_assignment_kernel_gives_the_same_matching(seed):
    rng = np.random.default_rng(500 + seed)
    contested = 0
    for trial in range(150):
        centres = np.c_[rng.uniform(-30.0, 30.0, (40, 2)), rng.normal(0.0, 1.0, (40, 2))]
        if trial % 3 == 0:
            # clustered targets: many components have several candidates inside the gate
            centres[:, :2] = rng.uniform(-4.0, 4.0, (40, 2))
        a = _tracked_mixture(rng, int(rng.integers(0, 25)), centres)
        b = _tracked_mixture(rng, int(rng.integers(0, 25)), centres)
        gate = float(rng.choice([4.0, 16.0, 40.0]))
        _same_matching(a, b, gate)
        if len(a) and len(b):
            ok = association.pairwise_mahalanobis2(a.means, a.covs, b.means, b.covs) <= gate
            contested += bool(ok.sum(axis=0).max() > 1 or ok.sum(axis=1).max() > 1)
    assert contested >= 20


def test_gated_assignment_kernel_edge_cases():
    rng = np.random.default_rng(7)
    one = _scene_mixture(rng, 1)
    empty = GaussianMixture.empty()
    for a, b in ((empty, one), (one, empty), (empty, empty), (one, one)):
        _same_matching(a, b, 16.0)
    # a pair exactly at the gate is admissible, as in the reference (d^2 <= gate)
    b = GaussianMixture.unchecked(np.ones(1), np.array([[3.0, 4.0, 0.0, 0.0]]), 0.5 * np.eye(4)[None])
    a = GaussianMixture.unchecked(np.ones(1), np.zeros((1, 4)), 0.5 * np.eye(4)[None])
    assert len(_same_matching(a, b, 25.0)[0]) == 1
    assert len(_same_matching(a, b, np.nextafter(25.0, 0.0))[0]) == 0
    # more rows than columns, all contesting one column
    a = GaussianMixture.unchecked(np.ones(4), rng.normal(0.0, 0.1, (4, 4)), _spd(rng, 4, 1.0))
    b = GaussianMixture.unchecked(np.ones(1), np.zeros((1, 4)), np.eye(4)[None])
    assert len(_same_matching(a, b, 16.0)[0]) == 1
    assert len(_same_matching(b, a, 16.0)[0]) == 1
    # a far pair whose trace bound is loose: a thin covariance along the difference
    thin = np.diag([400.0, 1e-3, 1e-3, 1e-3])[None]
    a = GaussianMixture.unchecked(np.ones(1), np.array([[30.0, 0.0, 0.0, 0.0]]), thin)
    assert len(_same_matching(a, GaussianMixture.unchecked(np.ones(1), np.zeros((1, 4)), thin), 16.0)[0]) == 1


def _neighbours(rng, centres, k, sizes):
    weights = rng.dirichlet(np.ones(k + 1))
    return float(weights[0]), [(float(weights[j + 1]), _tracked_mixture(rng, int(sizes[j]), centres))
                               for j in range(k)]


@pytest.mark.parametrize('name', ['gmf', 'amf'])
@pytest.mark.parametrize('seed', range(3))
def test_fusion_kernel_equals_the_rule(name, seed):
    rule = fusion_rules.rule(name).rule
    rng = np.random.default_rng(700 + seed)
    for trial in range(60):
        centres = np.c_[rng.uniform(-30.0, 30.0, (30, 2)), rng.normal(0.0, 1.0, (30, 2))]
        if trial % 4 == 0:
            centres[:, :2] = rng.uniform(-5.0, 5.0, (30, 2))
        k = int(rng.integers(0, 4))
        own_w, neighbours = _neighbours(rng, centres, k, rng.integers(0, 15, size=k))
        own = _tracked_mixture(rng, int(rng.integers(0, 15)), centres)
        ref = rule.fuse(own, own_w, neighbours, 16.0, 'numpy')
        assert_mixture_close(rule.fuse(own, own_w, neighbours, 16.0, 'compiled'), ref)


@pytest.mark.parametrize('name', ['gmf', 'amf'])
def test_fusion_kernel_edge_cases(name):
    rule = fusion_rules.rule(name).rule
    rng = np.random.default_rng(11)
    centres = np.c_[rng.uniform(-30.0, 30.0, (10, 2)), np.zeros((10, 2))]
    own = _tracked_mixture(rng, 4, centres)
    other = _tracked_mixture(rng, 5, centres)
    empty = GaussianMixture.empty()
    cases = [
        (own, 1.0, []),                                          # no neighbour
        (empty, 0.5, [(0.5, other)]),                            # no own T-GC: all new groups
        (own, 0.5, [(0.5, empty)]),                              # a neighbour without T-GCs
        (own, 0.4, [(0.0, other), (0.6, other)]),                # a zero weight is skipped
        (own, 0.4, [(float('nan'), other), (0.6, other)]),       # so is NaN
        (own.take(np.array([0])), 0.5, [(0.5, own.take(np.array([0])))]),   # one against itself
        (empty, 1.0, []),
    ]
    for own_c, w, nb in cases:
        assert_mixture_close(rule.fuse(own_c, w, nb, 16.0, 'compiled'), rule.fuse(own_c, w, nb, 16.0, 'numpy'))


def _trackers_after_local_updates(kernel, fusion, rng_seed=21):
    """Three trackers of one scene (shared targets, shifted FOVs) after fifteen local steps."""
    rng = np.random.default_rng(rng_seed)
    truth = np.array([[5.0, 3.0], [-8.0, 2.0], [0.0, -12.0], [12.0, 9.0]])
    births = tuple((float(x), float(y), 0.0, 0.0) for x, y in truth)   # born where the targets are
    trackers = [Tracker(i, FilterParams(kernel=kernel, birth_means=births), fusion) for i in range(3)]
    for k in range(15):
        for i, t in enumerate(trackers):
            z = np.vstack([truth + rng.normal(0, 0.7, truth.shape), rng.uniform(-20, 20, (2, 2))])
            t.local_update(Measurements(i, k, z, H, 0.5 * np.eye(2), np.array([2.0 * i, 0.0, 20.0]), 20.0))
    return trackers


@pytest.mark.parametrize('fusion', ['gmf', 'amf'])
def test_a_compiled_round_is_one_fusion_round_call_equal_to_the_numpy_round(fusion, monkeypatch):
    calls = []
    round_kernel = kernels.fusion_round

    def counted(*args):
        calls.append(args[0])
        return round_kernel(*args)

    monkeypatch.setattr(kernels, 'fusion_round', counted)
    out = {}
    for kernel in ('numpy', 'compiled'):
        trackers = _trackers_after_local_updates(kernel, fusion)
        packets = {j: trackers[j].packet(15, 0, 0) for j in (0, 2)}
        trackers[1].fuse({0: 0.3, 1: 0.4, 2: 0.3}, packets)
        out[kernel] = trackers[1]
    assert calls == [kernels.ROUND_RULES[fusion_rules.rule(fusion).rule.compiled_kernel]]
    assert_mixture_close(out['compiled'].intensity, out['numpy'].intensity)
    np.testing.assert_array_equal(out['compiled']._tgc_idx, out['numpy']._tgc_idx)
    assert len(out['numpy'].tgcs) >= 3


def test_fusion_round_refuses_an_unknown_rule_code():
    e1, e2, e3 = np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4, 4))
    with pytest.raises(ValueError, match='rule'):
        kernels.fusion_round(7, np.ones(1), np.zeros((1, 4)), np.eye(4)[None].copy(), np.ones(1, dtype=bool),
                             np.zeros(1, dtype=np.intp), e1, e2, e3, np.zeros(2, dtype=np.intp), np.ones(1), 0.5,
                             16.0, 1e-5, 4.0, 100, 1.0)


def test_kernel_signatures_are_frozen():
    # no compilation for other types inside a run: a wrong dtype is refused, not compiled
    with pytest.raises(TypeError):
        kernels.augment_all_rows(np.zeros((2, 2), dtype=np.float32))
    with pytest.raises(ValueError, match='rows'):
        kernels.augment_all_rows(np.zeros((3, 2)))


# -- the process ------------------------------------------------------------------------------------

#: A subprocess's compiled tracker (as a ROS tracker process imports it) and one scan ``scan``.
_TRACKER = ('import sys, numpy as np, tracker_node.tracker_ros; '
            'from tracker_node.tracker import Tracker; from tracker_node.params import FilterParams; '
            'from mtt_msgs_py.types import Measurements; '
            't = Tracker(0, FilterParams(kernel="compiled")); '
            'H = np.hstack([np.eye(2), np.zeros((2, 2))]); '
            'scan = Measurements(0, 0, np.array([[1.0, 2.0]]), H, np.eye(2), np.zeros(3), 20.0); ')


def test_a_compiled_tracker_does_not_import_scipy():
    code = (_TRACKER + 't.local_update(scan); '
            'assert "tracker_node.kernels" in sys.modules and "numba" in sys.modules; '
            'bad = sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy.")); '
            'print(bad); sys.exit(1 if bad else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr


def test_a_trackers_first_step_imports_nothing():
    # whatever the kernels' dispatch needs (numba's typeof reads numpy.ma) is imported with the
    # module, not inside a node's first step, where thirty trackers would each pay it
    code = (_TRACKER + 'before = set(sys.modules); t.local_update(scan); t.fuse({0: 1.0}, {}); '
            'new = sorted(set(sys.modules) - before); print(new); sys.exit(1 if new else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr


def test_scipy_imports_after_the_kernels():
    # hiding scipy from numba's optional imports must not hide it from the rest of the process
    code = ('import sys, tracker_node.kernels; assert "scipy" not in sys.modules; '
            'import scipy.special; print(scipy.special.i0e(1.0))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_in_place_4x4_algebra_equals_numpy_and_falls_back_off_positive_definite():
    # _chol4 and the helpers built on it against numpy's Cholesky, inverse and log-determinant;
    # a matrix that is not positive definite takes the general (LU) route, as numpy.linalg.inv does
    rng = np.random.default_rng(8)
    A = rng.normal(size=(6, 4, 4))
    spd = np.einsum('nij,nkj->nik', A, A) + 0.5 * np.eye(4)
    indefinite = np.array([np.diag([2.0, -1.0, 3.0, 0.5]), np.diag([1.0, 1.0, 1.0, -1e-3])])
    for stack in (spd, indefinite):
        out = np.zeros_like(stack)
        for g in range(len(stack)):
            logdet = kernels._spd_inverse_at(stack, g, out, g)
            np.testing.assert_allclose(out[g], np.linalg.inv(stack[g]), rtol=1e-10, atol=1e-12)
            assert logdet == pytest.approx(np.linalg.slogdet(stack[g])[1], rel=1e-12, abs=1e-12)
    for P in spd:
        ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = kernels._cholesky4(P)
        L = np.array([[l00, 0, 0, 0], [l10, l11, 0, 0], [l20, l21, l22, 0], [l30, l31, l32, l33]])
        assert ok
        np.testing.assert_allclose(L, np.linalg.cholesky(P), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose([r0, r1, r2, r3], 1.0 / np.diag(L), rtol=1e-15)
    x = rng.normal(size=4)
    for a in range(3):
        ok, q, logdet = kernels._quad4_pair(spd, a, spd, a + 1, *x)
        S = spd[a] + spd[a + 1]
        assert ok and q == pytest.approx(x @ np.linalg.solve(S, x), rel=1e-12)
        assert logdet == pytest.approx(np.linalg.slogdet(S)[1], rel=1e-12)
    assert not kernels._quad4_pair(indefinite, 0, indefinite, 0, *x)[0]
