"""Minimum-cost one-to-one assignment of a small rectangular cost matrix, numpy only.

The tracker needs an exact linear assignment for its gated T-GC matching, but
``scipy.optimize.linear_sum_assignment`` would load ``scipy.optimize`` and ``scipy.spatial`` into
every tracker process for matrices that are rarely larger than 10 x 10 and usually a plain
matching already. This module solves the problem with the shortest-augmenting-path method
(Jonker and Volgenant, Computing 38, 1987; in the rectangular form of D. F. Crouse, "On
implementing 2D rectangular assignment algorithms", IEEE TAES 52(4), 2016): one Dijkstra search
per row on reduced costs, with the dual potentials kept feasible, so every augmentation keeps
the partial assignment optimal. For larger matrices each Dijkstra iteration is a vectorised
pass over the columns; matrices of at most ``_LIST_MAX`` entries (the usual T-GC matching) run
the same steps on Python lists, where a numpy call per column scan would cost more than the
arithmetic. ``kernel='compiled'`` runs the same steps as
compiled code (:func:`tracker_node.kernels.augment_all_rows`), with the same result.
"""

from __future__ import annotations

import numpy as np

from tracker_node.params import KERNELS

#: Cost matrices up to this many entries are solved on Python lists (:func:`_augment_all_rows_lists`).
_LIST_MAX = 64


def min_cost_assignment(cost: np.ndarray, kernel: str = 'numpy') -> tuple:
    """Rows and columns of a minimum-cost assignment of ``min(r, c)`` pairs.

    Minimises ``sum_k cost[rows[k], cols[k]]`` over all one-to-one assignments that match every
    row (if ``r <= c``) or every column (if ``r > c``): the problem ``linear_sum_assignment``
    solves.

    Parameters
    ----------
    cost : ndarray, shape (r, c)
        Finite costs.
    kernel : {'numpy', 'compiled'}
        The numpy/list implementation (the reference) or the compiled one (same matching).

    Returns
    -------
    rows, cols : ndarray of int
        The matched pairs, ordered by row.

    Raises
    ------
    ValueError
        If ``cost`` is not a 2-D array of finite numbers, or on an unknown ``kernel``.
    """
    if kernel not in KERNELS:
        raise ValueError(f'kernel: expected one of {KERNELS}, got {kernel!r}')
    cost = np.asarray(cost, dtype=float)
    if cost.ndim != 2:
        raise ValueError(f'cost: expected a 2-D array, got shape {cost.shape}')
    if not np.all(np.isfinite(cost)):
        raise ValueError('cost: must be finite')
    if cost.shape[0] == 0 or cost.shape[1] == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty.copy()
    transposed = cost.shape[0] > cost.shape[1]
    if transposed:
        cost = cost.T
    if kernel == 'compiled':
        from tracker_node import kernels
        col4row = kernels.augment_all_rows(kernels.as_f64(cost))
    elif cost.size <= _LIST_MAX:
        col4row = np.array(_augment_all_rows_lists(cost.tolist()), dtype=np.intp)
    else:
        col4row = _augment_all_rows(cost)
    rows = np.arange(cost.shape[0], dtype=np.intp)
    if transposed:
        order = np.argsort(col4row, kind='stable')
        return col4row[order].astype(np.intp), rows[order]
    return rows, col4row.astype(np.intp)


def _augment_all_rows_lists(cost: list) -> list:
    """:func:`_augment_all_rows` on nested lists, step for step.

    The same floating-point operations in the same order and the same tie-breaking, so the same
    result (for the small matrices of the T-GC matching).
    """
    nr, nc = len(cost), len(cost[0])
    inf = float('inf')
    u = [0.0] * nr
    v = [0.0] * nc
    col4row = [-1] * nr
    row4col = [-1] * nc
    for start in range(nr):
        shortest = [inf] * nc
        path = [-1] * nc
        col_done = [False] * nc
        rows_seen = [start]
        i, dist, sink = start, 0.0, -1
        while sink < 0:
            ci, ui = cost[i], u[i]
            best, j = inf, -1
            for c in range(nc):
                if col_done[c]:
                    continue
                reduced = dist + ci[c] - ui - v[c]
                if reduced < shortest[c]:
                    shortest[c] = reduced
                    path[c] = i
                s_c = shortest[c]
                # the first unassigned column among the shortest, else the first shortest
                if j < 0 or s_c < best or (s_c == best and row4col[j] >= 0 and row4col[c] < 0):
                    best, j = s_c, c
            dist = shortest[j]
            col_done[j] = True
            if row4col[j] < 0:
                sink = j
            else:
                i = row4col[j]
                rows_seen.append(i)
        u[start] += dist
        for r in rows_seen[1:]:
            u[r] += dist - shortest[col4row[r]]
        for c in range(nc):
            if col_done[c]:
                v[c] -= dist - shortest[c]
        j = sink
        while True:
            r = path[j]
            row4col[j] = r
            col4row[r], j = j, col4row[r]
            if r == start:
                break
    return col4row


def _augment_all_rows(cost: np.ndarray) -> np.ndarray:
    """Column assigned to each row of ``cost`` (r <= c), by successive shortest augmenting paths."""
    nr, nc = cost.shape
    u = np.zeros(nr)
    v = np.zeros(nc)
    col4row = np.full(nr, -1, dtype=np.intp)
    row4col = np.full(nc, -1, dtype=np.intp)
    for start in range(nr):
        shortest = np.full(nc, np.inf)
        path = np.full(nc, -1, dtype=np.intp)
        col_done = np.zeros(nc, dtype=bool)
        rows_seen = [start]
        i, dist, sink = start, 0.0, -1
        while sink < 0:
            # relax every unscanned column from row i (reduced costs are >= 0 by dual feasibility)
            reduced = dist + cost[i] - u[i] - v
            better = ~col_done & (reduced < shortest)
            shortest[better] = reduced[better]
            path[better] = i
            open_cols = np.flatnonzero(~col_done)
            best = shortest[open_cols]
            low = open_cols[best == best.min()]
            # among equally short columns an unassigned one ends the search soonest
            free = low[row4col[low] < 0]
            j = int(free[0]) if free.size else int(low[0])
            dist = float(shortest[j])
            col_done[j] = True
            if row4col[j] < 0:
                sink = j
            else:
                i = int(row4col[j])
                rows_seen.append(i)
        # dual update keeps reduced costs >= 0 and 0 on the matched pairs
        u[start] += dist
        for r in rows_seen[1:]:
            u[r] += dist - shortest[col4row[r]]
        v[col_done] -= dist - shortest[col_done]
        # augment along the path back to the start row
        j = sink
        while True:
            r = int(path[j])
            row4col[j] = r
            col4row[r], j = j, int(col4row[r])
            if r == start:
                break
    return col4row


__all__ = ['min_cost_assignment']
