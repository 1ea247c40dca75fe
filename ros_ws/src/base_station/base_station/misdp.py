"""The four configuration-generation MISDPs (paper Sec. Configuration Generation) as cvxpy models.

Every variant minimises a function of the fusion weights ``A`` subject to (paper labels)
``eqn:cons:unity sum`` ``A 1 = 1``, ``A`` symmetric PSD, ``eqn:cons:connectivity``
``(1/n) 1 1^T + (1 - nu) I - A >= 0``, ``eqn:cons:adj diag`` ``A_ii >= eps``,
``eqn:cons:adj off diag min/max`` ``0 <= A_ij <= Pi_ij`` and ``eqn:cons:topology near``
``|changed off-diagonal entries of Pi| <= e``.

Removing an edge only shrinks the feasible set of ``A`` and no objective depends on ``Pi``, so
the binary variables are the candidate *additions* ``x_c`` (the current graph's non-edges):
``Pi = A_u + sum_c x_c E_c``, ``sum_c x_c <= e``. This is exact: any admissible ``Pi`` with a
removal is dominated by the same ``A`` with the edge kept. :class:`RelaxationModel` compiles the
continuous relaxation ``0 <= lo <= x <= hi <= 1`` once, with ``lo``/``hi`` as cvxpy Parameters
(DPP), so every branch-and-bound node and every candidate evaluation reuses it.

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
    ``[[Y_ik, I], [I, Delta_ik]] >= 0`` of size 8 (``monolithic=True`` builds the paper's form).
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

from dataclasses import dataclass
from typing import Optional

import warnings

import numpy as np

from mtt_msgs_py.types import STATE_DIM, check_covariances

from .graphs import check_adjacency, non_edges


class _LazyCvxpy:
    """``cvxpy``, imported on first use: the base station's default search needs only numpy and
    Clarabel, and cvxpy's import (about 1.6 s) would weigh on every node start-up."""

    def __getattr__(self, name: str):
        import cvxpy
        return getattr(cvxpy, name)


cp = _LazyCvxpy()

VARIANTS = ('rcgmc', 'tcgmc', 'rcamc', 'tcamc', 'tcamc_paper')
LINEAR_VARIANTS = ('rcgmc', 'rcamc', 'tcamc', 'tcamc_paper')
#: Upper bound on any off-diagonal entry of a feasible ``A`` (see RelaxationModel).
LINK_BOUND = 0.5
#: Relative safety margin on bounds from solves Clarabel reports as 'optimal_inaccurate'.
INACCURATE_MARGIN = 1e-5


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
    """Evaluate a variant's objective at the weights ``A`` with numpy (independent of cvxpy)."""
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


@dataclass
class NodeSolution:
    """One continuous solve of the relaxation.

    ``value`` is the solver's optimum (a lower bound on every integer point of the node), ``x``
    the relaxed additions, ``weights`` the raw ``A``; ``mu`` and ``lam`` are the duals of
    ``A_c <= x_c`` and ``sum x <= e`` and ``lagrangian`` is ``G = f(A*) + mu . A*_C``, from which
    :meth:`RelaxationModel.child_bound` bounds any restriction of the node.
    """

    status: str
    value: float = np.inf
    x: Optional[np.ndarray] = None
    weights: Optional[np.ndarray] = None
    mu: Optional[np.ndarray] = None
    lam: float = 0.0
    lagrangian: float = -np.inf
    inaccurate: bool = False
    bound_value: Optional[float] = None

    @property
    def bound(self) -> float:
        """Lower bound this solve proves for its node (``value``, less a margin if inaccurate)."""
        return self.value if self.bound_value is None else self.bound_value

    @property
    def ok(self) -> bool:
        return self.status == 'optimal'


class RelaxationModel:
    """Compiled continuous relaxation of one variant for one instance (see module docstring).

    Parameters
    ----------
    variant : str
        One of :data:`VARIANTS`.
    covs : ndarray, shape (n, alpha, 4, 4)
        T-GC covariances; ``alpha >= 1``.
    adjacency : ndarray of bool, shape (n, n)
        Current graph ``A_u``; its edges are kept, its non-edges are the candidates.
    degraded : int
        Index ``iota`` of the degraded robot (robot-centric variants).
    nu, eps_diag : float
        Connectivity margin and diagonal lower bound.
    budget : int
        ``e``.
    monolithic : bool
        TCGMC only: build the paper's single LMI instead of the ``n alpha`` blocks.
    strengthen : bool
        Add the valid inequalities below (default); False gives the plain relaxation
        ``A_c <= x_c`` (for measuring what they buy).
    hull : bool, optional
        TCGMC with ``e = 1``: per-row disjunctive formulation (see :meth:`_tcgmc_hull`); default on
        exactly then.
    hull_individual : set of int, optional
        Candidates that get their own disjunct; the other candidates of a row share one
        (a coarser but still valid hull). Default: every candidate.

    Notes
    -----
    Two families of valid inequalities tighten the relaxation without changing any integer
    point's value. (1) ``A_c <= x_c / 2``: any symmetric PSD doubly stochastic ``A`` has
    ``A_ij^2 <= A_ii A_jj`` and ``A_ii, A_jj <= 1 - A_ij``, so ``A_ij <= 1/2``. (2) Vertex cuts
    ``sum_{c incident to v} A_c <= e sqrt(A_vv)`` for every robot ``v``: at most ``e`` candidate
    edges are active and each has ``A_vc <= sqrt(A_vv A_cc) <= sqrt(A_vv)``. (3) Degree cuts
    ``1 / A_vv <= deg_v + 1 + sum_{c incident to v} x_c``: for PSD ``A`` and the support ``S`` of row
    ``v``, ``(sum_S A_vj)^2 <= A_vv 1^T A_SS 1 <= A_vv (|S| - sum_S A_vj)`` (rows sum to one), i.e.
    ``A_vv >= 1 / (|S| + 1)``. The plain relaxation spreads the weight over many fractional edges
    (each adding PSD room, letting ``A_vv`` fall); the cuts cap what ``e`` real edges could carry.
    """

    def __init__(self, variant: str, covs: np.ndarray, adjacency: np.ndarray, degraded: int, nu: float,
                 eps_diag: float, budget: int, monolithic: bool = False, strengthen: bool = True,
                 hull: Optional[bool] = None, hull_individual: Optional[set] = None) -> None:
        adj = check_problem(variant, covs, adjacency, degraded)
        n = adj.shape[0]
        self.variant, self.n, self.alpha, self.degraded = variant, n, covs.shape[1], int(degraded)
        self.covs, self.adjacency, self.budget = covs, adj, int(budget)
        self.candidates = non_edges(adj) if budget > 0 else []
        m = len(self.candidates)
        self.m = m
        # The row hull needs "at most one addition" (e = 1) and is only worth it for TCGMC.
        self.hull = (variant == 'tcgmc' and budget == 1 and m > 0 and not monolithic) if hull is None else bool(hull)
        self.hull_individual = hull_individual
        A = cp.Variable((n, n), symmetric=True)
        self.A = A
        iu, ju = np.triu_indices(n, 1)
        cons = [cp.sum(A, axis=1) == 1, A >> 0,
                np.ones((n, n)) / n + (1.0 - nu) * np.eye(n) - A >> 0,
                cp.diag(A) >= eps_diag]
        if iu.size:
            cons.append(A[iu, ju] >= 0)
        forbid = np.triu(~adj, 1)
        if m:
            ci = np.array([c[0] for c in self.candidates])
            cj = np.array([c[1] for c in self.candidates])
            self.x = cp.Variable(m)
            self.lo = cp.Parameter(m, nonneg=True)
            self.hi = cp.Parameter(m, nonneg=True)
            # A_ij <= 1/2 for any symmetric PSD doubly stochastic A (A_ij^2 <= A_ii A_jj and
            # A_ii, A_jj <= 1 - A_ij), so A_c <= x_c / 2 is valid and tighter than A_c <= x_c.
            self.link_bound = LINK_BOUND if strengthen else 1.0
            self.link = A[ci, cj] <= self.link_bound * self.x
            self.budget_con = cp.sum(self.x) <= budget
            cons += [self.link, self.budget_con, self.x >= self.lo, self.x <= self.hi]
            if strengthen:
                deg = adj.sum(axis=1)
                for v in range(n):
                    inc = [k for k, (a, b) in enumerate(self.candidates) if v in (a, b)]
                    if not inc:
                        continue
                    if len(inc) > budget:
                        cons.append(cp.sum(A[ci[inc], cj[inc]]) <= budget * cp.sqrt(A[v, v]))
                    cons.append(cp.inv_pos(A[v, v]) <= deg[v] + 1 + cp.sum(self.x[inc]))
            forbid[ci, cj] = False
        fi, fj = np.nonzero(forbid)
        if fi.size:
            cons.append(A[fi, fj] == 0)
        self.scale = 1.0
        obj = self._objective(variant, covs, cons, monolithic)
        self.problem = cp.Problem(cp.Minimize(obj), cons)

    def _objective(self, variant: str, covs: np.ndarray, cons: list, monolithic: bool) -> cp.Expression:
        A, n, alpha, i = self.A, self.n, self.alpha, self.degraded
        if variant in ('rcgmc', 'rcamc', 'tcamc', 'tcamc_paper'):
            coef = -information_scores(covs) if variant == 'rcgmc' else covariance_scores(covs)
            # The solver sees coefficients of unit size; values are scaled back in solve().
            self.scale = float(np.abs(coef).max())
            c = coef / self.scale
            if variant in ('rcgmc', 'rcamc'):
                return A[i, :] @ c
            if variant == 'tcamc_paper':
                return cp.sum(A @ c) / n
            s = cp.Variable()
            cons.append(A @ c <= s)
            return s
        info = np.linalg.inv(covs)
        self.scale = float(np.trace(covs, axis1=-2, axis2=-1).max()) / STATE_DIM
        info_s = info * self.scale
        d = STATE_DIM
        eye = np.eye(d)
        if monolithic:
            N = n * alpha * d
            P = cp.Variable((N, N), symmetric=True)
            blocks = []
            for r in range(n):
                for k in range(alpha):
                    blocks.append(cp.reshape(A[r, :] @ info_s[:, k].reshape(n, d * d), (d, d), order='C'))
            Z = [[None] * (n * alpha) for _ in range(n * alpha)]
            for b in range(n * alpha):
                for b2 in range(n * alpha):
                    Z[b][b2] = blocks[b] if b == b2 else np.zeros((d, d))
            Dbar = cp.bmat(Z)
            M = cp.bmat([[P, np.eye(N)], [np.eye(N), Dbar]])
            cons.append(0.5 * (M + M.T) >> 0)
            return cp.trace(P) / (n * alpha)
        if self.hull:
            return self._tcgmc_hull(info_s, cons)
        total = 0
        for k in range(alpha):
            Dk = A @ info_s[:, k].reshape(n, d * d)
            for r in range(n):
                Y = cp.Variable((d, d), symmetric=True)
                Delta = cp.reshape(Dk[r], (d, d), order='C')
                M = cp.bmat([[Y, eye], [eye, Delta]])
                cons.append(0.5 * (M + M.T) >> 0)
                total = total + cp.trace(Y)
        return total / (n * alpha)

    def _tcgmc_hull(self, info_s: np.ndarray, cons: list) -> cp.Expression:
        """TCGMC objective through the per-row disjunctive (perspective) formulation, ``e = 1``.

        With one addition at most, row ``r`` of ``A`` is supported either on its current closed
        neighbourhood ``B_r`` (weight ``lam_0 = 1 - sum_{c at r} x_c``) or on ``B_r + {u_c}`` for one
        candidate ``c = (r, u_c)`` (``lam_c = x_c``). Writing ``A_r = sum_d p_d`` with ``p_d >= 0``
        supported on disjunct ``d`` and ``1^T p_d = lam_d``, the perspective of
        ``Tr((sum_j a_j Q_jk)^-1)`` is ``lam^2 Tr(M^-1)``, i.e. ``[[Y, lam I], [lam I, M(p_d)]] >= 0``
        (Ceria-Soares / Balas hull of the row's disjunction). At binary ``x`` it reproduces the
        objective exactly; for fractional ``x`` it forbids the relaxation's trick of spreading a
        little weight over many edges (the plain relaxation's main weakness).
        """
        A, n, alpha, d = self.A, self.n, self.alpha, STATE_DIM
        adj = self.adjacency
        eye = np.eye(d)
        total = 0
        for r in range(n):
            base = [r] + [int(j) for j in np.flatnonzero(adj[r])]
            inc = [(k, b if a == r else a) for k, (a, b) in enumerate(self.candidates) if r in (a, b)]
            lam0 = 1 - cp.sum(self.x[[k for k, _ in inc]]) if inc else 1.0
            own = [(k, u) for k, u in inc if self.hull_individual is None or k in self.hull_individual]
            shared = [(k, u) for k, u in inc if not (self.hull_individual is None or k in self.hull_individual)]
            parts = [(base, lam0)] + [(base + [u], self.x[k]) for k, u in own]
            if shared:
                # One disjunct for "the addition at r is one of these": their union support.
                parts.append((base + [u for _, u in shared], cp.sum(self.x[[k for k, _ in shared]])))
            sums = {j: 0 for j in base}
            for support, lam in parts:
                pvar = cp.Variable(len(support), nonneg=True)
                cons.append(cp.sum(pvar) == lam)
                for idx, j in enumerate(support):
                    sums[j] = sums.get(j, 0) + pvar[idx]
                for k in range(alpha):
                    Mk = cp.reshape(pvar @ info_s[support, k].reshape(len(support), d * d), (d, d), order='C')
                    Y = cp.Variable((d, d), symmetric=True)
                    blk = cp.bmat([[Y, lam * eye], [lam * eye, Mk]])
                    cons.append(0.5 * (blk + blk.T) >> 0)
                    total = total + cp.trace(Y)
            for j, expr in sums.items():
                cons.append(A[r, j] == expr)
        return total / (n * alpha)

    def solve(self, lo: Optional[np.ndarray] = None, hi: Optional[np.ndarray] = None) -> NodeSolution:
        """Solve the relaxation with ``lo <= x <= hi`` (fixed graph when ``lo == hi``)."""
        if self.m:
            self.lo.value = np.zeros(self.m) if lo is None else np.asarray(lo, float)
            self.hi.value = np.ones(self.m) if hi is None else np.asarray(hi, float)
        try:
            with warnings.catch_warnings():  # the status says it; the core does not warn
                warnings.simplefilter('ignore', UserWarning)
                self.problem.solve(solver=cp.CLARABEL)
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            return NodeSolution(status=f'solver_error: {type(exc).__name__}: {exc}'[:300])
        st = self.problem.status
        if st in ('infeasible', 'infeasible_inaccurate'):
            return NodeSolution(status='infeasible')
        if st not in ('optimal', 'optimal_inaccurate') or self.problem.value is None or self.A.value is None:
            return NodeSolution(status=f'solver_error: status {st}')
        value = float(self.problem.value) * self.scale
        # An "inaccurate" optimum (Clarabel stopped at its reduced tolerances) is used, counted,
        # and its bound weakened by INACCURATE_MARGIN (relative).
        inaccurate = st == 'optimal_inaccurate'
        sol = NodeSolution(status='optimal', value=value, weights=np.array(self.A.value), inaccurate=inaccurate)
        if self.m and self.hull:
            # x enters the hull's LMIs too: the link duals alone give no Lagrangian bound.
            sol.x = np.clip(np.array(self.x.value), 0.0, 1.0)
            sol.lagrangian = -np.inf
        elif self.m:
            sol.x = np.clip(np.array(self.x.value), 0.0, 1.0)
            mu = self.link.dual_value
            sol.mu = np.maximum(np.zeros(self.m) if mu is None else np.array(mu), 0.0) * self.scale
            lam = self.budget_con.dual_value
            sol.lam = max(float(lam if lam is not None else 0.0), 0.0) * self.scale
            ci = np.array([c[0] for c in self.candidates])
            cj = np.array([c[1] for c in self.candidates])
            # mu is the dual of A_c - (1/2) x_c <= 0; rescale it to act on x directly.
            sol.lagrangian = value + float(sol.mu @ sol.weights[ci, cj])
            sol.mu = sol.mu * self.link_bound
        else:
            sol.lagrangian = value
        if inaccurate:
            margin = INACCURATE_MARGIN * max(abs(value), 1.0)
            sol.lagrangian -= margin
            sol.bound_value = value - margin
        return sol

    def child_bound(self, sol: NodeSolution, lo: np.ndarray, hi: np.ndarray) -> float:
        """Lagrangian lower bound on every *integer* point with ``lo <= x <= hi``, ``sum x <= e``.

        With the node's duals ``(mu, lam) >= 0`` fixed, weak duality gives
        ``G + min_x sum_c (lam - mu_c) x_c - lam e`` over binary ``x`` in the box with at most ``e``
        ones (``G`` as in :class:`NodeSolution`); the bound is the larger of the values with
        ``lam`` and with ``lam = 0``. For ``e = 1`` and the child "add c" it is ``G - mu_c``.
        """
        if not self.m:
            return sol.value
        if sol.mu is None:
            return -np.inf
        fixed1 = lo > 0.5
        free = (~fixed1) & (hi > 0.5)
        rest = self.budget - int(fixed1.sum())
        if rest < 0:
            return np.inf
        best = -np.inf
        for lam in {sol.lam, 0.0}:
            coef = lam - sol.mu
            val = sol.lagrangian + float(coef[fixed1].sum()) - lam * self.budget
            neg = np.sort(coef[free & (coef < 0)])[:rest]
            best = max(best, val + float(neg.sum()))
        return best


def add_one_bounds(sol: NodeSolution, lo: np.ndarray, hi: np.ndarray, budget: int) -> np.ndarray:
    """For every candidate ``c``, the Lagrangian bound of :meth:`RelaxationModel.child_bound` on the
    integer points of the box ``lo <= x <= hi`` that also have ``x_c = 1`` (``inf`` if none exist).

    Vectorised over ``c``: with ``coef = lam - mu`` the bound is
    ``G + coef_c + sum_{fixed} coef - lam e + (sum of the r most negative free coef other than c)``,
    ``r = e - |fixed| - 1``.
    """
    m = lo.shape[0]
    out = np.full(m, -np.inf)
    if sol.mu is None:
        return out
    fixed1 = lo > 0.5
    free = (~fixed1) & (hi > 0.5)
    r = budget - int(fixed1.sum()) - 1
    if r < 0:
        out[:] = np.inf
        out[fixed1] = -np.inf
        return out
    for lam in {sol.lam, 0.0}:
        coef = lam - sol.mu
        base = sol.lagrangian + float(coef[fixed1].sum()) - lam * budget
        cand_free = np.flatnonzero(free & (coef < 0))
        order = cand_free[np.argsort(coef[cand_free], kind='stable')]
        q = coef[order]
        s_r = float(q[:r].sum())
        s_r1 = float(q[:r + 1].sum())
        extra = np.full(m, s_r)
        top = order[:r]
        extra[top] = s_r1 - coef[top]
        val = base + coef + extra
        val[~free] = np.inf
        out = np.maximum(out, val)
    out[fixed1] = -np.inf  # already fixed to one: no information from this routine
    return out
