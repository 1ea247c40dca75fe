"""Synthetic instances shared by the tests and the benchmarks: T-GC covariances, random graphs."""

from __future__ import annotations

import numpy as np


def random_covariances(rng: np.random.Generator, n: int, alpha: int, degraded: int,
                       scale: float = 20.0) -> list:
    """Random SPD T-GC covariances, one (alpha, 4, 4) stack per robot.

    Each is ``M M^T + u I`` with ``M`` standard normal and ``u ~ U(0.5, 2)``, times ``U(0.5, 3)``
    for a healthy robot and times ``scale`` for the degraded one (its sensor got worse).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (the draws are made robot by robot, T-GC by T-GC).
    n : int
        Team size.
    alpha : int
        T-GCs per robot.
    degraded : int
        Index of the degraded robot.
    scale : float
        Factor of the degraded robot's covariances.
    """
    out = []
    for i in range(n):
        covs = []
        for _ in range(alpha):
            M = rng.normal(size=(4, 4))
            P = M @ M.T + rng.uniform(0.5, 2.0) * np.eye(4)
            covs.append(P * (scale if i == degraded else rng.uniform(0.5, 3.0)))
        out.append(np.array(covs).reshape(alpha, 4, 4))
    return out


def random_tree(n: int, rng: np.random.Generator, max_degree: int = 3) -> np.ndarray:
    """A random recursive tree on ``n`` robots with degrees at most ``max_degree``, (n, n) bool.

    Robot ``v`` links to a uniformly drawn earlier robot that still has room (drawn again while
    it has not). The default cap of 3 keeps a tree embeddable at the formation optimum in 3D
    (degree <= 4 is).
    """
    if int(n) < 1 or int(max_degree) < 1 or (n > 2 and max_degree < 2):
        raise ValueError(f'n/max_degree: no tree on {n!r} robots with degrees <= {max_degree!r}')
    adj = np.zeros((n, n), bool)
    for v in range(1, n):
        u = int(rng.integers(0, v))
        while adj[u].sum() >= max_degree:
            u = int(rng.integers(0, v))
        adj[u, v] = adj[v, u] = True
    return adj


def add_random_edges(adj: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """A copy of ``adj`` with ``count`` more edges, each pair drawn uniformly until it is a non-edge."""
    adj = np.array(adj, bool, copy=True)
    n = adj.shape[0]
    free = (n * (n - 1)) // 2 - int(np.triu(adj, 1).sum())
    if not 0 <= int(count) <= free:
        raise ValueError(f'count: expected 0..{free} (the non-edges), got {count!r}')
    while count:
        i, j = rng.integers(0, n, 2)
        if i != j and not adj[i, j]:
            adj[i, j] = adj[j, i] = True
            count -= 1
    return adj


__all__ = ['random_covariances', 'random_tree', 'add_random_edges']
