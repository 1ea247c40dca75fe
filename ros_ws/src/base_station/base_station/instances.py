"""Synthetic configuration-generation instances, shared by the tests and ``scripts/bench_reconfig.py``."""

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


__all__ = ['random_covariances']
