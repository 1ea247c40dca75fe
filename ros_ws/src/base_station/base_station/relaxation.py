"""The configuration-generation MISDP with ``Pi`` relaxed to ``[0, 1]``, rounded, and re-weighted.

What a continuous SDP solver gives for the paper's MISDPs (PICOS and MOSEK do not take integer
variables with semidefinite cones). The relaxation keeps every constraint of
:mod:`base_station.objectives` and lets the off-diagonal entries of ``Pi`` take any value in
``[0, 1]``:

.. math::

    \\min_{A, \\Pi} f(A) \\quad \\text{s.t.} \\quad A 1 = 1,\\ A \\in S^n_+,\\
    \\tfrac1n 1 1^T + (1 - \\nu) I - A \\succeq 0,\\ A_{ii} \\ge \\epsilon,\\
    0 \\le A_{ij} \\le \\Pi_{ij} \\le 1,\\ \\Pi_{ii} = 1,\\ \\Pi = \\Pi^T,\\
    \\textstyle\\sum_{i \\ne j} (\\Pi_{ij} - [A_u]_{ij})^2 \\le 2 e,

``eqn:cons:topology near`` as written: for binary ``Pi`` its left side counts the changed
entries; for ``Pi`` in ``[0, 1]`` it is a convex quadratic (the diagonal is left out, as for
binary ``Pi``: ``A_u`` has zeros there, ``Pi`` ones). Its optimum is a lower bound on the
MISDP's.

Rounding (:func:`round_relaxation`): the ``e`` largest relaxed ``Pi_ij`` among the non-edges of
``A_u`` become edges; values within :data:`ROUNDING_TIE` of the largest left count as tied and
go to the lowest pair ``(i, j)`` (lexicographic). Then the weights are solved again on the
rounded graph by the fixed-graph search (:func:`~base_station.branch_and_bound.generate_configuration`
with ``edge_budget = 0``), proven optimal for that graph. Where the budget does not bind, the
relaxation's ``Pi_ij`` on a non-edge is only bounded below by ``A_ij``: the ranking then follows
the central point Clarabel's interior-point method returns.

cvxpy is imported when a relaxation is built (it is the tests' oracle elsewhere; the other
strategies never import it).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from mtt_msgs_py.types import STATE_DIM

from .branch_and_bound import PROVEN_GAP, ConfigResult, generate_configuration
from .clarabel_settings import cvxpy_options
from .graphs import check_adjacency, check_reconfiguration, non_edges, with_edges
from .objectives import VARIANTS, covariance_scores, information_scores, stack_covariances
from .params import ReconfigParams

#: Relaxed ``Pi`` entries within this of the largest left are tied in the rounding (lowest pair wins).
ROUNDING_TIE = 1e-6


@dataclass
class Relaxation:
    """The relaxed MISDP's solution.

    Attributes
    ----------
    status : str
        ``'optimal'``, ``'infeasible'`` or ``'solver_error: ...'``.
    value : float
        Its optimum, a lower bound on the MISDP's (``inf`` unless optimal).
    weights, pi : ndarray (n, n) or None
        The relaxed ``A`` and ``Pi``.
    solve_s : float
        Wall time [s], cvxpy's compilation included.
    """

    status: str
    value: float
    weights: Optional[np.ndarray]
    pi: Optional[np.ndarray]
    solve_s: float


def solve_relaxation(variant: str, covs: np.ndarray, adjacency: np.ndarray, degraded: int, nu: float,
                     eps_diag: float, budget: int, time_limit_s: Optional[float] = None) -> Relaxation:
    """Solve the relaxed MISDP (module docstring) with cvxpy and Clarabel (the solver's settings of
    :func:`~base_station.clarabel_settings.cvxpy_options`, stopped at ``time_limit_s``).

    ``covs`` is (n, alpha >= 1, 4, 4); the objective is scaled to unit size for the solver and
    ``value`` is in the variant's units (:func:`~base_station.objectives.objective_value`).
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    if variant not in VARIANTS:
        raise ValueError(f'variant: unknown {variant!r}, expected one of {VARIANTS}')
    adj = check_adjacency(adjacency)
    n, alpha = covs.shape[:2]
    A = cp.Variable((n, n), symmetric=True)
    Pi = cp.Variable((n, n), symmetric=True)
    off = 1.0 - np.eye(n)
    cons = [cp.sum(A, axis=1) == 1, A >> 0, np.ones((n, n)) / n + (1 - nu) * np.eye(n) - A >> 0,
            cp.diag(A) >= eps_diag, cp.multiply(off, A) >= 0, cp.multiply(off, A) <= cp.multiply(off, Pi),
            cp.diag(Pi) == 1, Pi >= 0, Pi <= 1,
            cp.sum_squares(cp.multiply(off, Pi - adj.astype(float))) <= 2 * int(budget)]
    if variant == 'tcgmc':
        scale = float(np.trace(covs, axis1=-2, axis2=-1).max()) / STATE_DIM
        info = np.linalg.inv(covs) * scale
        d = STATE_DIM
        terms = []
        for i in range(n):
            for k in range(alpha):
                delta = cp.reshape(A[i, :] @ info[:, k].reshape(n, d * d), (d, d), order='C')
                terms.append(cp.tr_inv(0.5 * (delta + delta.T)))
        obj, unit = cp.sum(cp.hstack(terms)), scale / (n * alpha)
    else:
        if variant == 'rcgmc':
            coef = -information_scores(covs)
        else:
            coef = covariance_scores(covs)
        unit = float(np.abs(coef).max())
        c = coef / unit
        if variant in ('rcgmc', 'rcamc'):
            obj = A[degraded, :] @ c
        elif variant == 'tcamc':
            obj = cp.max(A @ c)
        else:  # tcamc_paper
            obj = cp.sum(A @ c) / n
    problem = cp.Problem(cp.Minimize(obj), cons)
    try:
        with warnings.catch_warnings():  # the status says it; the core does not warn
            warnings.simplefilter('ignore', UserWarning)
            problem.solve(solver=cp.CLARABEL, **cvxpy_options(time_limit_s))
    except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
        return Relaxation(f'solver_error: {exc}'[:300], np.inf, None, None, time.perf_counter() - t0)
    st = problem.status
    if st in ('infeasible', 'infeasible_inaccurate'):
        return Relaxation('infeasible', np.inf, None, None, time.perf_counter() - t0)
    if st != 'optimal':
        return Relaxation(f'solver_error: {st}', np.inf, None, None, time.perf_counter() - t0)
    return Relaxation('optimal', float(problem.value) * unit, np.array(A.value), np.array(Pi.value),
                      time.perf_counter() - t0)


def round_relaxation(pi: np.ndarray, adjacency: np.ndarray, budget: int, tie: float = ROUNDING_TIE) -> list:
    """The ``budget`` non-edges of ``adjacency`` with the largest relaxed ``pi`` (module docstring), ``[i, j]``, ``i < j``.

    Taken one at a time: the largest value left, and among the values within ``tie`` of it the
    lowest pair (lexicographic).
    """
    cands = non_edges(adjacency)
    p = np.asarray(pi, float)
    left = list(range(len(cands)))
    chosen = []
    for _ in range(min(int(budget), len(cands))):
        best = max(p[cands[k]] for k in left)
        k = next(k for k in left if p[cands[k]] >= best - tie)  # left is in lexicographic order
        chosen.append(list(cands[k]))
        left.remove(k)
    return sorted(chosen)


def relaxed_configuration(variant: str, covariances: list, adjacency: np.ndarray, degraded: int,
                          params: ReconfigParams, current_weights: Optional[np.ndarray] = None) -> ConfigResult:
    """The relaxed MISDP solved once, rounded, and the weights solved again on the rounded graph.

    Returns
    -------
    ConfigResult
        ``proves = 'weights'``: ``bound`` and ``gap`` are those of the weights on the rounded
        graph (the fixed-graph search). ``details``: ``relaxed_objective`` (the relaxation's
        optimum, a lower bound on the MISDP's), ``rounding_gap`` (``(objective -
        relaxed_objective) / |objective|``, an upper bound on how far the configuration is from
        the MISDP's optimum), ``misdp_proven`` (that gap at most
        :data:`~base_station.branch_and_bound.PROVEN_GAP`: the rounding is then the MISDP's
        optimum too), ``relaxed_pi`` (``[i, j, Pi_ij]`` of the rounded edges) and
        ``relaxation_s``. ``'no_tgcs'`` with ``alpha = 0``; a failed or infeasible relaxation
        returns ``adjacency = None`` and its status.
    """
    t0 = time.perf_counter()
    adj = check_reconfiguration(adjacency, degraded)
    n = adj.shape[0]
    covs = stack_covariances(covariances, n)[:, :int(params.max_alpha)]
    nu = params.margin(adj)
    # the weights on the rounded graph are bounded by the margin of the graph in force
    fixed = replace(params, edge_budget=0, nu=nu, nu_rule='exact')
    if covs.shape[1] == 0 or n == 1:
        return generate_configuration(variant, list(covs), adj, degraded, fixed, current_weights)
    rel = solve_relaxation(variant, covs, adj, int(degraded), nu, params.eps_diag, int(params.edge_budget),
                           params.time_limit_s)
    if rel.status != 'optimal':
        return ConfigResult(None, None, np.inf, -np.inf, np.inf, 1, time.perf_counter() - t0, rel.status, nu=nu,
                            proves='weights', details={'relaxation_s': rel.solve_s})
    added = round_relaxation(rel.pi, adj, int(params.edge_budget))
    res = generate_configuration(variant, list(covs), with_edges(adj, added), degraded, fixed, current_weights,
                                 time_limit_s=max(params.time_limit_s - (time.perf_counter() - t0), 1e-3))
    res.added, res.proves, res.nodes, res.solve_s = added, 'weights', res.nodes + 1, time.perf_counter() - t0
    res.details = {'relaxed_objective': rel.value, 'relaxation_s': rel.solve_s,
                   'relaxed_pi': [[i, j, float(rel.pi[i, j])] for i, j in added]}
    if res.ok:
        rounding = float(max(res.objective - rel.value, 0.0) / max(abs(res.objective), 1e-12))
        res.details.update(rounding_gap=rounding, misdp_proven=bool(res.proven and rounding <= PROVEN_GAP))
    return res


__all__ = ['ROUNDING_TIE', 'Relaxation', 'solve_relaxation', 'round_relaxation', 'relaxed_configuration']
