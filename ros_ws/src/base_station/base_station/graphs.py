"""Graph helpers for configuration generation: line graphs, Metropolis-Hastings weights, edge sets.

Adjacency matrices are ``(n, n)`` boolean, symmetric, with a zero diagonal (the paper's ``A_u``).
"""

from __future__ import annotations

import numpy as np

from mtt_msgs_py.types import is_connected

#: Weight below which an entry of ``A`` is not a link.
SUPPORT_TOL = 1e-6


def check_adjacency(adjacency: np.ndarray, name: str = 'adjacency') -> np.ndarray:
    """Return ``adjacency`` as a bool array after checking it is square, symmetric, zero-diagonal."""
    adj = np.asarray(adjacency)
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1] or adj.shape[0] < 1:
        raise ValueError(f'{name}: expected a non-empty square matrix, got shape {adj.shape}')
    if not np.all((adj == 0) | (adj == 1)):
        raise ValueError(f'{name}: entries must be 0 or 1')
    adj = adj.astype(bool)
    if np.any(np.diag(adj)):
        raise ValueError(f'{name}: diagonal must be zero')
    if not np.array_equal(adj, adj.T):
        raise ValueError(f'{name}: not symmetric')
    return adj


def line_graph(n: int) -> np.ndarray:
    """The path ``0 - 1 - ... - (n-1)`` as an ``(n, n)`` boolean adjacency."""
    if int(n) < 1:
        raise ValueError(f'n: must be >= 1, got {n!r}')
    adj = np.zeros((n, n), dtype=bool)
    idx = np.arange(n - 1)
    adj[idx, idx + 1] = True
    adj[idx + 1, idx] = True
    return adj


def metropolis_hastings(adjacency: np.ndarray) -> np.ndarray:
    """Metropolis-Hastings weights of a graph.

    ``A_ij = 1 / (1 + max(d_i, d_j))`` on edges, ``A_ii = 1 - sum_{j != i} A_ij``: symmetric and
    doubly stochastic with a positive diagonal for any graph.
    """
    adj = check_adjacency(adjacency)
    deg = adj.sum(axis=1)
    w = np.where(adj, 1.0 / (1.0 + np.maximum(deg[:, None], deg[None, :])), 0.0)
    np.fill_diagonal(w, 1.0 - w.sum(axis=1))
    return w


def edges(adjacency: np.ndarray) -> list:
    """Undirected edges ``(i, j)``, ``i < j``, lexicographic."""
    i, j = np.nonzero(np.triu(np.asarray(adjacency, bool), 1))
    return [(int(a), int(b)) for a, b in zip(i, j)]


def non_edges(adjacency: np.ndarray) -> list:
    """Pairs ``(i, j)``, ``i < j``, that are not edges: the candidate additions."""
    adj = np.asarray(adjacency, bool)
    n = adj.shape[0]
    i, j = np.nonzero(np.triu(~adj, 1) & np.triu(np.ones((n, n), bool), 1))
    return [(int(a), int(b)) for a, b in zip(i, j)]


def with_edges(adjacency: np.ndarray, added: list, removed: list = ()) -> np.ndarray:
    """A copy of ``adjacency`` with the ``added`` pairs set and the ``removed`` pairs cleared."""
    adj = np.array(adjacency, dtype=bool, copy=True)
    for i, j in added:
        adj[i, j] = adj[j, i] = True
    for i, j in removed:
        adj[i, j] = adj[j, i] = False
    return adj


def edge_changes(old: np.ndarray, new: np.ndarray) -> tuple:
    """``(added, removed)`` edge lists from ``old`` to ``new`` (pairs ``[i, j]``, ``i < j``)."""
    old, new = np.asarray(old, bool), np.asarray(new, bool)
    added = [[i, j] for i, j in edges(new & ~old)]
    removed = [[i, j] for i, j in edges(old & ~new)]
    return added, removed


def support(weights: np.ndarray, tol: float = SUPPORT_TOL) -> np.ndarray:
    """Boolean adjacency of the off-diagonal entries of ``weights`` above ``tol``."""
    w = np.asarray(weights, float)
    adj = w > tol
    adj = adj & adj.T
    np.fill_diagonal(adj, False)
    return adj


def is_doubly_stochastic(weights: np.ndarray, tol: float = 1e-8) -> bool:
    """True when ``weights`` is symmetric, non-negative, with unit row sums and positive diagonal."""
    w = np.asarray(weights, float)
    return bool(np.abs(w - w.T).max() <= tol and w.min() >= -tol and np.abs(w.sum(axis=1) - 1).max() <= tol
                and np.diag(w).min() > 0)


def path_spectral_gap(n: int) -> float:
    """``1 - cos(pi / n)``: about the best spectral gap a path of ``n`` nodes can reach.

    Every connected graph contains a spanning tree and the path has the smallest algebraic
    connectivity among connected graphs, so this is a safe scale for the connectivity margin nu.
    """
    return float(1.0 - np.cos(np.pi / max(int(n), 2)))


def connectivity_margin(n: int, nu_max: float, fraction: float = 0.25) -> float:
    """The ``nu`` used in ``(1/n) 1 1^T + (1 - nu) I - A >= 0``: ``min(nu_max, fraction * gap_path(n))``.

    A fixed ``1e-3`` is feasible up to paths of about 100 nodes; the fraction of the path's gap
    keeps the LMI feasible for any team size (DESIGN.md).
    """
    return float(min(nu_max, fraction * path_spectral_gap(n)))


__all__ = ['SUPPORT_TOL', 'is_connected', 'check_adjacency', 'line_graph', 'metropolis_hastings', 'edges',
           'non_edges', 'with_edges', 'edge_changes', 'support', 'is_doubly_stochastic',
           'path_spectral_gap', 'connectivity_margin']
