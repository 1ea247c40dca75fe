"""OSPA, NMSE and the region mask against hand cases, brute force and metric properties."""

import itertools

import numpy as np
import pytest

from sim_world.metrics import in_region, nmse, ospa


def ospa_brute(X: np.ndarray, Y: np.ndarray, c: float, p: float) -> float:
    """OSPA by enumerating every injection of the smaller set into the larger."""
    if len(X) == 0 and len(Y) == 0:
        return 0.0
    if len(X) > len(Y):
        X, Y = Y, X
    m, n = len(X), len(Y)
    if m == 0:
        return c
    best = np.inf
    for perm in itertools.permutations(range(n), m):
        cost = sum(min(c, float(np.linalg.norm(X[i] - Y[j]))) ** p for i, j in enumerate(perm))
        best = min(best, cost)
    return ((best + c ** p * (n - m)) / n) ** (1.0 / p)


def test_ospa_empty_sets():
    e = np.zeros((0, 2))
    assert ospa(e, e) == 0.0
    assert ospa(e, np.array([[1.0, 2.0]]), c=5.0) == 5.0
    assert ospa(np.array([[1.0, 2.0], [3.0, 4.0]]), e, c=7.0, p=2.0) == 7.0


def test_ospa_equal_sets_is_zero():
    X = np.array([[0.0, 0.0], [10.0, 3.0], [-4.0, 2.0]])
    assert ospa(X, X[::-1]) == pytest.approx(0.0, abs=1e-12)


def test_ospa_hand_cases():
    # one pair 3 apart, within the cut-off
    assert ospa(np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]]), c=5.0, p=1.0) == pytest.approx(3.0)
    # beyond the cut-off the distance saturates at c
    assert ospa(np.array([[0.0, 0.0]]), np.array([[30.0, 0.0]]), c=5.0, p=1.0) == pytest.approx(5.0)
    # cardinality error: one matched exactly, one extra -> (0 + c) / 2
    assert ospa(np.array([[0.0, 0.0]]), np.array([[0.0, 0.0], [1.0, 1.0]]), c=5.0, p=1.0) == pytest.approx(2.5)
    # p = 2: ((3^2 + 5^2) / 2)^(1/2)
    assert ospa(np.array([[0.0, 0.0]]), np.array([[3.0, 0.0], [100.0, 0.0]]), c=5.0, p=2.0) == pytest.approx(
        np.sqrt((9.0 + 25.0) / 2.0))
    # the optimal assignment is not the greedy one: greedy pairs (0,0)-(1,0) then (2,0)-(-2,0) = 1 + 4;
    # optimal pairs (0,0)-(-2,0) and (2,0)-(1,0) = 2 + 1
    X = np.array([[0.0, 0.0], [2.0, 0.0]])
    Y = np.array([[1.0, 0.0], [-2.0, 0.0]])
    assert ospa(X, Y, c=10.0, p=1.0) == pytest.approx(1.5)


@pytest.mark.parametrize('p', [1.0, 2.0], ids=['p1', 'p2'])
def test_ospa_matches_brute_force(p):
    rng = np.random.default_rng(11)
    for _ in range(60):
        m, k = rng.integers(0, 6, size=2)
        X = rng.uniform(-6, 6, size=(m, 2))
        Y = rng.uniform(-6, 6, size=(k, 2))
        assert ospa(X, Y, c=5.0, p=p) == pytest.approx(ospa_brute(X, Y, 5.0, p), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize('p', [1.0, 2.0], ids=['p1', 'p2'])
def test_ospa_symmetry_and_triangle_inequality(p):
    rng = np.random.default_rng(5)
    for _ in range(150):
        sets = [rng.uniform(-8, 8, size=(rng.integers(0, 7), 2)) for _ in range(3)]
        X, Y, Z = sets
        dxy = ospa(X, Y, c=4.0, p=p)
        assert dxy == pytest.approx(ospa(Y, X, c=4.0, p=p), abs=1e-12)
        assert 0.0 <= dxy <= 4.0 + 1e-12
        assert dxy <= ospa(X, Z, c=4.0, p=p) + ospa(Z, Y, c=4.0, p=p) + 1e-9


def test_ospa_rejects_bad_parameters():
    X = np.zeros((1, 2))
    with pytest.raises(ValueError, match='c'):
        ospa(X, X, c=0.0)
    with pytest.raises(ValueError, match='p'):
        ospa(X, X, p=0.5)
    with pytest.raises(ValueError, match='Y'):
        ospa(X, np.zeros((2, 3)))


def test_nmse_hand_cases():
    assert nmse([2, 3, 4], [2, 3, 4]) == 0.0
    # errors 1, -1, 2 -> 6 / (4 + 9 + 16)
    assert nmse([3, 2, 6], [2, 3, 4]) == pytest.approx(6.0 / 29.0)
    # estimating zero everywhere gives exactly 1
    assert nmse([0, 0], [5, 1]) == pytest.approx(1.0)
    # all-zero truth: the plain mean squared error
    assert nmse([0, 0, 0], [0, 0, 0]) == 0.0
    assert nmse([1, 0, 3], [0, 0, 0]) == pytest.approx(10.0 / 3.0)
    assert nmse(2.0, 4.0) == pytest.approx(4.0 / 16.0)


def test_nmse_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match='shape'):
        nmse([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match='empty'):
        nmse([], [])


def test_in_region_union_of_discs():
    positions = np.array([[0.0, 0.0, 30.0], [50.0, 0.0, 5.0]])
    pts = np.array([[0.0, 19.9], [0.0, 20.1], [35.0, 0.0], [29.0, 0.0], [50.0, -20.0], [100.0, 100.0]])
    np.testing.assert_array_equal(in_region(pts, positions, 20.0), [True, False, True, False, True, False])
    assert in_region(np.zeros((0, 2)), positions, 20.0).shape == (0,)
    assert not in_region(pts, np.zeros((0, 3)), 20.0).any()
