"""Exhaustive enumeration of admissible graphs: the test oracle and the benchmark's reference.

Independent of the branch and bound: its own cvxpy model with the graph ``Pi`` as a Parameter
(DPP, compiled once per instance), ``0 <= A_ij <= Pi_ij`` written directly as in the paper
(``eqn:cons:adj off diag max``), one continuous SDP per admissible ``Pi``.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Optional

import warnings

import cvxpy as cp
import numpy as np

from mtt_msgs_py.types import STATE_DIM

from .fixed_graph import CHORDAL_MERGE_METHOD
from .graphs import SUPPORT_TOL, check_adjacency, connectivity_margin, is_connected
from .objectives import VARIANTS, clean_weights, covariance_scores, information_scores, objective_value, stack_covariances
from .params import ReconfigParams


@dataclass
class EnumerationResult:
    """Best configuration over all admissible ``Pi`` (ties -> fewer changed edges).

    ``evaluated`` counts the SDPs solved, ``infeasible`` those with no feasible ``A`` (e.g. a
    disconnected ``Pi``), ``failed`` those the solver could not solve (Clarabel sometimes ends a
    disconnected graph as "inaccurate" instead of infeasible), ``failed_connected`` the failures
    on connected graphs (a real oracle failure).
    """

    adjacency: Optional[np.ndarray]
    weights: Optional[np.ndarray]
    objective: float
    evaluated: int
    infeasible: int
    failed: int
    solve_s: float
    changed: int = 0
    failed_connected: int = 0
    first_solve_s: float = 0.0


class FixedGraphModel:
    """``min f(A)`` over the weights supported on a given graph ``Pi`` (a cvxpy Parameter)."""

    def __init__(self, variant: str, covs: np.ndarray, degraded: int, nu: float, eps_diag: float) -> None:
        n, alpha = covs.shape[:2]
        self.n = n
        A = cp.Variable((n, n), symmetric=True)
        self.A = A
        self.pi = cp.Parameter((n, n), nonneg=True)
        off = 1.0 - np.eye(n)
        cons = [cp.sum(A, axis=1) == 1, A >> 0, np.ones((n, n)) / n + (1 - nu) * np.eye(n) - A >> 0,
                cp.diag(A) >= eps_diag, cp.multiply(off, A) >= 0, cp.multiply(off, A) <= self.pi]
        if variant == 'rcgmc':
            obj = -A[degraded, :] @ information_scores(covs)
        elif variant == 'rcamc':
            obj = A[degraded, :] @ covariance_scores(covs)
        elif variant == 'tcamc_paper':
            obj = cp.sum(A @ covariance_scores(covs)) / n
        elif variant == 'tcamc':
            obj = cp.max(A @ covariance_scores(covs))
        elif variant == 'tcgmc':
            d = STATE_DIM
            info = np.linalg.inv(covs)
            terms = []
            for i in range(n):
                for k in range(alpha):
                    delta = cp.reshape(A[i, :] @ info[:, k].reshape(n, d * d), (d, d), order='C')
                    # Tr(Delta^-1) directly (cvxpy's tr_inv atom), not the Schur-complement blocks.
                    terms.append(cp.tr_inv(0.5 * (delta + delta.T)))
            obj = cp.sum(cp.hstack(terms)) / (n * alpha)
        else:
            raise ValueError(f'variant: unknown {variant!r}, expected one of {VARIANTS}')
        self.problem = cp.Problem(cp.Minimize(obj), cons)

    def solve(self, pi: np.ndarray, time_limit_s: Optional[float] = None, tol: Optional[float] = None) -> tuple:
        """``(status, value, A)`` for the graph ``pi`` (bool, zero diagonal); Clarabel stops at ``time_limit_s``.

        ``tol``: Clarabel's gap and feasibility tolerances (default its own, 1e-8; at that, an ``A``
        that is PSD only to -7e-9 can score 2e-7 below the optimum on badly scaled instances).
        """
        self.pi.value = np.asarray(pi, float)
        opts = {'chordal_decomposition_merge_method': CHORDAL_MERGE_METHOD}
        if time_limit_s is not None:
            opts['time_limit'] = max(float(time_limit_s), 1e-3)
        if tol is not None:
            opts.update(tol_gap_abs=float(tol), tol_gap_rel=float(tol), tol_feas=float(tol))
        try:
            with warnings.catch_warnings():  # the status says it; the core does not warn
                warnings.simplefilter('ignore', UserWarning)
                self.problem.solve(solver=cp.CLARABEL, **opts)
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            return f'solver_error: {exc}', np.inf, None
        st = self.problem.status
        if st in ('infeasible', 'infeasible_inaccurate'):
            return 'infeasible', np.inf, None
        if st != 'optimal':
            return f'solver_error: {st}', np.inf, None
        return 'optimal', float(self.problem.value), np.array(self.A.value)


def admissible_graphs(adjacency: np.ndarray, budget: int, additions_only: bool = False):
    """Yield ``(Pi, changed pairs)`` for every symmetric ``Pi`` within ``budget`` changed edges.

    With ``additions_only`` only the current non-edges may change (enough for the optimum, since
    removals never lower an objective); otherwise any pair may flip (connected or not).
    """
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if not (additions_only and adj[i, j])]
    for k in range(0, budget + 1):
        for combo in itertools.combinations(pairs, k):
            pi = adj.copy()
            for i, j in combo:
                pi[i, j] = pi[j, i] = not adj[i, j]
            yield pi, combo


def enumerate_configurations(variant: str, covariances: list, adjacency: np.ndarray, degraded: int,
                             params: ReconfigParams, additions_only: bool = False,
                             time_limit_s: Optional[float] = None) -> EnumerationResult:
    """Solve every admissible ``Pi`` as a continuous SDP and return the best (the MISDP's optimum).

    Ties within ``params.rel_gap`` (relative) go to fewer changed edges. ``time_limit_s`` stops
    early (the result then covers only the graphs evaluated).
    """
    t0 = time.perf_counter()
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    covs = stack_covariances(covariances, n)
    if covs.shape[1] == 0:
        raise ValueError('covariances: alpha = 0, nothing to enumerate')
    model = FixedGraphModel(variant, covs, int(degraded), connectivity_margin(n, params.nu), params.eps_diag)
    best = (np.inf, 0, None, None)
    evaluated = infeasible = failed = failed_connected = 0
    first_s = 0.0
    for pi, combo in admissible_graphs(adj, int(params.edge_budget), additions_only):
        if time_limit_s is not None and time.perf_counter() - t0 > time_limit_s:
            break
        evaluated += 1
        # Disconnected graphs are solved too: the connectivity LMI must reject them.
        status, value, A = model.solve(pi)
        if evaluated == 1:
            first_s = time.perf_counter() - t0  # includes cvxpy's one-off compilation
        if status == 'infeasible':
            infeasible += 1
            continue
        if status != 'optimal':
            failed += 1
            failed_connected += int(is_connected(pi))
            continue
        eff = len(combo)
        tol = params.rel_gap * max(abs(best[0]), 1e-12) if np.isfinite(best[0]) else 0.0
        if value < best[0] - tol or (abs(value - best[0]) <= tol and eff < best[1]):
            best = (value, eff, pi, A)
    if best[2] is None:
        return EnumerationResult(None, None, np.inf, evaluated, infeasible, failed, time.perf_counter() - t0,
                                 failed_connected=failed_connected, first_solve_s=first_s)
    w = clean_weights(best[3], best[2])
    return EnumerationResult(best[2], w, objective_value(variant, w, covs, int(degraded)), evaluated, infeasible,
                             failed, time.perf_counter() - t0, best[1], failed_connected, first_s)


__all__ = ['EnumerationResult', 'FixedGraphModel', 'admissible_graphs', 'enumerate_configurations', 'SUPPORT_TOL']
