"""The configuration-generation MISDPs (paper Sec. Configuration Generation): their objectives, numpy only.

Every variant minimises a function of the fusion weights ``A`` subject to (paper labels)
``eqn:cons:unity sum`` ``A 1 = 1``, ``A`` symmetric PSD, ``eqn:cons:connectivity``
``(1/n) 1 1^T + (1 - nu) I - A >= 0``, ``eqn:cons:adj diag`` ``A_ii >= eps``,
``eqn:cons:adj off diag min/max`` ``0 <= A_ij <= Pi_ij`` and ``eqn:cons:topology near``
``|changed off-diagonal entries of Pi| <= e``. This module evaluates the objectives and the
fused covariances at given weights with numpy (what the base station needs at run time); the
branch and bound solves the MISDPs on :mod:`base_station.fixed_graph`, and the cvxpy model of
:mod:`base_station.enumeration` is the independent oracle of the tests.

Removing an edge only shrinks the feasible set of ``A`` and no objective depends on ``Pi``, so
the binary variables are the candidate *additions* ``x_c`` (the current graph's non-edges):
``Pi = A_u + sum_c x_c E_c``, ``sum_c x_c <= e``. This is exact: any admissible ``Pi`` with a
removal is dominated by the same ``A`` with the edge kept.

Variants
--------
``rcgmc`` (``eqn: agent GM MISDP obj``)
    ``- sum_j A_{iota j} t_j``, ``t_j = (1/alpha) Tr((P~_j)^-1)``: the degraded robot's fused
    information (``eqn: GMF covariance rule``), maximised.
``rcamc`` (``eqn: agent AM MISDP obj``)
    ``sum_j A_{iota j} Tr(P~_j) / Ws`` with ``Ws = alpha`` (any positive constant gives the same
    argmin): the degraded robot's mean fused T-GC covariance trace (``eqn: AMF covariance rule``).
``tcgmc`` (``eqn: team GM MISDP obj``)
    ``(1/(n alpha)) sum_i sum_k Tr((sum_j A_ij P_jk^-1)^-1)``. The paper's LMI
    ``[[P_bar, I], [I, Delta_bar]] >= 0`` is block diagonal; it is split into ``n alpha`` LMIs
    ``[[Y_ik, I], [I, Delta_ik]] >= 0`` of size 8, one per fused covariance
    ``Delta_ik^-1`` (:func:`fused_gmf_covariances`).
``tcamc_paper`` (paper's TCAMC)
    ``(1/(n alpha)) Tr(Delta_bar) = (1/(n alpha)) sum_j Tr(P~_j)``: a constant because the columns
    of ``A`` sum to one, so every feasible configuration is optimal. Kept for comparison.
``tcamc`` (ours)
    ``max_i (1/alpha) sum_j A_ij Tr(P~_j)``: the worst robot's mean fused covariance trace
    under AMF. The team's total is invariant (the paper's degeneracy), so what a team-centric AMF
    strategy can change is how the accuracy is distributed; minimising the worst robot's trace
    protects every robot's tracks (not only the degraded one's), reduces to a linear epigraph
    (cheap relaxations), and for a single degraded robot favours spreading its weight over good
    neighbours while not starving them.
"""

from __future__ import annotations

import numpy as np

from mtt_msgs_py.types import STATE_DIM, check_covariances

from .graphs import check_adjacency

VARIANTS = ('rcgmc', 'tcgmc', 'rcamc', 'tcamc', 'tcamc_paper')


def stack_covariances(covariances: list, n: int) -> np.ndarray:
    """Validate and stack the per-robot T-GC covariances into an ``(n, alpha, 4, 4)`` array."""
    if len(covariances) != n:
        raise ValueError(f'covariances: expected {n} robots, got {len(covariances)}')
    arrs = [np.asarray(c, dtype=float).reshape(-1, STATE_DIM, STATE_DIM) if np.size(c) else
            np.zeros((0, STATE_DIM, STATE_DIM)) for c in covariances]
    alphas = {a.shape[0] for a in arrs}
    if len(alphas) != 1:
        raise ValueError(f'covariances: every robot needs the same alpha, got counts {[a.shape[0] for a in arrs]}')
    out = np.stack(arrs)
    if not np.all(np.isfinite(out)):
        raise ValueError('covariances: contain NaN or inf')
    check_covariances('covariances', out.reshape(-1, STATE_DIM, STATE_DIM))
    return out


def information_scores(covs: np.ndarray) -> np.ndarray:
    """``t_j = (1/alpha) Tr((P~_j)^-1)`` for every robot (RCGMC coefficients), shape (n,)."""
    return np.trace(np.linalg.inv(covs), axis1=-2, axis2=-1).mean(axis=1)


def covariance_scores(covs: np.ndarray) -> np.ndarray:
    """``c_j = (1/alpha) Tr(P~_j)`` for every robot (AMF coefficients, ``Ws = alpha``), shape (n,)."""
    return np.trace(covs, axis1=-2, axis2=-1).mean(axis=1)


def check_problem(variant: str, covs: np.ndarray, adjacency: np.ndarray, degraded: int) -> np.ndarray:
    """Validate the inputs of one configuration problem; return the adjacency as a bool array.

    Raises
    ------
    ValueError
        On an unknown variant, ``covs`` not of shape (n, alpha >= 1, 4, 4) for the n robots of
        ``adjacency``, or ``degraded`` outside ``[0, n)``.
    """
    if variant not in VARIANTS:
        raise ValueError(f'variant: unknown {variant!r}, expected one of {VARIANTS}')
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    if covs.ndim != 4 or covs.shape[0] != n or covs.shape[1] < 1:
        raise ValueError(f'covs: expected shape (n, alpha >= 1, 4, 4), got {covs.shape}')
    if not 0 <= degraded < n:
        raise ValueError(f'degraded: must be in [0, {n}), got {degraded!r}')
    return adj


def objective_value(variant: str, weights: np.ndarray, covs: np.ndarray, degraded: int) -> float:
    """A variant's objective (module docstring) at the weights ``A``; ``covs`` is (n, alpha, 4, 4).

    Used for every reported objective, so a result's value never depends on a solver's scaling.
    """
    A = np.asarray(weights, float)
    n, alpha = covs.shape[:2]
    if alpha == 0:
        return 0.0
    if variant == 'rcgmc':
        return float(-A[degraded] @ information_scores(covs))
    if variant == 'rcamc':
        return float(A[degraded] @ covariance_scores(covs))
    if variant == 'tcamc':
        return float((A @ covariance_scores(covs)).max())
    if variant == 'tcamc_paper':
        return float(A.sum(axis=0) @ covariance_scores(covs) / n)
    if variant == 'tcgmc':
        return float(np.trace(fused_gmf_covariances(A, covs), axis1=-2, axis2=-1).sum() / (n * alpha))
    raise ValueError(f'variant: unknown {variant!r}, expected one of {VARIANTS}')


def fused_gmf_covariances(weights: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """One-step GMF covariances ``(sum_j A_ij P_jk^-1)^-1`` (``eqn: GMF covariance rule``), (n, alpha, 4, 4)."""
    info = np.linalg.inv(covs)
    return np.linalg.inv(np.einsum('ij,jkab->ikab', np.asarray(weights, float), info))


def fused_amf_covariances(weights: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """One-step AMF covariances ``sum_j A_ij P_jk`` (``eqn: AMF covariance rule``), (n, alpha, 4, 4)."""
    return np.einsum('ij,jkab->ikab', np.asarray(weights, float), covs)


def clean_weights(weights: np.ndarray, allowed: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Clip and renormalise a solver's ``A``: symmetric, zero off ``allowed``, rows summing to 1.

    Off-diagonal entries below ``tol`` (Clarabel leaves about -5e-11) or outside ``allowed`` are
    zeroed; the diagonal absorbs the change so ``A 1 = 1`` holds to rounding.
    """
    w = 0.5 * (np.asarray(weights, float) + np.asarray(weights, float).T)
    off = np.where(np.asarray(allowed, bool) & (w > tol), w, 0.0)
    np.fill_diagonal(off, 0.0)
    np.fill_diagonal(off, 1.0 - off.sum(axis=1))
    return off


__all__ = ['VARIANTS', 'stack_covariances', 'information_scores', 'covariance_scores',
           'check_problem', 'objective_value', 'fused_gmf_covariances', 'fused_amf_covariances', 'clean_weights']
