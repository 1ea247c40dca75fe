"""Sensor model: FOV gating, detection probability, noise covariance, clutter."""

import math

import numpy as np
import pytest

from sim_world.config import SensorConfig
from sim_world.sensors import H, measure, measure_with_sources

POS = np.array([5.0, -3.0, 40.0])


def test_noise_covariance_matches_R():
    rng = np.random.default_rng(21)
    R = np.array([[2.0, 0.6], [0.6, 0.5]])
    cfg = SensorConfig(p_detect=1.0, clutter_rate=0.0, fov_radius=20.0)
    states = np.hstack([rng.uniform(-8, 8, size=(500, 2)) + POS[:2], rng.normal(size=(500, 2))])
    res = []
    for k in range(40):
        meas, src = measure_with_sources(0, k, states, POS, R, cfg, rng)
        assert len(src) == len(states) and sorted(src) == list(range(len(states)))
        res.append(meas.z - states[src] @ H.T)
    res = np.vstack(res)  # 20000 residuals
    np.testing.assert_allclose(res.mean(axis=0), 0.0, atol=4 * math.sqrt(2.0 / len(res)))
    # sample covariance: standard error of each entry is about sqrt((R_ii R_jj + R_ij^2) / N)
    tol = 4 * np.sqrt((np.outer(np.diag(R), np.diag(R)) + R ** 2) / len(res))
    assert np.all(np.abs(np.cov(res.T) - R) < tol)


def test_no_detection_outside_fov_and_pd_inside():
    rng = np.random.default_rng(22)
    cfg = SensorConfig(p_detect=0.7, clutter_rate=0.0, fov_radius=15.0)
    states = np.hstack([rng.uniform(-50, 50, size=(400, 2)), np.zeros((400, 2))])
    inside = np.linalg.norm(states[:, :2] - POS[:2], axis=1) <= 15.0
    hits = np.zeros(400)
    trials = 300
    for k in range(trials):
        _, src = measure_with_sources(1, k, states, POS, np.eye(2) * 1e-4, cfg, rng)
        assert np.all(src >= 0)
        assert inside[src].all()                 # never detected outside the FOV
        assert len(np.unique(src)) == len(src)   # at most one return per target
        hits[src] += 1
    n_in = inside.sum() * trials
    rate = hits[inside].sum() / n_in
    assert abs(rate - 0.7) < 4 * math.sqrt(0.7 * 0.3 / n_in)


def test_clutter_poisson_and_uniform_in_disc():
    rng = np.random.default_rng(23)
    cfg = SensorConfig(p_detect=1.0, clutter_rate=3.0, fov_radius=12.0)
    counts, r2 = [], []
    for k in range(3000):
        meas = measure(2, k, np.zeros((0, 4)), POS, np.eye(2), cfg, rng)
        counts.append(len(meas.z))
        d2 = ((meas.z - POS[:2]) ** 2).sum(axis=1) / cfg.fov_radius ** 2
        assert np.all(d2 <= 1.0 + 1e-12)       # clutter inside the disc
        r2.extend(d2)
    counts = np.array(counts)
    assert abs(counts.mean() - 3.0) < 4 * math.sqrt(3.0 / counts.size)
    # uniform over a disc: (r / d)^2 ~ U(0, 1)
    r2 = np.array(r2)
    assert abs(r2.mean() - 0.5) < 4 * math.sqrt(1 / 12 / r2.size)
    ecdf = np.sort(r2)
    assert np.abs(ecdf - (np.arange(1, r2.size + 1) / r2.size)).max() < 1.63 / math.sqrt(r2.size) + 1 / r2.size


def test_measurements_carry_the_sensor_model():
    rng = np.random.default_rng(24)
    R = np.array([[3.0, 0.0], [0.0, 4.0]])
    meas, src = measure_with_sources(3, 9, np.array([[5.0, -3.0, 1.0, 0.0]]), POS, R,
                                     SensorConfig(p_detect=1.0, clutter_rate=5.0), rng)
    assert meas.robot == 3 and meas.step == 9 and meas.fov_radius == 20.0
    np.testing.assert_array_equal(meas.R, R)
    np.testing.assert_array_equal(meas.H, H)
    np.testing.assert_array_equal(meas.position, POS)
    assert (src == 0).sum() == 1 and (src == -1).sum() == len(src) - 1


def test_p_detect_zero_sees_only_clutter():
    rng = np.random.default_rng(25)
    states = np.array([[5.0, -3.0, 0.0, 0.0]] * 10)
    _, src = measure_with_sources(0, 0, states, POS, np.eye(2), SensorConfig(p_detect=0.0, clutter_rate=0.0), rng)
    assert src.size == 0


def test_bad_sensor_config():
    with pytest.raises(ValueError, match='p_detect'):
        SensorConfig(p_detect=1.01)
    with pytest.raises(ValueError, match='R'):
        SensorConfig(R=((1.0, 0.0), (0.0, -1.0)))
