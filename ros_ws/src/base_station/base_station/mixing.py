r"""Fastest-mixing reconfiguration: the edges and fusion weights that make the L consensus rounds mix fastest.

The trackers run ``L`` fusion rounds per step with the weights ``A`` (paper eq.
``eqn: consnss crdinlty updte``), so what a robot holds after a step is row ``i`` of ``A^L``
applied to the team's local information. For ``A`` symmetric, doubly stochastic and PSD (the
MISDPs' constraints), the worst-case disagreement after ``L`` rounds is

.. math:: \| A^L - \tfrac{1}{n} 1 1^T \|_2 = \lambda_2(A)^L,

monotone in :math:`\lambda_2` for every ``L``. Minimising :math:`\lambda_2(A)`, i.e. maximising
the spectral gap :math:`\gamma = 1 - \lambda_2(A)` (:func:`base_station.graphs.consensus_gap`),
therefore minimises the disagreement of the rounds actually run, whatever ``L`` is. On a fixed
graph with edge weights ``w`` (``A = I - L(w)``, ``L(w) = \sum_e w_e b_e b_e^T``) it is the
fastest-mixing (FDLA) SDP with the MISDPs' constraints:

.. math::

    \max_{w, \gamma} \gamma \quad \text{s.t.} \quad U^T L(w) U \succeq \gamma I, \quad
    I - L(w) \succeq 0, \quad w \ge 0, \quad 1 - \sum_{e \ni i} w_e \ge \epsilon,

with ``U`` an orthonormal basis of :math:`1^\perp`: ``A 1 = 1`` and symmetry hold by construction,
``I - L(w) >= 0`` is ``A in S^n_+``, and :math:`\gamma \ge \nu` would be the paper's
``eqn:cons:connectivity`` (here maximised instead of bounded). Adding an edge only enlarges the
feasible set, so :func:`fastest_mixing_configuration` enumerates the sets of at most ``e``
additions (``eqn:cons:topology near``) and solves each set's SDP to Clarabel's optimality
tolerance.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from typing import Optional

import clarabel
import numpy as np
import scipy.sparse as sp

from .branch_and_bound import ConfigResult
from .clarabel_settings import solver_settings
from .fixed_graph import SQRT2, haar_basis, svec_index
from .graphs import check_adjacency, check_reconfiguration, edges, is_connected, non_edges, with_edges

#: Most candidate edge sets searched at once; above it the additions are chosen one at a time.
MAX_EXACT_SETS = 20000
#: Gaps closer than this are ties (Clarabel's optimality tolerance is about 1e-8).
TIE_TOL = 1e-7


@dataclass(frozen=True)
class MixingSolution:
    """One fastest-mixing SDP on a fixed graph.

    Attributes
    ----------
    weights : ndarray (n, n) or None
        ``A = I - L(w)``: symmetric, doubly stochastic, PSD, supported on the graph (None on failure).
    gap : float
        Its spectral gap ``1 - lambda_2(A)`` (``-inf`` on failure).
    status : str
        ``'optimal'`` or Clarabel's status.
    solve_s : float
        Wall time [s].
    dual : GapBound or None
        A dual certificate of the solve (:class:`GapBound`), valid for this graph and, repaired,
        for any graph with more edges.
    """

    weights: Optional[np.ndarray]
    gap: float
    status: str
    solve_s: float
    dual: Optional['GapBound'] = None


@dataclass(frozen=True)
class GapBound:
    r"""A dual-feasible point of the fastest-mixing SDP: an upper bound on the gap of graphs.

    With multipliers :math:`Z \succeq 0` (``tr Z = 1``) for ``U^T L(w) U >= gamma I``,
    :math:`Y \succeq 0` for ``I - L(w) >= 0`` and :math:`\mu \ge 0` for the diagonal rows, weak
    duality gives, for every graph whose edges ``e = (i, j)`` all have a nonnegative reduced cost
    :math:`c_e = \mu_i + \mu_j + b_e^T (Y - U Z U^T) b_e`,

    .. math:: \gamma^* \le \operatorname{tr} Y + (1 - \epsilon) \textstyle\sum_i \mu_i.

    An edge with :math:`c_e < 0` is repaired by raising :math:`\mu_i` by :math:`-c_e`, which adds
    :math:`(1 - \epsilon)(-c_e)` to the bound (:meth:`bound`). ``base`` is the bound of the solved
    graph itself after that repair.
    """

    base: float
    reduced: np.ndarray   # (n, n) c_e of every pair, symmetric
    eps_diag: float

    def bound(self, additions: np.ndarray) -> np.ndarray:
        """Upper bounds on the gap of the solved graph plus each row of ``additions`` (S, m, 2) pairs."""
        add = np.asarray(additions, np.int64).reshape(len(additions), -1, 2)
        c = self.reduced[add[..., 0], add[..., 1]]
        return self.base + (1.0 - self.eps_diag) * np.maximum(-c, 0.0).sum(axis=1)


def _svec(M: np.ndarray) -> np.ndarray:
    """Clarabel's svec of a symmetric matrix (upper triangle by column, off-diagonals times sqrt 2)."""
    d = M.shape[0]
    iu, ju = np.triu_indices(d)
    order = np.argsort(svec_index(d)[iu, ju], kind='stable')
    vals = M[iu, ju] * np.where(iu == ju, 1.0, SQRT2)
    return vals[order]


def fastest_mixing_weights(adjacency: np.ndarray, eps_diag: float = 1e-3) -> MixingSolution:
    r"""The weights on ``adjacency`` with the largest spectral gap (module docstring's SDP).

    Parameters
    ----------
    adjacency : ndarray of bool (n, n)
        A connected graph.
    eps_diag : float
        ``eqn:cons:adj diag``: every ``A_ii >= eps_diag``.

    Returns
    -------
    MixingSolution
        The weights (cleaned: entries below 1e-9 zeroed, rows renormalised by the diagonal) and
        their gap evaluated exactly (``numpy.linalg.eigvalsh``).
    """
    t0 = time.perf_counter()
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    if n == 1:
        return MixingSolution(np.ones((1, 1)), 1.0, 'optimal', time.perf_counter() - t0)
    if not is_connected(adj):
        raise ValueError('adjacency: the graph is not connected, no weights mix it')
    E = edges(adj)
    k = len(E)
    U = haar_basis(adj)
    cols_psd, cols_gap = [], []
    for i, j in E:
        b = np.zeros(n)
        b[i], b[j] = 1.0, -1.0
        bb = np.outer(b, b)
        cols_psd.append(_svec(bb))                # I - L(w) >= 0: s = svec(I) - sum_e w_e svec(b b^T)
        cols_gap.append(-_svec(U.T @ bb @ U))     # U^T L(w) U - gamma I >= 0
    # variables x = (w_1..w_k, gamma); A x + s = b, s in the cones
    inc = np.zeros((n, k))
    for c, (i, j) in enumerate(E):
        inc[i, c] = inc[j, c] = 1.0
    lin = np.block([[-np.eye(k), np.zeros((k, 1))], [inc, np.zeros((n, 1))]])
    psd1 = np.column_stack(cols_psd + [np.zeros(n * (n + 1) // 2)])
    psd2 = np.column_stack(cols_gap + [_svec(np.eye(n - 1))])
    A = sp.csc_matrix(np.vstack([lin, psd1, psd2]))
    b = np.concatenate([np.zeros(k), np.full(n, 1.0 - eps_diag), _svec(np.eye(n)), np.zeros(n * (n - 1) // 2)])
    cones = [clarabel.NonnegativeConeT(k + n), clarabel.PSDTriangleConeT(n), clarabel.PSDTriangleConeT(n - 1)]
    q = np.zeros(k + 1)
    q[-1] = -1.0
    solver = clarabel.DefaultSolver(sp.csc_matrix((k + 1, k + 1)), q, A, b, cones, solver_settings())
    sol = solver.solve()
    status = str(sol.status).split('.')[-1]
    if status not in ('Solved', 'AlmostSolved'):
        return MixingSolution(None, -np.inf, status, time.perf_counter() - t0)
    w = np.maximum(np.asarray(sol.x[:k]), 0.0)
    W = np.zeros((n, n))
    for c, (i, j) in enumerate(E):
        if w[c] > 1e-9:
            W[i, j] = W[j, i] = w[c]
    np.fill_diagonal(W, 1.0 - W.sum(axis=1))
    gap = float(1.0 - np.linalg.eigvalsh(W - np.full((n, n), 1.0 / n))[-1])
    z = np.asarray(sol.z)
    dual = _gap_bound(z[k + n:k + n + n * (n + 1) // 2], z[k + n + n * (n + 1) // 2:], z[k:k + n], U, E, eps_diag)
    return MixingSolution(W, gap, 'optimal' if status == 'Solved' else 'optimal_inaccurate',
                          time.perf_counter() - t0, dual)


def _gap_bound(z_psd: np.ndarray, z_gap: np.ndarray, z_diag: np.ndarray, U: np.ndarray, E: list,
               eps_diag: float) -> GapBound:
    """:class:`GapBound` from Clarabel's duals, projected onto the dual cone and repaired on the edges ``E``."""
    from .fixed_graph import psd_project, smat
    n = U.shape[0]
    Y = psd_project(smat(z_psd, n))
    Z = psd_project(smat(z_gap, n - 1))
    tz = float(np.trace(Z))
    if not tz > 0:
        Z, tz = np.eye(n - 1), float(n - 1)
    M = U @ (Z / tz) @ U.T
    mu = np.maximum(np.asarray(z_diag, float), 0.0)
    D = Y - M
    d = np.diag(D)
    quad = d[:, None] + d[None, :] - 2.0 * D          # b_e^T (Y - U Z U^T) b_e for every pair
    for i, j in E:                                     # the graph's own edges must be feasible
        short = -(mu[i] + mu[j] + quad[i, j])
        if short > 0:
            mu[i] += short
    reduced = mu[:, None] + mu[None, :] + quad
    return GapBound(float(np.trace(Y) + (1.0 - eps_diag) * mu.sum()), reduced, float(eps_diag))


def _preference(added: tuple, degraded: int) -> tuple:
    """Tie-break among equally mixing sets: fewer edges, edges at the degraded robot, lowest pairs."""
    return (len(added), -sum(degraded in e for e in added), added)


def fastest_mixing_configuration(adjacency: np.ndarray, degraded: int, edge_budget: int,
                                 eps_diag: float = 1e-3) -> ConfigResult:
    r"""The at most ``edge_budget`` additions and weights with the largest spectral gap, proven.

    A search over the sets of at most ``edge_budget`` non-edges: each solved SDP
    (:func:`fastest_mixing_weights`) gives a dual certificate (:class:`GapBound`) that bounds the
    gap of every other set; sets are solved in the order of their best bound, and a set whose
    bound is below the best gap found (less :data:`TIE_TOL`) is never solved. The best gap wins,
    ties going to fewer edges, then to edges at the degraded robot, then to the lowest pairs.
    With more than :data:`MAX_EXACT_SETS` sets the additions are chosen one at a time, each the
    proven best single addition (status ``'greedy'``: not proven for the set).

    Returns
    -------
    ConfigResult
        ``objective`` is ``-gap`` (the quantity minimised), ``bound`` the proven lower bound on it
        (``-max`` of the bounds of the sets not solved, at most the objective), ``nodes`` the SDPs
        solved.
    """
    t0 = time.perf_counter()
    adj = check_reconfiguration(adjacency, degraded)
    budget = max(int(edge_budget), 0)
    cands = non_edges(adj)
    n_sets = sum(math.comb(len(cands), s) for s in range(1, min(budget, len(cands)) + 1))
    nodes, failed = 0, 0
    base = fastest_mixing_weights(adj, eps_diag)
    nodes += 1
    if base.weights is None:
        return ConfigResult(None, None, np.inf, -np.inf, np.inf, nodes, time.perf_counter() - t0,
                            f'solver_error: fastest-mixing SDP {base.status}', failed=1)
    best = (base.gap, (), base)
    duals = [base.dual]
    status = 'optimal'
    unsolved_bound = -np.inf

    def search(sets: list) -> float:
        """Solve the sets that may beat the best; the largest bound of those left unsolved."""
        nonlocal best, nodes, failed
        if not sets:
            return -np.inf
        width = max(len(S) for S in sets)
        # a set padded with the pair (0, 0), whose reduced cost 2 mu_0 >= 0 adds nothing to a bound
        arr = np.array([S + [[0, 0]] * (width - len(S)) for S in sets], np.int64)
        ub = np.min([d.bound(arr) for d in duals], axis=0)
        done = np.zeros(len(sets), bool)
        unsolved = np.zeros(len(sets), bool)   # a failed SDP leaves its set to its bound
        while True:
            open_ = np.flatnonzero(~done & (ub >= best[0] - TIE_TOL))
            if open_.size == 0:
                break
            c = int(open_[np.argmax(ub[open_])])
            done[c] = True
            added = tuple(tuple(int(v) for v in p) for p in sets[c])
            sol = fastest_mixing_weights(with_edges(adj, list(added)), eps_diag)
            nodes += 1
            if sol.weights is None:
                failed += 1
                unsolved[c] = True
                continue
            ub[c] = sol.gap
            if sol.gap > best[0] + TIE_TOL or (sol.gap > best[0] - TIE_TOL
                                              and _preference(added, degraded) < _preference(best[1], degraded)):
                best = (sol.gap, added, sol)
            duals.append(sol.dual)
            ub = np.minimum(ub, sol.dual.bound(arr))
        left = ~done | unsolved
        return float(ub[left].max()) if left.any() else -np.inf

    if n_sets <= MAX_EXACT_SETS:
        sets = [list(c) for s in range(1, min(budget, len(cands)) + 1) for c in itertools.combinations(cands, s)]
        unsolved_bound = search(sets)
    else:
        status = 'greedy'
        for _ in range(budget):
            chosen = [list(p) for p in best[1]]
            sets = [chosen + [list(c)] for c in cands if tuple(c) not in best[1]]
            before = best[1]
            search(sets)
            if best[1] == before:
                break
    solve_s = time.perf_counter() - t0
    gap, added, sol = best
    new_adj = with_edges(adj, list(added))
    bound = -max(gap, unsolved_bound) if status == 'optimal' else -np.inf
    rel = (-gap - bound) / max(abs(gap), 1e-12)
    return ConfigResult(new_adj, sol.weights, -gap, bound, float(rel), nodes, solve_s, status,
                        sorted([list(a) for a in added]), failed=failed)


__all__ = ['MAX_EXACT_SETS', 'TIE_TOL', 'MixingSolution', 'fastest_mixing_weights', 'fastest_mixing_configuration']
