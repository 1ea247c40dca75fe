"""Exhaustive enumeration of admissible graphs: the test oracle and the benchmark's reference.

Independent of the branch and bound and of its edge-weight solver: one continuous SDP per
admissible ``Pi``, each through the dense cvxpy model of :mod:`base_station.dense_model` (the graph
``Pi`` a Parameter, so the model is compiled once per instance, ``0 <= A_ij <= Pi_ij`` written
directly as in the paper, ``eqn:cons:adj off diag max``).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .dense_model import DenseGraphModel
from .graphs import SUPPORT_TOL, check_adjacency, connectivity_margin, is_connected
from .objectives import clean_weights, objective_value, stack_covariances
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
    model = DenseGraphModel(variant, covs, int(degraded), connectivity_margin(n, params.nu), params.eps_diag)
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


__all__ = ['EnumerationResult', 'admissible_graphs', 'enumerate_configurations', 'SUPPORT_TOL']
