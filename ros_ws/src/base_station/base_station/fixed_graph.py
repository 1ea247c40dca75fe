"""Fixed-graph SDPs in edge-weight (Laplacian) form on clarabel's Python API, and their dual bounds.

For a fixed graph ``H`` with edges ``E_H`` every feasible ``A`` is ``A(w) = I - L(w)``,
``L(w) = sum_{e in E_H} w_e b_e b_e^T`` (``b_e = e_i - e_j``), ``w >= 0``: this is
``eqn:cons:unity sum`` and ``eqn:cons:adj off diag min/max`` with ``A`` symmetric by construction.
The other constraints become (paper labels)

* ``A in S^n_+``: ``I - L(w) >= 0``;
* ``eqn:cons:connectivity``: ``(1/n) 1 1^T + (1 - nu) I - A >= 0`` is ``L(w) >= nu`` on
  ``1^perp``, written as ``U^T L(w) U - nu U^T U >= 0`` for an ``n x (n - 1)`` basis ``U`` of
  ``1^perp`` (below);
* ``eqn:cons:adj diag``: ``1 - sum_{e at i} w_e >= eps``.

Every basis of ``1^perp`` gives an equivalent LMI, but not an equally well-conditioned one. The
incidence matrix ``D`` of a spanning tree of the current graph (:func:`spanning_tree_incidence`)
is the sparsest (``D^T b_e`` has the tree edges at ``i`` and ``j``), but ``D^T D`` is the tree's
edge Laplacian, whose condition number for a path is about ``(2 n / pi)^2``. The LMI's
multipliers along the slow (Fiedler) directions grow by that factor, and at optima where the PSD
and connectivity constraints are both active (a degraded robot pulling weight from its neighbours
thins the edges around them down to ``lambda_2 = nu``) Clarabel's factorisation can run out of
digits before its tolerance of 1e-8. The orthonormal Haar basis (:func:`haar_basis`,
``U^T U = I``) has no such factor and stays sparse (at most ``2 ceil(log2 n) - 1`` entries per
edge), but its cliques are larger and a solve slower. So a solve uses the tree basis when Clarabel
reaches its full tolerances in it, and is repeated in the Haar basis otherwise
(:data:`ATTEMPTS`). Measurements: ``docs/DECISIONS.md``.

Both LMIs stay sparse, and Clarabel's chordal decomposition splits them into small cliques: a
solve at ``n = 30`` takes a small fraction of the time of the dense ``A``-variable model through
cvxpy, with no cvxpy compilation. The problem data are assembled directly with numpy/scipy (one
column per edge).

Dual bounds
-----------
A solve also returns a *linear minorant* ``l(w) = q0 + q^T w <= f(A(w))`` valid for every ``w``
(the objective itself for RCGMC/RCAMC; ``sum_r p_r (A c)_r`` with the epigraph duals ``p`` in the
simplex for TCAMC; the tangent ``sum_{rk} 2 Tr(G_rk) - <G_rk^2, Delta_rk(w)>``,
``G_rk = Delta_rk(w*)^-1``, for TCGMC, a global under-estimator because ``Tr(Delta^-1)`` is
convex: an outer-approximation cut) and the LMI/diagonal multipliers ``Z1, Z2 >= 0``, ``y >= 0``
(projected onto their cones, so the bound is valid whatever the solver's accuracy). Weak duality
then bounds the optimum of *any* graph ``H'`` (not only ``H``)::

    f*(H') >= const + sum_{e in H'} min(0, r_e) u_e,
    r_e = q_e + M_ii + M_jj - 2 M_ij + y_i + y_j,   M = Z1 - U Z2 U^T,
    const = q0 - Tr(Z1) + nu <Z2, U^T U> - (1 - eps) 1^T y,

with ``u_e = 1/2`` the bound on any off-diagonal entry of a feasible ``A`` (:data:`LINK_BOUND`).
``r`` is computed for every pair at once, so one solve bounds every candidate graph. Because weak
duality holds for *any* minorant with the same multipliers, TCGMC's tangent may be re-taken per
candidate at a point where the new edge already carries weight
(:meth:`FixedGraphSolver.probe_bounds`, no solve needed), which rules out far more single
additions than the tangent at the current graph's optimum (``docs/DECISIONS.md``).

The connectivity multiplier is scaled per graph. Any multipliers in their cones give a bound, so
``(Z1, theta Z2, y)`` does for every ``theta`` in ``[0, 1]``: ``r_e`` grows by ``(1 - theta) c_e``,
``c_e = b_e^T U Z2 U^T b_e >= 0``, and ``const`` falls by ``(1 - theta) K``, ``K = nu <Z2, U^T U>``.
At an optimum where ``lambda_2 = nu`` binds, ``Z2`` prices the Fiedler direction, and a chord
between the two ends of that direction gets a large negative ``r_e`` (with ``u_e = 1/2``), although
a chord of weight about ``nu`` already lifts ``lambda_2`` off the bound: what relaxing the
connectivity LMI can gain is at most about ``K``, which is what ``theta = 0`` charges for it. The
bound of a graph is the largest over ``theta`` (:func:`scaled_connectivity_bound`, concave and
piecewise linear in ``theta``, evaluated at its kinks on the added edges and at 0 and 1).

Relaxations and outer approximations
------------------------------------
``solve(added, relax=S)`` is the continuous relaxation over a candidate set ``S``
(``w_c <= x_c / 2``, ``sum x <= budget``, with valid cuts); sparse while ``S`` is small. Three
families of valid inequalities tighten it without changing any integer point's value:

1. ``w_c <= x_c / 2``: any symmetric PSD doubly stochastic ``A`` has ``A_ij^2 <= A_ii A_jj`` and
   ``A_ii, A_jj <= 1 - A_ij``, so ``A_ij <= 1/2`` (:data:`LINK_BOUND`);
2. vertex cuts ``sum_{c in S at v} w_c <= budget sqrt(A_vv)`` for every robot ``v``: at most
   ``budget`` candidate edges are active and each has ``A_vc <= sqrt(A_vv A_cc) <= sqrt(A_vv)``;
3. degree cuts ``1 / A_vv <= deg_v + 1 + sum_{c in S at v} x_c``: for PSD ``A`` and the support
   ``T`` of row ``v``, ``(sum_T A_vj)^2 <= A_vv 1^T A_TT 1 <= A_vv (|T| - sum_T A_vj)`` (rows sum
   to one), i.e. ``A_vv >= 1 / (|T| + 1)``.

Without them the relaxation spreads the weight over many fractional edges (each adding PSD room,
letting ``A_vv`` fall); the cuts cap what ``budget`` real edges could carry. ``solve(...,
oa=True)`` (TCGMC) replaces the ``n alpha`` Schur-complement LMIs by tangent cuts collected with
:meth:`FixedGraphSolver.add_cut` (outer approximation: a lower bound, and for a fixed graph a
feasible ``A`` whose true objective is an upper bound), linear rows that solve about ten times
faster than the LMIs.

TCGMC's exact graphs
--------------------
The Schur-complement SDP of a fixed graph has ``n alpha`` LMIs of size 8 and ``10 n alpha``
auxiliary variables; its optimum is found instead by Newton's method in the edge weights
(:meth:`FixedGraphSolver._solve_newton`): each step is a QP over the exact constraints (two PSD
cones, as small as a linear variant's solve), and the dual bound of that QP's multipliers with the
tangent at the new iterate certifies it. A graph is exact once the certificate is within
``newton_gap`` of the objective (``lower`` keeps the certificate); the Schur-complement SDP stays
as the fallback.

Numerical failures
------------------
:meth:`FixedGraphSolver.solve` retries a solve that ends with a numerical status (not a time limit)
in the Haar basis and with the other settings of :data:`ATTEMPTS`, then, for an exact graph,
through the solver's ``fallback`` model (the search gives it the dense cvxpy model of
:class:`~base_station.dense_model.DenseGraphModel`, another formulation of the same SDP). A solve that
fails every try still has multipliers: projected onto their cones they give the dual bound above,
as valid as those of a converged solve (only less tight), so the branch and bound bounds the graph
with them, and it branches on a relaxation that failed instead of dropping its node.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Callable, Optional

import clarabel
import numpy as np
import scipy.sparse as sp

from mtt_msgs_py.types import STATE_DIM

from .clarabel_settings import solver_settings, with_overrides
from .graphs import check_adjacency, edges, metropolis_hastings
from .objectives import check_problem, clean_weights, covariance_scores, information_scores, objective_value

SQRT2 = float(np.sqrt(2.0))
#: Upper bound on any off-diagonal entry of a feasible ``A`` (valid inequality 1 of the module docstring).
LINK_BOUND = 0.5
#: TCGMC exact solves: Newton (SQP) iterations before the Schur-complement SDP is solved instead.
NEWTON_ITERATIONS = 12
#: TCGMC Newton solves: relative gap between the objective and its dual certificate at which the
#: solve counts as exact (half of the search's default ``rel_gap``; ``lower`` keeps the certificate).
NEWTON_GAP = 5e-8
#: Clarabel settings of the Newton steps' QPs (tighter than the defaults, whose 1e-8 leaves the
#: certificate at about that gap); a step that ends short of them is solved again at the defaults.
NEWTON_SETTINGS = {'tol_gap_abs': 1e-10, 'tol_gap_rel': 1e-10, 'tol_feas': 1e-10}
#: TCGMC Newton solves: relative gap of the last certificate below which steps are no longer damped.
NEWTON_DAMPING = 1e-3
#: Relative safety margin on bounds from solves Clarabel ends at its reduced tolerances.
INACCURATE_MARGIN = 1e-5
#: The attempts of a solve, in order, as (basis of the connectivity LMI, Clarabel settings): the
#: spanning tree's incidence (the sparsest, accepted only at Clarabel's full tolerances), then the
#: orthonormal Haar basis (reduced tolerances accepted, with INACCURATE_MARGIN on the bound), with
#: equilibration off (another scaling of the data) and without chordal decomposition (dense cones,
#: another KKT system). A time limit or a solve that needs no retry ends the ladder.
ATTEMPTS = (('tree', {}), ('haar', {}), ('haar', {'equilibrate_enable': False}),
            ('haar', {'chordal_decomposition_enable': False}))


def scaled_connectivity_bound(const: np.ndarray, K: float, red: np.ndarray, conn: np.ndarray,
                              kinks: int) -> np.ndarray:
    """Dual bounds ``max_theta const - (1 - theta) K + LINK_BOUND sum_e min(0, red_e + (1 - theta) conn_e)``.

    The Lagrangian bound of the module docstring with the connectivity multiplier scaled by
    ``theta`` in ``[0, 1]`` (any ``theta`` gives a valid bound); the maximum is taken over
    ``theta = 0, 1`` and the kinks ``1 + red_e / conn_e`` of the last ``kinks`` columns (the added
    edges, whose reduced costs are the negative ones).

    Parameters
    ----------
    const : ndarray (S,)
        ``const`` of each graph's bound at ``theta = 1``.
    K : float
        ``nu <Z2, U^T U>`` (objective units).
    red, conn : ndarray (S, E)
        Reduced costs ``r_e`` at ``theta = 1`` and connectivity parts ``c_e >= 0`` of every edge of
        each graph (the current graph's and the added ones).
    kinks : int
        How many trailing columns give candidate ``theta`` values.
    """
    S = red.shape[0]
    th = [np.zeros((S, 1)), np.ones((S, 1))]
    if kinks:
        r, c = red[:, -kinks:], conn[:, -kinks:]
        with np.errstate(divide='ignore', invalid='ignore'):
            th.append(np.clip(np.where(c > 0, 1.0 + r / c, 1.0), 0.0, 1.0))
    s = 1.0 - np.concatenate(th, axis=1)  # (S, T): 1 - theta
    terms = np.minimum(red[:, None, :] + s[:, :, None] * conn[:, None, :], 0.0).sum(axis=-1)
    return (np.asarray(const, float).reshape(-1, 1) - s * K + LINK_BOUND * terms).max(axis=1)


@functools.lru_cache(maxsize=16)
def svec_index(d: int) -> np.ndarray:
    """``(d, d)`` map from an entry to its position in Clarabel's svec (upper triangle, by column).

    Cached: callers must not modify the returned array.
    """
    idx = np.zeros((d, d), dtype=np.int64)
    pos = 0
    for j in range(d):
        for i in range(j + 1):
            idx[i, j] = idx[j, i] = pos
            pos += 1
    return idx


def smat(z: np.ndarray, d: int) -> np.ndarray:
    """Inverse of svec (off-diagonal entries carry a factor sqrt(2) in svec)."""
    idx = svec_index(d)
    M = np.asarray(z, float)[idx]
    off = ~np.eye(d, dtype=bool)
    M[off] /= SQRT2
    return M


def psd_project(M: np.ndarray) -> np.ndarray:
    """Nearest PSD matrix (clip negative eigenvalues) of the symmetric part of ``M``."""
    vals, vecs = np.linalg.eigh(0.5 * (M + M.T))
    return (vecs * np.maximum(vals, 0.0)) @ vecs.T


def _search(adjacency: np.ndarray, depth_first: bool) -> list:
    """``(robot, parent)`` in visiting order from robot 0 (parent -1 for it), neighbours in
    increasing index: breadth-first or depth-first.

    Raises
    ------
    ValueError
        If the graph is not connected.
    """
    adj = check_adjacency(adjacency)
    n = adj.shape[0]
    seen = np.zeros(n, bool)
    visits: list = []
    frontier = [(0, -1)]
    while frontier:
        u, parent = frontier.pop() if depth_first else frontier.pop(0)
        if seen[u]:
            continue
        seen[u] = True
        visits.append((u, parent))
        nxt = np.flatnonzero(adj[u] & ~seen)
        frontier.extend((int(v), u) for v in (nxt[::-1] if depth_first else nxt))
    if len(visits) != n:
        raise ValueError('adjacency: current graph is not connected')
    return visits


def spanning_tree_incidence(adjacency: np.ndarray) -> np.ndarray:
    """``n x (n - 1)`` incidence matrix ``D`` of a BFS spanning tree from robot 0 (columns
    ``e_parent - e_child``, in visiting order); ValueError if the graph is not connected."""
    visits = _search(adjacency, depth_first=False)[1:]
    D = np.zeros((len(visits) + 1, len(visits)))
    for col, (v, parent) in enumerate(visits):
        D[parent, col], D[v, col] = 1.0, -1.0
    return D


def dfs_order(adjacency: np.ndarray) -> np.ndarray:
    """Depth-first preorder of the graph from robot 0 (neighbours in increasing index); ValueError
    if the graph is not connected."""
    return np.array([u for u, _ in _search(adjacency, depth_first=True)], np.int64)


def haar_basis(adjacency: np.ndarray) -> np.ndarray:
    r"""``n x (n - 1)`` orthonormal basis ``U`` of ``1^perp`` (``U^T U = I``, ``U^T 1 = 0``), sparse along the graph.

    The robots in :func:`dfs_order` are halved recursively (a block ``B`` into its first
    ``floor(|B| / 2)`` robots ``L`` and the rest ``R``); each split gives the Haar vector

    .. math:: h_B = (1_L / |L| - 1_R / |R|) / \sqrt{1 / |L| + 1 / |R|}.

    Vectors of disjoint blocks have disjoint supports and a block's vector is constant on each
    child block, whose own vectors sum to zero: the ``n - 1`` vectors are orthonormal. For an edge
    ``(i, j)``, ``U^T b_e`` is nonzero only on the splits that separate ``i`` from ``j`` or contain one
    of them alone, the two chains of blocks from ``i`` and ``j`` up to the smallest block holding both
    (at most ``2 ceil(log2 n) - 1`` entries), so ``U^T L(w) U`` stays sparse for graphs whose edges join
    robots close in the order (a path and a few chords).

    Raises
    ------
    ValueError
        If the graph is not connected.
    """
    order = dfs_order(adjacency)
    n = order.size
    U = np.zeros((n, max(n - 1, 0)))
    blocks, col = [order], 0
    while blocks:
        B = blocks.pop()
        if B.size < 2:
            continue
        L, R = B[:B.size // 2], B[B.size // 2:]
        norm = np.sqrt(1.0 / L.size + 1.0 / R.size)
        U[L, col] = 1.0 / L.size / norm
        U[R, col] = -1.0 / R.size / norm
        col += 1
        blocks += [L, R]
    return U


class _Builder:
    """Accumulates cone blocks of ``A x + s = b`` (COO triplets, rows offset per block)."""

    def __init__(self) -> None:
        self.r, self.c, self.v, self.b, self.cones = [], [], [], [], []
        self.rows = 0

    def add(self, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray, cone) -> None:
        self.r.append(np.asarray(rows, np.int64) + self.rows)
        self.c.append(np.asarray(cols, np.int64))
        self.v.append(np.asarray(vals, float))
        self.b.append(np.asarray(b, float))
        self.cones.append(cone)
        self.rows += len(b)

    def matrix(self, nvar: int) -> tuple:
        A = sp.csc_matrix((np.concatenate(self.v), (np.concatenate(self.r), np.concatenate(self.c))),
                          shape=(self.rows, nvar))
        A.sum_duplicates()
        A.eliminate_zeros()
        return A, np.concatenate(self.b)


@dataclass
class GraphSolution:
    """One fixed-graph solve.

    ``value`` is the optimum of the graph ``edges`` (scaled back; for a relaxation its bound; for an
    outer approximation the true objective of ``weights``), ``lower`` a lower bound on it,
    ``weights`` the raw ``A`` (n, n); ``const``, ``base_penalty`` and ``red`` (n, n, reduced cost per
    pair) define the dual bound of every graph, ``mult`` (TCGMC) the multipliers' part for
    :meth:`FixedGraphSolver.probe_bounds` (module docstring), all in objective units except
    ``mult`` (solver units). ``x`` are a relaxation's relaxed additions (in the order of ``relax``).
    """

    status: str
    edges: tuple = ()
    value: float = np.inf
    weights: Optional[np.ndarray] = None
    const: float = -np.inf
    red: Optional[np.ndarray] = None
    inaccurate: bool = False
    solve_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == 'optimal'

    def bound(self, pairs: np.ndarray) -> np.ndarray:
        """Dual lower bound for the graphs ``current + pairs[s]``, ``pairs`` (S, k, 2) of node indices.

        The current graph's own edges contribute through :attr:`base_penalty`; see the module docstring.
        """
        if self.red is None:
            return np.full(pairs.shape[0], -np.inf)
        if self.conn is None:
            r = np.minimum(self.red[pairs[..., 0], pairs[..., 1]], 0.0) * LINK_BOUND
            return self.const + self.base_penalty + r.sum(axis=-1)
        K, conn, be = self.conn
        S, k = pairs.shape[0], pairs.shape[1] if pairs.ndim == 3 else 0
        red = np.concatenate([np.broadcast_to(self.red[be[:, 0], be[:, 1]], (S, be.shape[0])),
                              self.red[pairs[..., 0], pairs[..., 1]].reshape(S, k)], axis=1)
        cn = np.concatenate([np.broadcast_to(conn[be[:, 0], be[:, 1]], (S, be.shape[0])),
                             conn[pairs[..., 0], pairs[..., 1]].reshape(S, k)], axis=1)
        return scaled_connectivity_bound(np.full(S, self.const), K, red, cn, red.shape[1] - be.shape[0])

    base_penalty: float = 0.0
    #: ``(K, c, base edges)`` of :func:`scaled_connectivity_bound` (objective units), or None.
    conn: Optional[tuple] = None
    x: Optional[np.ndarray] = None
    relax: tuple = ()
    lower: float = -np.inf
    exact: bool = False
    mult: Optional[tuple] = None
    attempts: int = 1
    #: TCGMC: the Newton steps of an exact solve (0: none, the Schur-complement SDP's solve).
    newton_steps: int = 0


class FixedGraphSolver:
    """Fixed-graph SDP of one variant for one instance, assembled per graph for Clarabel.

    Parameters
    ----------
    variant : str
        One of :data:`base_station.objectives.VARIANTS`.
    covs : ndarray, shape (n, alpha, 4, 4)
        T-GC covariances, ``alpha >= 1``.
    adjacency : ndarray of bool (n, n)
        Current graph (connected); it gives the bases of the connectivity LMI
        (:func:`spanning_tree_incidence`, :func:`haar_basis`) and its edges are in every graph.
    degraded : int
        ``iota`` (robot-centric variants).
    nu, eps_diag : float
        Connectivity margin and diagonal lower bound.
    newton_gap : float
        TCGMC: relative certificate gap at which a Newton solve counts as exact (:meth:`_solve_newton`);
        0 solves every exact graph by the Schur-complement SDP.
    fallback : callable, optional
        The last rung of :meth:`solve`'s retries for an exact graph: ``fallback(variant, covs,
        degraded, nu, eps_diag)`` builds a model (once, at the first solve that needs it) whose
        ``solve(pi, time_limit_s=...)`` returns ``(status, value, A)`` for the graph ``pi``, as
        :class:`~base_station.dense_model.DenseGraphModel` does. None: no such rung.
    """

    def __init__(self, variant: str, covs: np.ndarray, adjacency: np.ndarray, degraded: int, nu: float,
                 eps_diag: float, newton_gap: float = NEWTON_GAP, fallback: Optional[Callable] = None) -> None:
        adj = check_problem(variant, covs, adjacency, degraded)
        n = adj.shape[0]
        self.variant, self.n, self.alpha, self.degraded = variant, n, covs.shape[1], int(degraded)
        self.nu, self.eps = float(nu), float(eps_diag)
        self.newton_gap = float(newton_gap)
        self.covs = covs
        self.adjacency = adj
        self.base_edges = edges(adj)
        # per basis of 1^perp: U, U^T U, and the edges' svec columns (cached per pair)
        self.bases = {name: (U, U.T @ U, {}) for name, U in (('tree', spanning_tree_incidence(adj)),
                                                             ('haar', haar_basis(adj)))}
        self.fallback = fallback
        self._fallback_model = None  # built at the first solve that needs it
        self.idx1 = svec_index(n)
        self.idx2 = svec_index(n - 1)
        self.n1, self.n2 = n * (n + 1) // 2, (n - 1) * n // 2
        if variant == 'tcgmc':
            info = np.linalg.inv(covs)
            self.scale = float(np.trace(covs, axis1=-2, axis2=-1).max()) / STATE_DIM
            self.info = info * self.scale  # (n, alpha, 4, 4), unit-sized
            self.coef = None
        else:
            coef = -information_scores(covs) if variant == 'rcgmc' else covariance_scores(covs)
            self.scale = float(np.abs(coef).max())
            self.coef = coef / self.scale
            self.info = None
        self.settings = solver_settings()
        self.cut_c0: list = []
        self.cut_T: list = []

    def add_cut(self, weights: np.ndarray) -> int:
        """TCGMC: store the tangent of ``Tr(Delta_rk^-1)`` at ``A = weights`` for every block (valid for any graph).

        ``Tr(D^-1) >= 2 Tr(G) - <G^2, D>`` for all ``D > 0`` with ``G = D*^-1`` (convexity; equality at
        ``D*``); stored as ``c0_rk = 2 Tr(G_rk) - <H_rk, Q_rk>`` and ``T_rk[j] = <H_rk, Q_jk>``,
        ``H = G^2``, in the solver's scaled units.
        """
        if self.variant != 'tcgmc':
            return -1
        Delta = np.einsum('ij,jkab->ikab', np.asarray(weights, float), self.info)
        G = np.linalg.inv(Delta)
        H = G @ G
        T = np.einsum('rkab,jkab->rkj', H, self.info)
        own = T[np.arange(self.n), :, np.arange(self.n)]  # (n, alpha): <H_rk, Q_rk>
        self.cut_c0.append(2 * np.trace(G, axis1=-2, axis2=-1) - own)
        self.cut_T.append(T)
        return len(self.cut_c0) - 1

    # -- assembly -------------------------------------------------------------------------------
    def _edge_columns(self, e: tuple, basis: str) -> tuple:
        """svec rows and values of edge ``e`` in ``I - L(w)`` and in ``U^T L(w) U`` (cached per pair)."""
        U, _, cache = self.bases[basis]
        hit = cache.get(e)
        if hit is not None:
            return hit
        i, j = e
        idx1, idx2 = self.idx1, self.idx2
        # s1 = svec(I) - sum_e w_e svec(b_e b_e^T): the column of w_e is +svec(b_e b_e^T)
        c1 = (np.array([idx1[i, i], idx1[j, j], idx1[i, j]], np.int64), np.array([1.0, 1.0, -SQRT2]))
        # s2 = svec(U^T L U) - nu svec(U^T U): the column of w_e is -svec(c_e c_e^T), c_e = U^T b_e
        ce = U[i] - U[j]
        nz = np.flatnonzero(np.abs(ce) > 1e-14)
        a, b = np.meshgrid(nz, nz, indexing='ij')
        keep = a <= b
        ak, bk = a[keep], b[keep]
        c2 = (idx2[ak, bk], -np.where(ak == bk, 1.0, SQRT2) * ce[ak] * ce[bk])
        cache[e] = (c1, c2)
        return c1, c2

    def _lmi_columns(self, E: list, basis: str) -> tuple:
        """COO triplets of the ``I - L(w)`` and ``U^T L(w) U`` svec blocks for the edge columns ``E``."""
        cols = [self._edge_columns(e, basis) for e in E]
        r1 = np.concatenate([c[0][0] for c in cols])
        v1 = np.concatenate([c[0][1] for c in cols])
        k1 = np.repeat(np.arange(len(E)), [c[0][0].size for c in cols])
        r2 = np.concatenate([c[1][0] for c in cols])
        v2 = np.concatenate([c[1][1] for c in cols])
        k2 = np.repeat(np.arange(len(E)), [c[1][0].size for c in cols])
        return (r1, k1, v1), (r2, k2, v2)

    def _svec(self, M: np.ndarray, idx: np.ndarray) -> np.ndarray:
        d = M.shape[0]
        iu, ju = np.triu_indices(d)
        out = np.zeros(d * (d + 1) // 2)
        out[idx[iu, ju]] = np.where(iu == ju, 1.0, SQRT2) * M[iu, ju]
        return out

    def solve(self, added: tuple = (), relax: tuple = (), budget: int = 1,
              time_limit_s: Optional[float] = None, oa: bool = False,
              cut_ids: Optional[list] = None, start: Optional[np.ndarray] = None,
              prune_above: Optional[float] = None) -> GraphSolution:
        """Solve the graph "current + ``added``", or its relaxation over the candidate pairs ``relax``.

        With ``relax`` empty this is the exact fixed-graph SDP and the solution carries the dual
        bound data. Otherwise the pairs in ``relax`` get weights ``w_c <= x_c / 2``,
        ``0 <= x_c <= 1``, ``sum x <= budget`` (the continuous relaxation of "at most ``budget``
        of them") with the valid vertex and degree cuts of the module docstring,
        and ``value`` lower-bounds every graph "current + added + at most ``budget`` of ``relax``".

        ``oa`` (TCGMC): replace the ``n alpha`` Schur-complement LMIs by the outer approximation
        ``theta_rk >= 2 Tr(G) - <G^2, Delta_rk(w)>`` over the tangents collected by :meth:`add_cut`
        (linear rows; as cheap as the linear variants), or those of ``cut_ids``. Then ``lower`` is a bound on the graph (or
        node) and, for a fixed graph, ``value`` is the true objective of the feasible ``weights``.

        The tries follow :data:`ATTEMPTS`: the connectivity LMI in the spanning tree's basis first;
        a solve that ends short of Clarabel's full tolerances or with a numerical status (not a time
        limit) is repeated in the orthonormal Haar basis and with other settings, then, for an exact
        graph, through the ``fallback`` model if the solver has one (another formulation of the
        same SDP); ``attempts`` counts the solves. If every try fails, the solution keeps the
        first failure's status and, for an exact graph, ``lower`` and
        ``const``/``red`` from the best failed iterate's multipliers (valid by weak duality whatever
        the iterate, see the module docstring): the caller can still bound the graph and branch.

        An exact TCGMC graph is first solved by Newton's method (:meth:`_solve_newton`, from the
        weights ``start`` if given, stopping early once its certificate reaches ``prune_above``),
        and by the ladder above only if that does not certify it.
        """
        t0 = time.perf_counter()
        deadline = None if time_limit_s is None else t0 + float(time_limit_s)
        exact = not relax and not oa
        if exact and self.variant == 'tcgmc' and self.newton_gap > 0:
            sol = self._solve_newton(added, start, deadline, prune_above)
            if sol is not None:
                sol.solve_s = time.perf_counter() - t0
                return sol
        failed: list = []
        inexact = None  # the tree basis' solve at reduced tolerances, kept if every retry fails
        sol = None
        runs = 0
        for basis, overrides in ATTEMPTS:
            left = None if deadline is None else deadline - time.perf_counter()
            if runs and left is not None and left <= 0:
                break
            sol = self._solve_clarabel(added, relax, budget, left, oa, cut_ids, overrides, basis)
            runs += 1
            # an outer-approximation solve needs only its bound (with INACCURATE_MARGIN) and a
            # feasible point, whose objective is evaluated exactly: reduced tolerances do
            if sol.ok and sol.inaccurate and basis == 'tree' and not oa:
                inexact = sol
                continue
            # a retry that calls a graph infeasible after a numerical failure is not believed
            if sol.ok or 'MaxTime' in sol.status or (sol.status == 'infeasible' and runs == 1):
                break
            failed.append(sol)
        if (not sol.ok and inexact is None and failed and 'MaxTime' not in sol.status and exact
                and self.fallback is not None):
            left = None if deadline is None else deadline - time.perf_counter()
            if left is None or left > 0:
                last = self._solve_fallback(added, left)
                runs += 1
                if last.ok:
                    sol = last
                else:
                    failed.append(last)
        if not sol.ok and inexact is not None:
            sol = inexact
        elif not sol.ok and failed:
            # every try failed: keep the first status (or the time limit) and the best valid bound
            best = max(failed, key=lambda f: f.lower)
            best.status = sol.status if 'MaxTime' in sol.status else failed[0].status
            sol = best
        sol.attempts = runs
        sol.solve_s = time.perf_counter() - t0
        return sol

    def _solve_fallback(self, added: tuple, time_limit_s: Optional[float]) -> GraphSolution:
        """The exact graph "current + ``added``" through the ``fallback`` model.

        The last rung of :meth:`solve`, reached only after every Clarabel try failed; a model that
        cannot be built (the dense model without cvxpy installed) fails too (status ``'fallback
        unavailable: ...'``), and the solve keeps its bound.
        """
        key = tuple(added)
        if self._fallback_model is None:
            try:
                self._fallback_model = self.fallback(self.variant, self.covs, self.degraded, self.nu, self.eps)
            except ImportError as exc:
                return GraphSolution(f'fallback unavailable: {exc}'[:300], key)
        pi = self.adjacency.copy()
        for i, j in added:
            pi[i, j] = pi[j, i] = True
        status, value, A = self._fallback_model.solve(pi, time_limit_s=time_limit_s)
        if status != 'optimal':
            return GraphSolution(f'fallback {status}'[:300], key)
        W = 0.5 * (A + A.T)
        value_w = objective_value(self.variant, clean_weights(W, pi), self.covs, self.degraded)
        sol = GraphSolution('optimal', key, value_w, W, lower=min(value, value_w))
        sol.exact = True
        return sol

    def _solve_newton(self, added: tuple, start: Optional[np.ndarray], deadline: Optional[float],
                      prune_above: Optional[float] = None):
        """TCGMC on the graph "current + ``added``" by Newton's method (sequential quadratic programming).

        Each step minimises the second-order expansion of ``f(w) = (1 / (n alpha)) sum_rk
        Tr(Delta_rk(w)^-1)`` (``eqn: team GM MISDP obj``) at the iterate over the exact feasible set
        (the constraints of the module docstring, linear and LMI): a QP with the PSD cones, as small
        as the linear variants' solves, instead of the ``n alpha`` Schur-complement LMIs. A step that
        does not decrease ``f`` is halved (the iterates are feasible, so is every point between).
        The certificate is the dual bound of the step's multipliers with the tangent at the new
        iterate (module docstring, valid whatever their accuracy); the solve is accepted once
        ``value - lower <= newton_gap |value|``, with ``lower`` that bound, or as soon as ``lower >=
        prune_above`` (the graph cannot beat the caller's incumbent; ``value`` is then only the
        objective of a feasible point). Returns None when neither happens within NEWTON_ITERATIONS
        steps, on any solver failure or at the deadline.
        """
        fixed = list(self.base_edges) + [tuple(int(v) for v in p) for p in added]
        ei = np.array([e[0] for e in fixed], np.int64)
        ej = np.array([e[1] for e in fixed], np.int64)
        own = np.array(tuple(added), np.int64).reshape(1, -1, 2)
        if start is None:
            # the lazy Metropolis-Hastings weights (I + A_MH) / 2: PSD, an interior point
            adj = self.adjacency.copy()
            adj[ei, ej] = adj[ej, ei] = True
            start = 0.5 * metropolis_hastings(adj)
        w, feasible = np.maximum(np.asarray(start, float)[ei, ej], 0.0), start is not None
        f, g, H = self._tcgmc_derivatives(ei, ej, w)
        gap = np.inf
        for it in range(NEWTON_ITERATIONS):
            left = None if deadline is None else deadline - time.perf_counter()
            if left is not None and left <= 0:
                return None
            for settings in (NEWTON_SETTINGS, {}):
                sol = self._solve_clarabel(added, (), 1, left, False, None, settings, 'tree', quad=(H, g - H @ w))
                if not sol.ok or not sol.inaccurate:
                    break
            if not sol.ok or sol.inaccurate:
                return None
            wn = np.maximum(sol.weights[ei, ej], 0.0)
            fn, gn, Hn = self._tcgmc_derivatives(ei, ej, wn)
            t = 1.0
            # damped only far from the optimum: near it, f at two feasible-to-1e-8 iterates differs
            # by rounding that a descent test would take for an increase
            while feasible and gap > NEWTON_DAMPING and fn > f and t > 1e-3:
                t *= 0.5
                fn, gn, Hn = self._tcgmc_derivatives(ei, ej, w + t * (wn - w))
            w, f, g, H, feasible = w + t * (wn - w), fn, gn, Hn, True
            if t < 1.0:
                continue  # a damped step: the multipliers are those of the full one, no certificate
            sol.lower = float(sol.bound(own)[0])
            sol.newton_steps = it + 1
            gap = (sol.value - sol.lower) / max(abs(sol.value), 1e-12)
            if gap <= self.newton_gap or (prune_above is not None and sol.lower >= prune_above):
                return sol
        return None

    def _tcgmc_derivatives(self, ei: np.ndarray, ej: np.ndarray, w: np.ndarray) -> tuple:
        """TCGMC's ``f(w)`` in solver units, its gradient and Hessian in the edge weights ``w`` of the
        edges ``(ei, ej)``: with ``D_re = Q_o - Q_r`` for an edge ``e = (r, o)`` at ``r``,
        ``df/dw_e = -(1 / (n alpha)) sum_{r in e, k} <G_rk^2, D_rek>`` and
        ``d2f/dw_e dw_f = (2 / (n alpha)) sum_{r in e and f, k} Tr(G D_re G D_rf G)``, ``G = Delta_rk^-1``."""
        n, na, Q = self.n, self.n * self.alpha, self.info
        W = np.zeros((n, n))
        W[ei, ej] = w
        W[ej, ei] = w
        np.fill_diagonal(W, 1.0 - W.sum(axis=1))
        G = np.linalg.inv(np.einsum('ij,jkab->ikab', W, Q))
        G2 = G @ G
        g = np.zeros(w.size)
        H = np.zeros((w.size, w.size))
        for r in range(n):
            inc = np.flatnonzero((ei == r) | (ej == r))
            if inc.size == 0:
                continue
            D = Q[np.where(ei[inc] == r, ej[inc], ei[inc])] - Q[r][None]  # (deg, alpha, 4, 4)
            g[inc] -= np.einsum('kab,ekba->e', G2[r], D) / na
            M = G[r][None] @ D  # G D
            H[np.ix_(inc, inc)] += 2 * np.einsum('ekab,fkbc,kca->ef', M, M, G[r]) / na
        return float(np.trace(G, axis1=-2, axis2=-1).sum() / na), g, 0.5 * (H + H.T)

    def _solve_clarabel(self, added: tuple, relax: tuple, budget: int, time_limit_s: Optional[float], oa: bool,
                        cut_ids: Optional[list], overrides: dict, basis: str,
                        quad: Optional[tuple] = None) -> GraphSolution:
        """One Clarabel solve of :meth:`solve`'s problem, the connectivity LMI in ``basis`` ('tree' or
        'haar', see :data:`ATTEMPTS`), with the settings ``overrides`` applied. With ``quad = (H, c)``
        (TCGMC, an exact graph) the objective is ``w^T H w / 2 + c^T w`` in the edge weights instead
        (a step of :meth:`_solve_newton`); ``value`` is still TCGMC's objective at the solution."""
        t0 = time.perf_counter()
        n = self.n
        fixed = list(self.base_edges) + [tuple(int(v) for v in p) for p in added]
        S = [tuple(int(v) for v in p) for p in relax]
        E = fixed + S
        k, kf, m = len(E), len(fixed), len(S)
        ei = np.array([e[0] for e in E], np.int64)
        ej = np.array([e[1] for e in E], np.int64)
        var = self.variant
        nx = m
        ns = 1 if var == 'tcamc' else 0
        oa = bool(oa) and var == 'tcgmc' and bool(self.cut_c0)
        nY = (n * self.alpha if oa else 10 * n * self.alpha) if var == 'tcgmc' and quad is None else 0
        nvar = k + nx + ns + nY
        xoff, soff, yoff = k, k + nx, k + nx + ns
        bld = _Builder()
        # w >= 0, eqn:cons:adj diag 1 - eps - sum_{e at i} w_e >= 0, and the relaxation's linear rows
        r = [np.arange(k), k + ei, k + ej]
        c = [np.arange(k), np.arange(k), np.arange(k)]
        v = [np.full(k, -1.0), np.ones(k), np.ones(k)]
        b = [np.zeros(k), np.full(n, 1.0 - self.eps)]
        row = k + n
        if m:
            sx = np.arange(m)
            # x_c <= 1; LINK_BOUND x_c - w_c >= 0; sum x <= budget
            r += [row + sx, row + m + sx, row + m + sx, np.full(m, row + 2 * m)]
            c += [xoff + sx, xoff + sx, kf + sx, xoff + sx]
            v += [np.ones(m), np.full(m, -LINK_BOUND), np.ones(m), np.ones(m)]
            b += [np.ones(m), np.zeros(m), [float(budget)]]
            row += 2 * m + 1
        epi_row = row
        if var == 'tcamc':
            cc = self.coef
            # (A c)_r - s <= 0: slack = s - c_r - sum_{e at r} w_e (c_other - c_r)
            r += [row + np.arange(n), row + ei, row + ej]
            c += [np.full(n, soff), np.arange(k), np.arange(k)]
            v += [np.full(n, -1.0), cc[ej] - cc[ei], cc[ei] - cc[ej]]
            b += [-cc]
            row += n
        bld.add(np.concatenate(r), np.concatenate(c), np.concatenate(v), np.concatenate(b),
                clarabel.NonnegativeConeT(row))
        psd_row = bld.rows
        (r1, c1, v1), (r2, c2, v2) = self._lmi_columns(E, basis)
        # A in S^n_+ : I - L(w) >= 0
        bld.add(r1, c1, v1, self._svec(np.eye(n), self.idx1), clarabel.PSDTriangleConeT(n))
        # eqn:cons:connectivity: U^T L(w) U - nu U^T U >= 0
        bld.add(r2, c2, v2, -self.nu * self._svec(self.bases[basis][1], self.idx2), clarabel.PSDTriangleConeT(n - 1))
        if oa:
            # Tangent cuts, one row per (cut, robot, T-GC): theta_rk - c0 + sum_{e=(r,o)} w_e (T_o - T_r) >= 0
            ids = range(len(self.cut_c0)) if cut_ids is None else sorted(set(cut_ids))
            C0 = np.stack([self.cut_c0[t] for t in ids])  # (t, n, alpha)
            TT = np.stack([self.cut_T[t] for t in ids])  # (t, n, alpha, n)
            nt, na = C0.shape[0], n * self.alpha
            blk = np.arange(na)
            rr, cc, vv = [], [], []
            for t in range(nt):
                base_row = t * na
                rr.append(base_row + blk)
                cc.append(yoff + blk)
                vv.append(-np.ones(na))
                for kk in range(self.alpha):
                    # edge e = (i, j): row (i, k) gets T[i, k, j] - T[i, k, i]; row (j, k) T[j, k, i] - T[j, k, j]
                    rr += [base_row + ei * self.alpha + kk, base_row + ej * self.alpha + kk]
                    cc += [np.arange(k), np.arange(k)]
                    vv += [-(TT[t, ei, kk, ej] - TT[t, ei, kk, ei]), -(TT[t, ej, kk, ei] - TT[t, ej, kk, ej])]
            bld.add(np.concatenate(rr), np.concatenate(cc), np.concatenate(vv), -C0.reshape(-1),
                    clarabel.NonnegativeConeT(nt * na))
        if m:
            self._add_cuts(bld, E, ei, ej, S, kf, xoff, budget)
        q = np.zeros(nvar)
        q0 = 0.0
        if var in ('rcgmc', 'rcamc'):
            cc, i = self.coef, self.degraded
            # A_i. c = c_i + sum_{e = (i, j)} w_e (c_j - c_i)
            q0 = float(cc[i])
            q[:k] = np.where(ei == i, cc[ej] - cc[i], 0.0) + np.where(ej == i, cc[ei] - cc[i], 0.0)
        elif var == 'tcamc_paper':
            q0 = float(self.coef.sum() / n)  # the columns of A sum to one: a constant
        elif var == 'tcamc':
            q[soff] = 1.0
        elif quad is not None:
            q[:k] = quad[1]
        else:
            q[yoff:] = 1.0 / (n * self.alpha) if oa else self._add_tcgmc(bld, ei, ej, yoff)
        Amat, bvec = bld.matrix(nvar)
        settings = self.settings
        if overrides:
            settings = with_overrides(self.settings, overrides)
        settings.time_limit = float('inf') if time_limit_s is None else max(float(time_limit_s), 1e-3)
        key = tuple(added)
        try:
            P = sp.csc_matrix((nvar, nvar)) if quad is None else sp.csc_matrix(np.triu(quad[0]))
            solver = clarabel.DefaultSolver(P, q, Amat, bvec, bld.cones, settings)
            res = solver.solve()
        except BaseException as exc:  # clarabel raises PanicException (a BaseException) on bad data
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            return GraphSolution(f'solver_error: {type(exc).__name__}: {exc}'[:300], key,
                                 solve_s=time.perf_counter() - t0)
        st = str(res.status)
        if 'Infeasible' in st and 'Dual' not in st:
            return GraphSolution('infeasible', key, solve_s=time.perf_counter() - t0)
        x = np.array(res.x)
        w = x[:k]
        W = np.zeros((n, n))
        W[ei, ej] = w
        W[ej, ei] = w
        np.fill_diagonal(W, 1.0 - W.sum(axis=1))
        if st not in ('Solved', 'AlmostSolved'):
            sol = GraphSolution(f'solver_error: status {st}', key, solve_s=time.perf_counter() - t0)
            z = np.array(res.z)
            if not m and not oa and x.size == nvar and np.all(np.isfinite(x)) and np.all(np.isfinite(z)):
                self._failed_bound(sol, W, z, k, psd_row, epi_row, ei, ej, basis)
            return sol
        inaccurate = st == 'AlmostSolved'
        lower = (min(float(res.obj_val), float(res.obj_val_dual)) + q0) * self.scale
        if inaccurate:
            lower -= INACCURATE_MARGIN * max(abs(lower), 1.0)
        if m:
            # A bound: the smaller of the primal and dual objectives, less a margin if inaccurate.
            sol = GraphSolution('optimal', key, lower, W, inaccurate=inaccurate, lower=lower)
            sol.x = np.clip(x[xoff:xoff + m], 0.0, 1.0)
            sol.relax = tuple(S)
        else:
            if var == 'tcgmc':
                value = self._tcgmc_value(W)
            elif var == 'tcamc':
                value = float((W @ self.coef).max())
            else:
                value = float(q[:k] @ w) + q0
            sol = GraphSolution('optimal', key, value * self.scale, W, inaccurate=inaccurate,
                                lower=lower if oa else value * self.scale)
            sol.exact = not oa
            z = np.array(res.z)
            self._dual_bound(sol, W, z, k, psd_row, epi_row, ei, ej, basis)
        sol.solve_s = time.perf_counter() - t0
        return sol

    def _add_cuts(self, bld: '_Builder', E: list, ei: np.ndarray, ej: np.ndarray, S: list, kf: int, xoff: int,
                  budget: int) -> None:
        """Vertex cuts ``sum_{c in S at v} w_c <= budget sqrt(A_vv)`` and degree cuts
        ``1 / A_vv <= deg_v + 1 + sum_{c in S at v} x_c`` (the module docstring's valid inequalities),
        as 3-dimensional second-order cones."""
        n = self.n
        deg = np.bincount(np.concatenate([ei[:kf], ej[:kf]]), minlength=n)
        si = np.array([p[0] for p in S])
        sj = np.array([p[1] for p in S])
        for vtx in range(n):
            inc = np.flatnonzero((si == vtx) | (sj == vtx))
            if inc.size == 0:
                continue
            at = np.flatnonzero((ei == vtx) | (ej == vtx))  # every edge column at v: A_vv = 1 - sum w
            if inc.size > budget:
                # (t / e)^2 <= u  <=>  ||(2 t / e, u - 1)|| <= u + 1, u = A_vv, t = sum_S_v w
                rows = [np.zeros(at.size, np.int64), np.full(inc.size, 1), np.full(at.size, 2)]
                cols = [at, kf + inc, at]
                vals = [np.ones(at.size), np.full(inc.size, -2.0 / budget), np.ones(at.size)]
                bld.add(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), np.array([2.0, 0.0, 0.0]),
                        clarabel.SecondOrderConeT(3))
            # u T >= 1  <=>  ||(2, u - T)|| <= u + T, T = deg_v + 1 + sum_S_v x
            T0 = float(deg[vtx] + 1)
            rows = [np.zeros(at.size, np.int64), np.zeros(inc.size, np.int64), np.full(at.size, 2),
                    np.full(inc.size, 2)]
            cols = [at, xoff + inc, at, xoff + inc]
            vals = [np.ones(at.size), -np.ones(inc.size), np.ones(at.size), np.ones(inc.size)]
            bld.add(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                    np.array([1.0 + T0, 2.0, 1.0 - T0]), clarabel.SecondOrderConeT(3))

    # -- TCGMC ------------------------------------------------------------------------------------
    def _add_tcgmc(self, bld: '_Builder', ei: np.ndarray, ej: np.ndarray, yoff: int) -> np.ndarray:
        """``[[Y_rk, I], [I, Delta_rk(w)]] >= 0`` per robot r and T-GC k (``eqn:cons:schur complement``,
        split by blocks); returns the objective on the ``Y`` variables, ``Tr(Y) / (n alpha)``."""
        n, alpha, d = self.n, self.alpha, STATE_DIM
        idx8 = svec_index(2 * d)
        ia, ib = np.triu_indices(d)
        nY = ia.size  # 10 free entries per Y
        iu8, ju8 = np.triu_indices(2 * d)
        wscale8 = np.where(iu8 == ju8, 1.0, SQRT2)
        dpos = idx8[d + ia, d + ib]  # the Delta block, entries (d + a, d + b), a <= b
        dsc = np.where(ia == ib, 1.0, SQRT2)
        ypos = idx8[ia, ib]
        base = np.zeros((2 * d, 2 * d))
        base[:d, d:] = np.eye(d)
        base[d:, :d] = np.eye(d)
        bI = np.zeros(idx8.max() + 1)
        bI[idx8[iu8, ju8]] = wscale8 * base[iu8, ju8]
        qY = np.zeros(n * alpha * nY)
        for r in range(n):
            inc = np.flatnonzero((ei == r) | (ej == r))
            other = np.where(ei[inc] == r, ej[inc], ei[inc])
            for kk in range(alpha):
                Q = self.info[:, kk]
                bvec = bI.copy()
                bvec[dpos] = dsc * Q[r][ia, ib]
                blk = r * alpha + kk
                rows = [ypos]
                cols = [yoff + blk * nY + np.arange(nY)]
                vals = [-dsc]
                qY[blk * nY:(blk + 1) * nY] = (ia == ib) / (n * alpha)
                # Delta_rk += w_e (Q_ok - Q_rk) for the edges e = (r, o)
                dQ = (Q[other] - Q[r])[:, ia, ib]  # (deg, 10)
                rows.append(np.tile(dpos, inc.size))
                cols.append(np.repeat(inc, dpos.size))
                vals.append((-dsc * dQ).ravel())
                bld.add(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), bvec,
                        clarabel.PSDTriangleConeT(2 * d))
        return qY

    def _tcgmc_value(self, W: np.ndarray) -> float:
        Delta = np.einsum('ij,jkab->ikab', W, self.info)
        return float(np.trace(np.linalg.inv(Delta), axis1=-2, axis2=-1).sum() / (self.n * self.alpha))

    # -- dual bound -------------------------------------------------------------------------------
    def _failed_bound(self, sol: GraphSolution, W: np.ndarray, z: np.ndarray, k: int, off: int, epi_row: int,
                      ei: np.ndarray, ej: np.ndarray, basis: str) -> None:
        """Dual bound of a solve that did not converge, from its last iterate (projected multipliers).

        Weak duality needs only multipliers in their cones and a minorant of the objective, so the
        bound holds for any iterate; it is as tight as the iterate is close to optimal. TCGMC's
        tangent needs every ``Delta_rk(W)`` positive definite, otherwise no bound is kept.
        """
        if self.variant == 'tcgmc':
            Delta = np.einsum('ij,jkab->ikab', W, self.info)
            if np.any(np.linalg.eigvalsh(0.5 * (Delta + np.swapaxes(Delta, -1, -2)))[..., 0] <= 0):
                return
        self._dual_bound(sol, W, z, k, off, epi_row, ei, ej, basis)
        own = np.array(sol.edges, np.int64).reshape(1, -1, 2)
        sol.lower = float(sol.bound(own)[0])

    def _dual_bound(self, sol: GraphSolution, W: np.ndarray, z: np.ndarray, k: int, off: int, epi_row: int,
                    ei: np.ndarray, ej: np.ndarray, basis: str) -> None:
        n = self.n
        y = np.maximum(z[k:k + n], 0.0)
        Z1 = psd_project(smat(z[off:off + self.n1], n))
        Z2 = psd_project(smat(z[off + self.n1:off + self.n1 + self.n2], n - 1))
        var = self.variant
        # Linear minorant l(w) = Q0 + sum_pairs Qp[i, j] w_ij of the objective, over all pairs.
        Qp = np.zeros((n, n))
        if var in ('rcgmc', 'rcamc'):
            c, i = self.coef, self.degraded
            Q0 = float(c[i])
            Qp[i, :] += c - c[i]
            Qp[:, i] += c - c[i]
        elif var == 'tcamc_paper':
            Q0 = float(self.coef.sum() / n)
        elif var == 'tcamc':
            p = np.maximum(z[epi_row:epi_row + n], 0.0)
            p = p / p.sum() if p.sum() > 0 else np.full(n, 1.0 / n)
            c = self.coef
            Q0 = float(p @ c)
            # sum_r p_r (A c)_r; w_ij moves weight c_j - c_i into row i and c_i - c_j into row j
            diff = c[None, :] - c[:, None]  # diff[i, j] = c_j - c_i
            Qp = p[:, None] * diff + p[None, :] * diff.T
        else:  # tcgmc tangent at W
            Delta = np.einsum('ij,jkab->ikab', W, self.info)
            G = np.linalg.inv(Delta)
            H = G @ G
            T = np.einsum('rkab,jkab->rj', H, self.info)  # <H_rk, Q_jk> summed over k
            na = n * self.alpha
            Q0 = float((2 * np.trace(G, axis1=-2, axis2=-1).sum() - np.trace(T)) / na)
            dT = np.diag(T)
            # d/dw_ij: -( <H_i, Q_j - Q_i> + <H_j, Q_i - Q_j> ) / (n alpha)
            Qp = -((T - dT[:, None]) + (T.T - dT[None, :])) / na
        U, UtU, _ = self.bases[basis]
        M = Z1 - U @ Z2 @ U.T
        dM = np.diag(M)
        red = Qp + dM[:, None] + dM[None, :] - 2 * M + y[:, None] + y[None, :]
        const = Q0 - float(np.trace(Z1)) + self.nu * float(np.sum(Z2 * UtU)) - (1.0 - self.eps) * float(y.sum())
        red = 0.5 * (red + red.T)
        np.fill_diagonal(red, 0.0)
        # The current graph's edges are in every graph: their negative reduced costs always count.
        be = np.array(self.base_edges, np.int64).reshape(-1, 2)
        base_pen = float(np.minimum(red[be[:, 0], be[:, 1]], 0.0).sum() * LINK_BOUND) if be.size else 0.0
        sol.const = const * self.scale
        sol.red = red * self.scale
        sol.base_penalty = base_pen * self.scale
        # c_e = b_e^T N b_e, N = U Z2 U^T: the connectivity multiplier's part of r_e (scaled_connectivity_bound)
        N = U @ Z2 @ U.T
        dN = np.diag(N)
        conn = dN[:, None] + dN[None, :] - 2 * N
        conn = np.maximum(0.5 * (conn + conn.T), 0.0)
        np.fill_diagonal(conn, 0.0)
        sol.conn = (self.nu * float(np.sum(Z2 * UtU)) * self.scale, conn * self.scale, be)
        if var == 'tcgmc':
            # The multipliers' part alone, for probe_bounds (another minorant, same multipliers).
            mred = dM[:, None] + dM[None, :] - 2 * M + y[:, None] + y[None, :]
            sol.mult = (const - Q0, 0.5 * (mred + mred.T))

    def _tangent_terms(self, W: np.ndarray) -> tuple:
        """TCGMC tangent at the weights ``W``: ``(Delta, T, c0)`` with ``Delta_i = sum_j W_ij Q_j``,
        ``T[r, j] = sum_k <G_rk^2, Q_jk>`` (``G = Delta^{-1}``) and the per-row constant ``c0``."""
        Q = self.info
        Delta = np.einsum('ij,jkab->ikab', W, Q)
        G = np.linalg.inv(Delta)
        T = np.einsum('rkab,jkab->rj', G @ G, Q)
        c0 = 2 * np.trace(G, axis1=-2, axis2=-1).sum(axis=1) - np.diag(T)  # per row, sum over k
        return Delta, T, c0

    def _probe_terms(self, sol: GraphSolution) -> tuple:
        """What both probe-bound forms start from: ``n alpha``, the information matrices, ``sol``'s
        weights, their tangent terms (:meth:`_tangent_terms`), its multipliers and the base edges."""
        W = sol.weights
        Delta, T, c0 = self._tangent_terms(W)
        const_m, mred = sol.mult
        be = np.array(self.base_edges, np.int64).reshape(-1, 2)
        return self.n * self.alpha, self.info, W, Delta, T, c0, const_m, mred, be

    def probe_bounds(self, sol: GraphSolution, pairs: np.ndarray, delta: float,
                     fixed: Optional[np.ndarray] = None) -> np.ndarray:
        """TCGMC: dual bounds on the graphs "current + fixed + pairs[c]" (one pair each) from ``sol``'s
        multipliers with, for each ``c``, the tangent at ``sol.weights`` with ``delta`` moved onto ``c``.

        Weak duality holds for any linear minorant with the same multipliers (module docstring), so
        the objective's tangent may be taken at a point suited to each candidate: where the new edge
        already carries weight, the tangent does not over-rate it. Only the tangents of rows ``i``
        and ``j`` change; no solve is needed.
        """
        m = pairs.shape[0]
        if sol.mult is None or m == 0:
            return np.full(m, -np.inf)
        na, Q, W, Delta, T, c0, const_m, mred, be = self._probe_terms(sol)
        if fixed is not None and len(fixed):
            be = np.concatenate([be, np.asarray(fixed, np.int64).reshape(-1, 2)])
        pi, pj = pairs[:, 0], pairs[:, 1]
        d = np.minimum(delta, 0.5 * np.minimum(W[pi, pi], W[pj, pj]))[:, None, None, None]
        # rows i and j after moving d onto (i, j): Delta_i += d (Q_j - Q_i), Delta_j += d (Q_i - Q_j)
        rows_T, rows_c0 = [], []
        for a, b in ((pi, pj), (pj, pi)):
            Da = Delta[a] + d * (Q[b] - Q[a])
            Ga = np.linalg.inv(Da)
            Ha = Ga @ Ga
            Ta = np.einsum('mkab,jkab->mj', Ha, Q)
            rows_T.append(Ta)
            rows_c0.append(2 * np.trace(Ga, axis1=-2, axis2=-1).sum(axis=1) - Ta[np.arange(m), a])
        # every graph's edges: the current graph's (and the fixed ones), then its pair
        ea = np.concatenate([np.broadcast_to(be[:, 0], (m, be.shape[0])), pi[:, None]], axis=1)  # (m, E)
        eb = np.concatenate([np.broadcast_to(be[:, 1], (m, be.shape[0])), pj[:, None]], axis=1)
        t = np.arange(m)[:, None]

        def tn(r: np.ndarray, c: np.ndarray) -> np.ndarray:
            # T after the move: rows i and j replaced by rows_T
            return np.where(r == pi[:, None], rows_T[0][t, c], np.where(r == pj[:, None], rows_T[1][t, c], T[r, c]))

        qp = -((tn(ea, eb) - tn(ea, ea)) + (tn(eb, ea) - tn(eb, eb))) / na
        Q0 = (c0.sum() - c0[pi] - c0[pj] + rows_c0[0] + rows_c0[1]) / na
        K, conn, _ = sol.conn
        out = scaled_connectivity_bound(Q0 + const_m, K / self.scale, qp + mred[ea, eb], conn[ea, eb] / self.scale, 1)
        return out * self.scale

    def probe_bounds_sets(self, sol: GraphSolution, sets: np.ndarray, delta: float) -> np.ndarray:
        """TCGMC: :meth:`probe_bounds` for the graphs "current + sets[t]", ``sets`` (S, k, 2): the
        tangent is taken with ``delta`` (at most a third of the smaller diagonal entry per edge, so
        every ``Delta`` stays positive definite) moved onto each of the ``k`` pairs."""
        S = sets.shape[0]
        if sol.mult is None or S == 0:
            return np.full(S, -np.inf)
        na, Q, W, Delta, T, c0, const_m, mred, be = self._probe_terms(sol)
        out = np.empty(S)
        for t in range(S):
            E = [(int(a), int(b)) for a, b in sets[t]]
            d = {e: min(delta, min(W[e[0], e[0]], W[e[1], e[1]]) / 3.0) for e in E}
            rows = sorted({v for e in E for v in e})
            Dn = Delta[rows].copy()
            for ri, r in enumerate(rows):
                for (a, b) in E:
                    if r in (a, b):
                        o = b if r == a else a
                        Dn[ri] += d[(a, b)] * (Q[o] - Q[r])
            Gn = np.linalg.inv(Dn)
            Tr_ = np.einsum('rkab,jkab->rj', Gn @ Gn, Q)
            Tn = T.copy()
            Tn[rows] = Tr_
            c0n = c0.copy()
            c0n[rows] = 2 * np.trace(Gn, axis1=-2, axis2=-1).sum(axis=1) - Tr_[np.arange(len(rows)), rows]
            ea = np.concatenate([be[:, 0], sets[t, :, 0]])
            eb = np.concatenate([be[:, 1], sets[t, :, 1]])
            dT = np.diag(Tn)
            qp = -((Tn[ea, eb] - dT[ea]) + (Tn[eb, ea] - dT[eb])) / na
            K, conn, _ = sol.conn
            out[t] = scaled_connectivity_bound(np.array([c0n.sum() / na + const_m]), K / self.scale,
                                               (qp + mred[ea, eb])[None], conn[ea, eb][None] / self.scale,
                                               sets.shape[1])[0]
        return out * self.scale


__all__ = ['ATTEMPTS', 'FixedGraphSolver', 'GraphSolution', 'dfs_order', 'haar_basis', 'spanning_tree_incidence', 'svec_index', 'smat', 'psd_project']
