"""Baseline reconfiguration strategies (not defined in the paper; our reading).

* ``none``: graph and weights unchanged.
* ``random``: one new edge drawn uniformly among *all* non-edges of the current graph (a strategy
  that ignores who degraded), Metropolis-Hastings weights.
* ``greedy``: link the degraded robot to the non-neighbour with the best sensor (smallest
  ``trace(R)``, lowest index on ties), Metropolis-Hastings weights.

With a zero edge budget, or no non-edge left, ``random``/``greedy`` keep the graph (re-weighted by
Metropolis-Hastings). Every result is connected, symmetric, doubly stochastic and changes at most
one edge.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from .branch_and_bound import ConfigResult
from .graphs import check_adjacency, metropolis_hastings, non_edges, with_edges

BASELINES = ('none', 'random', 'greedy')


def _result(adj: np.ndarray, added: list, weights: np.ndarray, t0: float) -> ConfigResult:
    return ConfigResult(adj, weights, np.nan, np.nan, 0.0, 0, time.perf_counter() - t0, 'optimal',
                        [list(a) for a in added])


def none_configuration(adjacency: np.ndarray, weights: Optional[np.ndarray] = None) -> ConfigResult:
    """Keep the graph and its weights (Metropolis-Hastings when ``weights`` is None)."""
    t0 = time.perf_counter()
    adj = check_adjacency(adjacency)
    w = metropolis_hastings(adj) if weights is None else np.array(weights, float)
    return _result(adj.copy(), [], w, t0)


def random_configuration(adjacency: np.ndarray, rng: np.random.Generator, budget: int = 1) -> ConfigResult:
    """Add one uniformly random non-edge (if ``budget >= 1``); Metropolis-Hastings weights."""
    t0 = time.perf_counter()
    adj = check_adjacency(adjacency)
    cands = non_edges(adj)
    added = [cands[int(rng.integers(len(cands)))]] if cands and budget >= 1 else []
    new = with_edges(adj, added)
    return _result(new, added, metropolis_hastings(new), t0)


def greedy_configuration(adjacency: np.ndarray, degraded: int, sensor_trace: np.ndarray,
                         budget: int = 1) -> ConfigResult:
    """Link ``degraded`` to its non-neighbour with the smallest ``sensor_trace`` (trace of R)."""
    t0 = time.perf_counter()
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    tr = np.asarray(sensor_trace, float)
    if tr.shape != (n,):
        raise ValueError(f'sensor_trace: expected shape ({n},), got {tr.shape}')
    if not 0 <= degraded < n:
        raise ValueError(f'degraded: must be in [0, {n}), got {degraded!r}')
    others = [j for j in range(n) if j != degraded and not adj[degraded, j]]
    added = []
    if others and budget >= 1:
        j = min(others, key=lambda k: (tr[k], k))
        added = [(min(degraded, j), max(degraded, j))]
    new = with_edges(adj, added)
    return _result(new, added, metropolis_hastings(new), t0)


__all__ = ['BASELINES', 'none_configuration', 'random_configuration', 'greedy_configuration']
