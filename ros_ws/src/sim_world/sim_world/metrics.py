"""Evaluation metrics: OSPA distance, cardinality NMSE, and the team-FOV region mask."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def _points(name: str, value: np.ndarray, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.size == 0:
        return np.zeros((0, dim))
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f'{name}: expected shape (m, {dim}), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name}: contains NaN or inf')
    return arr


def ospa(X: np.ndarray, Y: np.ndarray, c: float = 5.0, p: float = 1.0) -> float:
    r"""Optimal sub-pattern assignment distance (Schuhmacher, Vo and Vo, 2008).

    For ``|X| = m <= n = |Y|`` (otherwise swap the sets), with the cut-off distance
    :math:`d^{(c)}(x, y) = \min(c, \lVert x - y \rVert)`:

    .. math::
        \bar d_p^{(c)}(X, Y) = \Big( \frac{1}{n} \big( \min_{\pi \in \Pi_n}
        \sum_{i=1}^{m} d^{(c)}(x_i, y_{\pi(i)})^p + c^p (n - m) \big) \Big)^{1/p}

    The minimum over assignments is solved exactly with
    :func:`scipy.optimize.linear_sum_assignment` on the ``m x n`` cost ``d^{(c)}``-to-the-``p``.
    Both sets empty give 0; exactly one empty gives ``c``.

    Parameters
    ----------
    X, Y : ndarray, shape (m, d) and (k, d)
        The two point sets (e.g. true and estimated target positions [m]).
    c : float
        Cut-off ``c > 0`` [m] (paper: 5).
    p : float
        Order ``p >= 1`` (paper: 1).

    Returns
    -------
    float
        The OSPA distance, in ``[0, c]``.
    """
    if not (np.isfinite(c) and c > 0):
        raise ValueError(f'c: must be positive, got {c!r}')
    if not (np.isfinite(p) and p >= 1):
        raise ValueError(f'p: must be >= 1, got {p!r}')
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    dim = X.shape[1] if X.ndim == 2 and X.size else (Y.shape[1] if Y.ndim == 2 and Y.size else 2)
    X, Y = _points('X', X, dim), _points('Y', Y, dim)
    m, n = X.shape[0], Y.shape[0]
    if m == 0 and n == 0:
        return 0.0
    if m == 0 or n == 0:
        return float(c)
    if m > n:
        X, Y, m, n = Y, X, n, m
    dist = np.linalg.norm(X[:, None, :] - Y[None, :, :], axis=2)
    cost = np.minimum(dist, c) ** p
    rows, cols = linear_sum_assignment(cost)
    total = cost[rows, cols].sum() + c ** p * (n - m)
    return float((total / n) ** (1.0 / p))


def nmse(estimated: np.ndarray, truth: np.ndarray) -> float:
    r"""Normalised mean squared error of a cardinality estimate over time.

    .. math::
        \mathrm{NMSE} = \frac{\sum_k (\hat N_k - N_k)^2}{\sum_k N_k^2}

    where :math:`\hat N_k` is the estimated and :math:`N_k` the true number of targets at
    step ``k``. When the truth is zero at every step the normaliser vanishes; the result is
    then the plain mean squared error :math:`\frac{1}{K} \sum_k \hat N_k^2` (0 when the
    estimate is zero too), so that the value stays finite.

    Parameters
    ----------
    estimated, truth : array_like, shape (K,) or scalars
        Estimated and true cardinalities, one per step (same shape, ``K >= 1``).

    Returns
    -------
    float
        The NMSE (>= 0).
    """
    est = np.atleast_1d(np.asarray(estimated, dtype=float))
    tru = np.atleast_1d(np.asarray(truth, dtype=float))
    if est.shape != tru.shape or est.ndim != 1:
        raise ValueError(f'estimated/truth: expected equal 1-D shapes, got {est.shape} and {tru.shape}')
    if est.size == 0:
        raise ValueError('estimated: needs at least one step, got an empty array')
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(tru))):
        raise ValueError('estimated/truth: contain NaN or inf')
    err = float(np.sum((est - tru) ** 2))
    norm = float(np.sum(tru ** 2))
    if norm == 0.0:
        return err / est.size
    return err / norm


def in_region(points: np.ndarray, positions: np.ndarray, radius: float) -> np.ndarray:
    r"""Mask of the ``points`` inside the union of the robots' ground FOV discs.

    Point ``x`` is inside when :math:`\min_i \lVert x - [p_i]_{xy} \rVert \le r`; the robots'
    altitudes are ignored.

    Parameters
    ----------
    points : ndarray, shape (m, 2)
        Ground points [m].
    positions : ndarray, shape (n, 3)
        Robot positions [m].
    radius : float
        FOV radius ``d_sen`` [m].

    Returns
    -------
    ndarray of bool, shape (m,)
    """
    pts = _points('points', points, 2)
    pos = np.asarray(positions, dtype=float)
    if pos.size == 0:
        return np.zeros(pts.shape[0], dtype=bool)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f'positions: expected shape (n, 3), got {pos.shape}')
    if not (np.isfinite(radius) and radius >= 0):
        raise ValueError(f'radius: must be >= 0, got {radius!r}')
    d2 = ((pts[:, None, :] - pos[None, :, :2]) ** 2).sum(axis=2)
    return (d2 <= radius * radius).any(axis=1)


__all__ = ['ospa', 'nmse', 'in_region']
