"""Graph helpers for configuration generation: line graphs, Metropolis-Hastings weights, edge sets.

Adjacency matrices are ``(n, n)`` boolean, symmetric, with a zero diagonal (the paper's ``A_u``).
"""

from __future__ import annotations

import itertools
from typing import Optional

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


def check_reconfiguration(adjacency: np.ndarray, degraded: int) -> np.ndarray:
    """The graph in force as a bool array, checked: valid (:func:`check_adjacency`), connected, and
    ``degraded`` one of its robots; ValueError naming what is wrong."""
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    if not is_connected(adj):
        raise ValueError('adjacency: current graph is not connected')
    if not 0 <= int(degraded) < n:
        raise ValueError(f'degraded: must be in [0, {n}), got {degraded!r}')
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


def components(adjacency: np.ndarray, robots: Optional[list] = None) -> list:
    """Connected components of the graph induced on ``robots`` (default: all), each a sorted list.

    The components are ordered by their smallest robot index.
    """
    adj = np.asarray(adjacency, bool)
    todo = sorted(range(adj.shape[0]) if robots is None else {int(r) for r in robots})
    inside = np.zeros(adj.shape[0], bool)
    inside[todo] = True
    seen = np.zeros(adj.shape[0], bool)
    out = []
    for r in todo:
        if seen[r]:
            continue
        comp = np.zeros(adj.shape[0], bool)
        comp[r] = True
        frontier = comp.copy()
        while frontier.any():
            frontier = adj[frontier].any(axis=0) & inside & ~comp
            comp |= frontier
        seen |= comp
        out.append([int(i) for i in np.flatnonzero(comp)])
    return out


def reconnecting_edges(adjacency: np.ndarray, robots: list, positions: np.ndarray) -> list:
    """The fewest edges that make the graph induced on ``robots`` connected: a spanning tree of its components.

    With ``c`` components, ``c - 1`` edges are needed and enough. Each pair of components is
    joined by its closest pair of robots (Euclidean distance of ``positions``, then the lower
    ``(i, j)``), and the pairs are taken by Kruskal's rule (shortest first, skipping a pair whose
    components are already joined): the minimum spanning tree of the components under that
    distance, so the new links are the shortest the formation has to realise.

    Parameters
    ----------
    adjacency : ndarray of bool, shape (n, n)
        The graph (edges to robots outside ``robots`` are ignored).
    robots : list of int
        The robots that stay in the team.
    positions : ndarray, shape (n, 3)
        Current positions [m].

    Returns
    -------
    list of [i, j]
        The edges to add, ``i < j``, in the order Kruskal's rule took them; empty when the
        induced graph is already connected.
    """
    pos = np.asarray(positions, float)
    n = np.asarray(adjacency).shape[0]
    if pos.shape != (n, 3) or not np.all(np.isfinite(pos)):
        raise ValueError(f'positions: expected finite shape ({n}, 3), got {pos.shape}')
    comps = components(adjacency, robots)
    pairs = []
    for a, b in itertools.combinations(range(len(comps)), 2):
        d = np.linalg.norm(pos[comps[a]][:, None, :] - pos[comps[b]][None, :, :], axis=2)
        best = min((float(d[x, y]),) + tuple(sorted((comps[a][x], comps[b][y])))
                   for x in range(len(comps[a])) for y in range(len(comps[b])))
        pairs.append((best, a, b))
    label = list(range(len(comps)))

    def root(c: int) -> int:
        while label[c] != c:
            c = label[c]
        return c

    added = []
    for (_, i, j), a, b in sorted(pairs):
        ra, rb = root(a), root(b)
        if ra != rb:
            label[max(ra, rb)] = min(ra, rb)
            added.append([i, j])
    return added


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
    keeps the LMI feasible for any team size.
    """
    return float(min(nu_max, fraction * path_spectral_gap(n)))


def consensus_gap(weights: np.ndarray) -> float:
    """The spectral gap the connectivity constraint bounds: ``1 - lambda_max(W - (1/n) 1 1^T)``.

    ``eqn:cons:connectivity`` asks ``(1/n) 1 1^T + (1 - nu) I - W >= 0``, i.e. this gap at least
    ``nu``. A gap at ``nu`` mixes consensus no faster than a robot hanging on by a weight of about
    ``nu``.
    """
    w = np.asarray(weights, float)
    n = w.shape[0]
    if n < 2:
        return 1.0
    return float(1.0 - np.linalg.eigvalsh(0.5 * (w + w.T) - np.full((n, n), 1.0 / n))[-1])


__all__ = ['SUPPORT_TOL', 'is_connected', 'check_adjacency', 'check_reconfiguration', 'line_graph', 'metropolis_hastings', 'edges',
           'non_edges', 'with_edges', 'edge_changes', 'components', 'reconnecting_edges', 'support',
           'is_doubly_stochastic', 'path_spectral_gap', 'connectivity_margin', 'consensus_gap']
