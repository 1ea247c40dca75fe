"""GM-PHD filter against closed forms (Kalman filter, hand-computed weights) and a static scene."""

import numpy as np
import pytest

from mtt_msgs_py.types import GaussianMixture, Measurements
from tracker_node.gmphd import (GMPHDFilter, cap, detection_probability, extract_states, merge,
                                predict, process_noise_matrix, prune, transition_matrix, update)
from tracker_node.params import FilterParams

H = np.hstack([np.eye(2), np.zeros((2, 2))])


def _meas(z, R=np.diag([0.5, 0.8]), position=(0.0, 0.0, 10.0), fov=30.0):
    return Measurements(robot=0, step=0, z=np.asarray(z, dtype=float).reshape(-1, 2), H=H,
                        R=R, position=np.asarray(position, dtype=float), fov_radius=fov)


def _spd(rng, d=4):
    a = rng.normal(size=(d, d))
    return a @ a.T + d * np.eye(d)


def test_single_component_is_the_kalman_filter():
    rng = np.random.default_rng(1)
    m0 = np.array([1.0, -2.0, 0.5, 0.3])
    P0 = _spd(rng)
    F, Q = transition_matrix(1.0), process_noise_matrix(1.0, 0.05)
    R = np.array([[0.7, 0.1], [0.1, 0.4]])
    z = np.array([2.0, -1.5])
    prior = GaussianMixture(np.array([1.0]), m0[None], P0[None])
    pred = predict(prior, F, Q, 1.0, GaussianMixture.empty())
    post = prune(update(pred, _meas(z, R), p_detect=1.0, clutter_rate=0.0), 0.0)
    # closed-form Kalman filter
    mp = F @ m0
    Pp = F @ P0 @ F.T + Q
    S = H @ Pp @ H.T + R
    K = Pp @ H.T @ np.linalg.inv(S)
    mu = mp + K @ (z - H @ mp)
    P = (np.eye(4) - K @ H) @ Pp
    assert len(post) == 1
    np.testing.assert_allclose(pred.means[0], mp, atol=1e-12)
    np.testing.assert_allclose(pred.covs[0], Pp, atol=1e-12)
    np.testing.assert_allclose(post.weights, [1.0], atol=1e-12)
    np.testing.assert_allclose(post.means[0], mu, atol=1e-12)
    np.testing.assert_allclose(post.covs[0], P, atol=1e-12)


def test_update_weights_match_hand_formula():
    rng = np.random.default_rng(2)
    w = np.array([0.7, 0.4, 0.2])
    means = np.array([[0.0, 0.0, 0, 0], [3.0, 1.0, 0, 0], [100.0, 0.0, 0, 0]])   # last: outside FOV
    covs = np.stack([_spd(rng) for _ in range(3)])
    R = np.diag([0.5, 0.8])
    z = np.array([[0.5, -0.2], [2.0, 2.0]])
    pd, lam, fov = 0.9, 3.0, 30.0
    out = update(GaussianMixture(w, means, covs), _meas(z, R, fov=fov), pd, lam)
    kappa = lam / (np.pi * fov ** 2)

    def gauss(x, m, S):
        d = x - m
        return np.exp(-0.5 * d @ np.linalg.solve(S, d)) / (2 * np.pi * np.sqrt(np.linalg.det(S)))

    q = np.array([[gauss(zz, H @ means[i], H @ covs[i] @ H.T + R) for zz in z] for i in range(2)])
    expected_det = (pd * w[:2, None] * q) / (kappa + (pd * w[:2, None] * q).sum(axis=0))
    expected = np.concatenate([[(1 - pd) * w[0], (1 - pd) * w[1], w[2]], expected_det.T.ravel()])
    np.testing.assert_allclose(out.weights, expected, rtol=1e-12, atol=0)


def test_detection_probability_is_zero_outside_fov():
    means = np.array([[0.0, 0.0, 0, 0], [19.9, 0.0, 0, 0], [20.1, 0.0, 0, 0]]) + [5.0, 5.0, 0, 0]
    np.testing.assert_array_equal(detection_probability(means, np.array([5.0, 5.0, 30.0]), 20.0, 0.95),
                                  [0.95, 0.95, 0.0])


def test_merge_moment_matches_and_respects_squared_threshold():
    P = np.eye(4)
    mix = GaussianMixture(np.array([0.6, 0.3, 0.1]),
                          np.array([[0.0, 0, 0, 0], [0.4 * 2 ** 0.5, 0, 0, 0], [0.5 * 2 ** 0.5, 0, 0, 0]]),
                          np.stack([P, P, P]))
    # squared distances from the heaviest with P_i + P_j = 2I: 0.16 and 0.25; U = 0.2 merges
    # only the first
    out = merge(mix, 0.2)
    assert len(out) == 2
    np.testing.assert_allclose(out.weights, [0.9, 0.1])
    m = (0.6 * 0.0 + 0.3 * 0.4 * 2 ** 0.5) / 0.9
    np.testing.assert_allclose(out.means[0], [m, 0, 0, 0])
    exp_cov = P.copy()
    exp_cov[0, 0] += (0.6 * m ** 2 + 0.3 * (0.4 * 2 ** 0.5 - m) ** 2) / 0.9
    np.testing.assert_allclose(out.covs[0], exp_cov)
    assert np.isclose(out.total_weight, mix.total_weight)


def test_prune_and_cap_keep_the_heaviest_and_the_mass():
    rng = np.random.default_rng(3)
    w = rng.random(10)
    mix = GaussianMixture(w, rng.normal(size=(10, 4)) * 10, np.repeat(np.eye(4)[None], 10, 0))
    pruned = prune(mix, 0.2)
    np.testing.assert_array_equal(pruned.weights, w[w > 0.2])
    capped = cap(pruned, 3)
    heaviest = np.argsort(-pruned.weights)[:3]
    np.testing.assert_array_equal(capped.means, pruned.means[heaviest])
    # the kept components carry the whole mass, in proportion to their weights
    np.testing.assert_allclose(capped.weights, pruned.weights[heaviest] * pruned.total_weight
                               / pruned.weights[heaviest].sum(), rtol=1e-12)


def test_extract_states_repeats_heavy_components():
    mix = GaussianMixture(np.array([0.4, 1.8, 0.7]), np.arange(12.0).reshape(3, 4),
                          np.repeat(np.eye(4)[None], 3, 0))
    np.testing.assert_array_equal(extract_states(mix)[:, 0], [4.0, 4.0, 8.0])


def test_no_nan_when_every_likelihood_underflows():
    mix = GaussianMixture(np.array([1.0]), np.zeros((1, 4)), 1e-3 * np.eye(4)[None])
    out = update(mix, _meas([[25.0, 25.0]], fov=50.0), 0.95, 0.0)
    assert np.all(np.isfinite(out.weights)) and np.all(np.isfinite(out.means))


@pytest.mark.parametrize('clutter_rate', [0.0, 3.0], ids=['no-clutter', 'clutter'])
def test_static_scene_converges_to_true_cardinality(clutter_rate):
    rng = np.random.default_rng(4)
    params = FilterParams(process_noise=0.01, clutter_rate=clutter_rate)
    truth = np.array([[-42.0, -44.0], [44.0, -40.0], [40.0, 45.0]])
    R = 0.5 * np.eye(2)
    pos, fov = np.array([0.0, 0.0, 50.0]), 75.0
    filt = GMPHDFilter(params)
    mix = GaussianMixture.empty()
    cards = []
    for k in range(40):
        det = rng.random(3) < params.p_detect
        z = truth[det] + rng.multivariate_normal(np.zeros(2), R, det.sum())
        nc = rng.poisson(clutter_rate)
        r, th = fov * np.sqrt(rng.random(nc)), 2 * np.pi * rng.random(nc)
        z = np.vstack([z, np.c_[r * np.cos(th), r * np.sin(th)]])
        mix = filt.step(mix, Measurements(0, k, z, H, R, pos, fov))
        cards.append(mix.total_weight)
    assert abs(np.mean(cards[-10:]) - 3.0) < 0.5
    heavy = mix.means[mix.weights > 0.5, :2]
    assert len(heavy) == 3
    d = np.linalg.norm(heavy[:, None] - truth[None], axis=2).min(axis=0)
    assert np.all(d < 1.5)


def _merge_reference(mix, U):
    """Vo & Ma Table II written out literally (brute force, one leader at a time), with the
    symmetric distance (P_i + P_j) of :func:`tracker_node.gmphd.merge`."""
    w, mu, P = mix.weights, mix.means, mix.covs
    left = list(range(len(w)))
    out = []
    while left:
        j = max(left, key=lambda i: (w[i], -i))
        grp = [i for i in left if (mu[i] - mu[j]) @ np.linalg.solve(P[i] + P[j], mu[i] - mu[j]) <= U]
        left = [i for i in left if i not in grp]
        tw = w[grp].sum()
        m = (w[grp, None] * mu[grp]).sum(0) / tw
        c = sum(w[i] * (P[i] + np.outer(m - mu[i], m - mu[i])) for i in grp) / tw
        out.append((tw, m, c))
    return out


@pytest.mark.parametrize('U', [0.2, 4.0], ids=['U0.2', 'U4'])
def test_merge_matches_brute_force_table_ii(U):
    rng = np.random.default_rng(5)
    m = 80
    centres = rng.uniform(-20, 20, (12, 4))
    mu = centres[rng.integers(0, 12, m)] + rng.normal(0, 0.4, (m, 4))
    covs = np.stack([_spd(rng) * rng.uniform(0.2, 2.0) for _ in range(m)])
    mix = GaussianMixture(rng.uniform(0.01, 1.0, m), mu, covs)
    out = merge(mix, U)
    ref = _merge_reference(mix, U)
    assert len(out) == len(ref) < m
    for k, (tw, mm, c) in enumerate(ref):
        assert out.weights[k] == pytest.approx(tw, rel=1e-12)
        np.testing.assert_allclose(out.means[k], mm, atol=1e-10)
        np.testing.assert_allclose(out.covs[k], c, atol=1e-10)
