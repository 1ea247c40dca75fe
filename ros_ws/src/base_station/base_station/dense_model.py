"""The fixed-graph SDP in the paper's own variables: the dense ``A`` as a cvxpy variable.

``min f(A)`` over the symmetric ``A`` supported on a graph ``Pi`` (a cvxpy Parameter, so the model
is compiled once per instance and solved for many graphs), with the constraints written as in
the paper: ``eqn:cons:unity sum``, ``A in S^n_+``, ``eqn:cons:connectivity``,
``eqn:cons:adj diag`` and ``0 <= A_ij <= Pi_ij`` (``eqn:cons:adj off diag min/max``).

Two users, neither imported by the other: the exhaustive enumeration
(:mod:`base_station.enumeration`, the test oracle) and, as the last rung of its retry ladder, the
edge-weight solver :class:`~base_station.fixed_graph.FixedGraphSolver`, which gets this model
injected (its ``fallback`` argument) rather than importing it. cvxpy is imported when a model is
built, so the solver runs without cvxpy installed (its last rung then fails like the others).
"""

from __future__ import annotations

import warnings
from typing import Optional

import numpy as np

from mtt_msgs_py.types import STATE_DIM

from .clarabel_settings import cvxpy_options
from .objectives import VARIANTS, covariance_scores, information_scores


class DenseGraphModel:
    """``min f(A)`` over the weights supported on a given graph ``Pi`` (a cvxpy Parameter).

    Parameters
    ----------
    variant : str
        One of :data:`base_station.objectives.VARIANTS`.
    covs : ndarray, shape (n, alpha, 4, 4)
        T-GC covariances.
    degraded : int
        ``iota`` (robot-centric variants).
    nu, eps_diag : float
        Connectivity margin and diagonal lower bound.

    Raises
    ------
    ValueError
        If ``variant`` is unknown.
    ImportError
        If cvxpy is not installed.
    """

    def __init__(self, variant: str, covs: np.ndarray, degraded: int, nu: float, eps_diag: float) -> None:
        import cvxpy as cp
        self._cp = cp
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
        ``status`` is ``'optimal'``, ``'infeasible'`` or ``'solver_error: ...'`` (then ``value`` is
        inf and ``A`` None).
        """
        cp = self._cp
        self.pi.value = np.asarray(pi, float)
        try:
            with warnings.catch_warnings():  # the status says it; the core does not warn
                warnings.simplefilter('ignore', UserWarning)
                self.problem.solve(solver=cp.CLARABEL, **cvxpy_options(time_limit_s, tol))
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            return f'solver_error: {exc}', np.inf, None
        st = self.problem.status
        if st in ('infeasible', 'infeasible_inaccurate'):
            return 'infeasible', np.inf, None
        if st != 'optimal':
            return f'solver_error: {st}', np.inf, None
        return 'optimal', float(self.problem.value), np.array(self.A.value)


__all__ = ['DenseGraphModel']
