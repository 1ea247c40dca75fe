"""True targets: birth statistics, corners and headings, CV motion, survival and exits."""

import math

import numpy as np
import pytest

from sim_world.config import TargetsConfig, WorldConfig
from sim_world.targets import TargetPopulation, cv_model


@pytest.fixture
def population(world_scenario):
    """``population(seed, **targets)``: the paper world's target population with ``targets`` changed."""
    return lambda seed=0, **targets: _population(world_scenario('paper'), seed, **targets)


def _population(s, seed=0, **targets):
    cfg = TargetsConfig(**{**s.targets.__dict__, **targets})
    a, b = np.random.SeedSequence(seed).spawn(2)
    return s.world, cfg, TargetPopulation(s.world, cfg, np.random.default_rng(a), np.random.default_rng(b))


def test_cv_model_matches_closed_form():
    F, Q = cv_model(2.0, 0.5)
    np.testing.assert_array_equal(F, [[1, 0, 2, 0], [0, 1, 0, 2], [0, 0, 1, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(Q, 0.5 * np.array([[8 / 3, 0, 2, 0], [0, 8 / 3, 0, 2], [2, 0, 2, 0], [0, 2, 0, 2]]),
                               atol=1e-15)


def test_birth_count_is_poisson_with_the_rate(population):
    _, cfg, pop = population(seed=1, birth_rate=1.0)
    counts = []
    for _ in range(3000):
        pop.advance()
        counts.append(pop.last_births)
    counts = np.array(counts)
    se = math.sqrt(cfg.birth_rate / counts.size)
    assert abs(counts.mean() - cfg.birth_rate) < 4 * se
    # Poisson: variance equals the mean (standard error of the variance ~ sqrt(2 lam^2 + lam) / sqrt(K))
    assert abs(counts.var() - cfg.birth_rate) < 4 * math.sqrt((2 + 1) / counts.size)
    # ids unique and increasing in birth order
    assert np.all(np.diff(pop.ids) > 0)


def test_births_near_corners_heading_to_opposite_corner(population):
    world, cfg, pop = population(seed=2)
    states, corner = pop.draw_births(4000)
    corners = world.corners
    offset = states[:, :2] - corners[corner]
    dist = np.linalg.norm(offset, axis=1)
    assert pop.inside(states[:, :2]).all()
    # folded Gaussian: Rayleigh radius, P(r <= 2 sigma) = 1 - exp(-2)
    frac = np.mean(dist <= 2 * cfg.birth_spread)
    p = 1 - math.exp(-2)
    assert abs(frac - p) < 4 * math.sqrt(p * (1 - p) / dist.size)
    # per-axis mean offset of a half-normal is sigma sqrt(2/pi)
    np.testing.assert_allclose(np.abs(offset).mean(axis=0), cfg.birth_spread * math.sqrt(2 / math.pi), rtol=0.05)
    # each corner is used about a quarter of the time
    assert np.all(np.abs(np.bincount(corner, minlength=4) / 4000 - 0.25) < 4 * math.sqrt(0.25 * 0.75 / 4000))
    # velocity: magnitude `speed`, pointing exactly at the opposite corner
    to_opp = corners[(corner + 2) % 4] - states[:, :2]
    np.testing.assert_allclose(np.linalg.norm(states[:, 2:], axis=1), cfg.speed)
    cos = np.sum(states[:, 2:] * to_opp, axis=1) / (cfg.speed * np.linalg.norm(to_opp, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)


def test_targets_travel_to_the_opposite_corner_and_leave(population):
    world, cfg, pop = population(seed=3, birth_rate=0.5, p_survival=1.0)
    corners = world.corners
    first = {}
    last = {}
    for k in range(150):
        pop.advance()
        assert pop.inside(pop.states[:, :2]).all()
        for tid, s, c in zip(pop.ids, pop.states, pop.corners):
            first.setdefault(int(tid), (k, s.copy(), int(c)))
            last[int(tid)] = (k, s.copy(), int(c))
    crossed = 0
    for tid, (k0, s0, c) in first.items():
        k1, s1, _ = last[tid]
        if k1 - k0 >= 20:
            opp = corners[(c + 2) % 4]
            assert np.linalg.norm(s1[:2] - opp) < np.linalg.norm(s0[:2] - opp) - 20
        if k1 < 149 and np.linalg.norm(s1[:2] - corners[(c + 2) % 4]) < 30:
            crossed += 1
    # with survival 1 targets only leave at the box edge, mostly near the opposite corner
    assert crossed > 0.5 * sum(1 for t in last if last[t][0] < 149)


def test_survival_thins_the_population(population):
    _, cfg, pop = population(seed=4, birth_rate=0.0, p_survival=0.9)
    pop.states, _ = pop.draw_births(5000)
    pop.states[:, 2:] = 0.0  # park them so nobody leaves the box by moving
    pop.states[:, :2] = 0.0
    pop.ids = np.arange(5000)
    pop.corners = np.zeros(5000, dtype=np.int64)
    pop.advance()
    p = 0.9
    assert abs(pop.states.shape[0] / 5000 - p) < 4 * math.sqrt(p * (1 - p) / 5000)


def test_process_noise_covariance(population):
    world, cfg, pop = population(seed=6, birth_rate=0.0, p_survival=1.0, process_noise=0.2)
    m = 20000
    start = np.zeros((m, 4))
    pop.states, pop.ids, pop.corners = start.copy(), np.arange(m), np.zeros(m, dtype=np.int64)
    pop.advance()
    _, Q = cv_model(world.dt, 0.2)
    np.testing.assert_allclose(np.cov(pop.states.T), Q, atol=0.01)


def test_rejects_negative_rates():
    with pytest.raises(ValueError, match='birth_rate'):
        TargetsConfig(birth_rate=-0.1)
    with pytest.raises(ValueError, match='box_min'):
        WorldConfig(box_min=(0.0, 0.0), box_max=(0.0, 1.0))
