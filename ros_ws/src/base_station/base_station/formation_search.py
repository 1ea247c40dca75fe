r"""Search machinery of formation synthesis: constructive layout, annealing, SLSQP polish.

All lengths in [m]. The annealing energy (to minimise) is

.. math:: U(X) = \sum_{i<j} \max(0, 2 d_{sen} - d_{ij})^2 + w\,V(X),

the coverage deficit of ``eqn: obj-coverage`` (corrected: only overlapping pairs) plus ``w`` times the sum of
squared constraint violations ``V`` (``eqn: con-collision`` .. ``eqn: teamdist2target``). A warm
start adds ``mu sum_i ||X_i - X_i^0||^2``: the optimum is degenerate (a leaf may swing around its
parent at no cost), and this tie-breaker keeps robots where they are unless moving pays.
"""

from __future__ import annotations

from collections import deque
from typing import Optional

import numpy as np
from scipy.optimize import minimize

from base_station import formation_kernels
from base_station.formation_objective import constraint_violations, pair_distances
from base_station.params import FormationParams


class FormationProblem:
    """Problem data shared by the search stages (validated by the caller, not modified).

    ``adjacency`` (n, n) bool, ``target`` (2,) [m], ``params`` the distances, box and weights.
    """

    def __init__(self, adjacency: np.ndarray, target: np.ndarray, params: FormationParams) -> None:
        self.adj = adjacency
        self.n = adjacency.shape[0]
        self.target = target
        self.p = params
        self.lo = np.asarray(params.box_min, float)
        self.hi = np.asarray(params.box_max, float)
        self.two_sen = 2.0 * params.d_sen
        self.neighbours = [np.flatnonzero(adjacency[i]) for i in range(self.n)]
        self.compiled = params.kernel == 'compiled'
        # The compiled kernels' layout: C-contiguous bool adjacency, neighbours in CSR form.
        self.adj_c = np.ascontiguousarray(adjacency, dtype=bool)
        self.nb_ptr = np.concatenate([[0], np.cumsum([nb.size for nb in self.neighbours])]).astype(np.int64)
        self.nb_idx = (np.concatenate(self.neighbours) if self.n else np.zeros(0)).astype(np.int64)
        self.target_c = np.ascontiguousarray(target, dtype=float)
        # Violation weight: an edge stretched by delta past d_mc costs w delta^2 against a coverage
        # gain of about 2 (2 d_sen - d_mc) delta, so the annealed overshoot is (2 d_sen - d_mc) / w.
        self.weight = params.anneal_penalty_weight


def move_energies(prob: FormationProblem, i: int, cand: np.ndarray, others: np.ndarray, mask: np.ndarray,
                  centroid_xy: Optional[np.ndarray], x_old: Optional[np.ndarray],
                  anchor: Optional[np.ndarray] = None, anchor_weight: float = 0.0) -> np.ndarray:
    """Energy terms that depend on robot ``i``, for each candidate position ``cand`` (K, 3).

    The differences between entries are the changes of the annealing energy ``U`` when robot
    ``i`` moves between the candidates (O(K n) work, the incremental update of a single-robot
    move).

    ``others`` (n, 3) are the current positions, ``mask`` (n,) selects the robots counted (placed
    and not ``i``), ``centroid_xy`` is the current team centroid on the ground and ``x_old`` the
    current position of ``i`` (both None: the centroid term is left out); ``anchor`` (3,) is the
    warm-start position of ``i``, pulling with ``anchor_weight`` [1].
    """
    p = prob.p
    if prob.compiled:
        use_centroid, use_anchor = centroid_xy is not None, anchor is not None
        return formation_kernels.move_energies(
            _f64(cand), _f64(others), _bool(mask), _bool(prob.adj[i] & mask), prob.lo, prob.hi, prob.two_sen,
            float(p.d_safe), float(p.d_comm), float(prob.weight), use_centroid,
            _f64(centroid_xy) if use_centroid else _NONE2, _f64(x_old) if use_centroid else _NONE3,
            prob.target_c, float(p.team_target_distance), use_anchor, _f64(anchor) if use_anchor else _NONE3,
            float(anchor_weight))
    d = np.sqrt(((cand[:, None, :] - others[None, :, :]) ** 2).sum(axis=2))  # (K, n)
    over = np.maximum(0.0, prob.two_sen - d)
    close = np.maximum(0.0, p.d_safe - d)
    far = np.maximum(0.0, d - p.d_comm)
    edge = prob.adj[i] & mask
    cov = (over ** 2) @ mask
    viol = (close ** 2) @ mask + (far ** 2) @ edge
    viol += (np.maximum(0.0, prob.lo - cand) ** 2).sum(axis=1) + (np.maximum(0.0, cand - prob.hi) ** 2).sum(axis=1)
    if centroid_xy is not None:
        c = centroid_xy + (cand[:, :2] - x_old[:2]) / prob.n
        viol += np.maximum(0.0, np.linalg.norm(c - prob.target, axis=1) - p.team_target_distance) ** 2
    energy = cov + prob.weight * viol
    if anchor is not None:
        energy += anchor_weight * ((cand - anchor) ** 2).sum(axis=1)
    return energy


_NONE2 = np.zeros(2)
_NONE3 = np.zeros(3)


def _f64(x: np.ndarray) -> np.ndarray:
    """``x`` as a writable C-contiguous float64 array (the kernels' signature); no copy if it is."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _bool(x: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.bool_)
    return a if a.flags.writeable else a.copy()


def _fit_translation(prob: FormationProblem, X: np.ndarray) -> np.ndarray:
    """Translate ``X`` so its ground centroid sits on the target and it lies in the box if it fits."""
    shift = np.empty(3)
    shift[:2] = prob.target - X[:, :2].mean(axis=0)
    shift[2] = 0.5 * (prob.lo[2] + prob.hi[2]) - 0.5 * (X[:, 2].min() + X[:, 2].max())
    lo_shift, hi_shift = prob.lo - X.min(axis=0), prob.hi - X.max(axis=0)
    # Where the extent fits, clamp the shift into the range keeping every robot inside the box.
    fits = lo_shift <= hi_shift
    shift[fits] = np.clip(shift[fits], lo_shift[fits], hi_shift[fits])
    return X + shift


def shift_into_reach(prob: FormationProblem, X: np.ndarray) -> np.ndarray:
    """Shortest rigid translation of ``X`` that puts its ground centroid within ``E`` of the target
    (``eqn: teamdist2target``) and, along each axis where its extent fits, inside the box."""
    off = X[:, :2].mean(axis=0) - prob.target
    dist = float(np.linalg.norm(off))
    reach = 0.999 * prob.p.team_target_distance
    shift = np.zeros(3)
    if dist > reach:
        shift[:2] = -off * (1.0 - reach / dist)
    lo_shift, hi_shift = prob.lo - X.min(axis=0), prob.hi - X.max(axis=0)
    fits = lo_shift <= hi_shift
    shift[fits] = np.clip(shift[fits], lo_shift[fits], hi_shift[fits])
    return X + shift


def constructive_layout(prob: FormationProblem, rng: np.random.Generator, n_candidates: int = 48) -> np.ndarray:
    """Greedy BFS embedding of the graph: each robot at ``d_mc`` from its BFS parent.

    The root of each connected component is its centre (smallest eccentricity); every later
    robot takes the best of ``n_candidates`` random directions around its parent by the
    annealing energy restricted to the robots already placed, plus a weak pull toward the
    target that keeps the layout compact (it must fit in the box around the target).
    """
    n, p = prob.n, prob.p
    X = np.zeros((n, 3))
    placed = np.zeros(n, bool)
    centre = np.array([prob.target[0], prob.target[1], 0.5 * (prob.lo[2] + prob.hi[2])])
    pull = 1e-3 * prob.two_sen ** 2 / p.d_comm ** 2
    while not placed.all():
        comp = _component(prob, int(np.flatnonzero(~placed)[0]))
        root = min(comp, key=lambda v: _eccentricity(prob, v))
        order, parent = _bfs(prob, root)
        for v in order:
            if parent[v] < 0:
                if not placed.any():
                    X[v] = centre
                    placed[v] = True
                    continue
                base = centre
                radius = 2.0 * prob.two_sen + p.d_comm * np.cbrt(placed.sum())
            else:
                base, radius = X[parent[v]], p.d_comm
            u = rng.standard_normal((n_candidates, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            cand = base + radius * u
            nb = prob.neighbours[v][placed[prob.neighbours[v]]]
            if nb.size > 1:  # a non-tree edge: also try points between the placed neighbours
                mid = X[nb].mean(axis=0)
                cand = np.vstack([cand, mid + 0.5 * p.d_comm * u[: n_candidates // 2]])
            e = move_energies(prob, v, cand, X, placed, None, None)
            e += pull * ((cand - centre) ** 2).sum(axis=1)
            X[v] = cand[int(np.argmin(e))]
            placed[v] = True
    return _fit_translation(prob, X)


def _component(prob: FormationProblem, start: int) -> list:
    seen = {start}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in prob.neighbours[v]:
            if int(w) not in seen:
                seen.add(int(w))
                queue.append(int(w))
    return sorted(seen)


def _bfs(prob: FormationProblem, root: int):
    parent = {root: -1}
    order = [root]
    queue = deque([root])
    while queue:
        v = queue.popleft()
        for w in prob.neighbours[v]:
            w = int(w)
            if w not in parent:
                parent[w] = v
                order.append(w)
                queue.append(w)
    return order, parent


def _eccentricity(prob: FormationProblem, v: int) -> int:
    order, parent = _bfs(prob, v)
    depth = {v: 0}
    for w in order[1:]:
        depth[w] = depth[parent[w]] + 1
    return max(depth.values())


def anneal(prob: FormationProblem, X0: np.ndarray, rng: np.random.Generator, moves: int, t_start: float,
           t_end: float, step_start: float, step_end: float, n_candidates: int,
           anchor: Optional[np.ndarray] = None, anchor_weight: float = 0.0) -> np.ndarray:
    """Simulated annealing with single-robot moves and incremental energy updates.

    Each move picks a robot, proposes ``n_candidates - 1`` positions (Gaussian steps, and one
    jump to ``d_mc`` from a random neighbour, which lets a robot swap sides of its neighbour),
    evaluates the energy change of all of them against the other robots at once (O(K n)), and
    draws the new position from the heat-bath distribution ``exp(-U_k / T)`` over the
    candidates and the current position. ``T`` and the step size decay geometrically.
    ``anchor`` (n, 3), if given, adds ``anchor_weight * ||X_i - anchor_i||^2`` to the energy.
    """
    n, p = prob.n, prob.p
    X = X0.copy()
    if n < 2 or moves <= 0:
        return X
    k = n_candidates - 1
    centroid = X[:, :2].mean(axis=0)
    frac = np.arange(moves) / max(moves - 1, 1)
    temps = t_start * (t_end / t_start) ** frac
    steps = step_start * (step_end / step_start) ** frac
    robots = rng.integers(0, n, moves)
    noise = rng.standard_normal((moves, k, 3))
    jump_dir = rng.standard_normal((moves, 3))
    jump_dir /= np.linalg.norm(jump_dir, axis=1, keepdims=True)
    pick_nb = rng.random(moves)
    pick = rng.random(moves)
    if prob.compiled:
        X = np.array(X, dtype=np.float64, order='C')
        use_anchor = anchor is not None
        formation_kernels.anneal_moves(
            X, prob.adj_c, prob.nb_ptr, prob.nb_idx, prob.lo, prob.hi, prob.two_sen, float(p.d_safe),
            float(p.d_comm), float(prob.weight), prob.target_c, float(p.team_target_distance), robots, temps, steps,
            noise, jump_dir, pick_nb, pick, use_anchor, _f64(anchor) if use_anchor else np.zeros((n, 3)),
            float(anchor_weight))
        return X
    mask_all = np.ones(n, bool)
    for s in range(moves):
        i = robots[s]
        x_old = X[i].copy()
        cand = np.empty((k + 1, 3))
        cand[0] = x_old
        cand[1:] = x_old + steps[s] * noise[s]
        nb = prob.neighbours[i]
        if nb.size:
            j = nb[int(pick_nb[s] * nb.size)]
            cand[k] = X[j] + p.d_comm * jump_dir[s]
        mask_all[i] = False
        e = move_energies(prob, i, cand, X, mask_all, centroid, x_old,
                          None if anchor is None else anchor[i], anchor_weight)
        mask_all[i] = True
        w = np.exp(-(e - e.min()) / temps[s])
        c = int(np.searchsorted(np.cumsum(w), pick[s] * w.sum()))
        c = min(c, k)
        if c:
            X[i] = cand[c]
            centroid += (cand[c, :2] - x_old[:2]) / n
    return X


def polish(prob: FormationProblem, X0: np.ndarray, max_iter: int, tol: float = 1e-6) -> np.ndarray:
    r"""Local polish by SLSQP with analytic gradients, in lengths scaled by ``d_mc``.

    Maximises the corrected ``eqn: obj-coverage`` subject to, as smooth inequalities,
    ``d_ij^2 >= d_s^2`` for every pair, ``d_ij^2 <= d_mc^2`` for every edge,
    ``||c_xy - X_target||^2 <= E^2`` and the box faces. If SLSQP stops short of ``tol / 100``
    (its line search fails when the coverage gradient fights tight constraints), the point is
    projected onto the constraints (minimum ``||X - X_k||^2``, a well-conditioned problem) and
    the polish repeated from there. Returned: the best-covering stage within ``tol / 100``, else
    within ``tol`` [m], else the least violating.
    """
    if prob.n < 2:
        return np.clip(X0, prob.lo, prob.hi)
    # Aim well inside the tolerance: when d_s = d_mc no margin is possible and SLSQP can stop
    # with a violation just under ``tol``.
    strict = 1e-2 * tol
    X = _active_set_slsqp(prob, X0, max_iter, project=False)
    runs = [(X, _max_violation(prob, X))]
    if runs[0][1] > strict:
        # The projection either succeeds quickly or the request is (nearly) infeasible: cap it.
        Xp = _active_set_slsqp(prob, X, min(max_iter, 100), project=True, rounds=2)
        runs.append((Xp, _max_violation(prob, Xp)))
        if runs[-1][1] <= tol:
            Xq = _active_set_slsqp(prob, Xp, max_iter, project=False)
            runs.append((Xq, _max_violation(prob, Xq)))
    for limit in (strict, tol):
        ok = [r for r in runs if r[1] <= limit]
        if ok:
            return min(ok, key=lambda r: _deficit(prob, r[0]))[0]
    return min(runs, key=lambda r: r[1])[0]


def _max_violation(prob: FormationProblem, X: np.ndarray) -> float:
    return max(constraint_violations(X, prob.adj, prob.target, prob.p).values())


def _deficit(prob: FormationProblem, X: np.ndarray) -> float:
    """Coverage deficit ``sum_{i<j} max(0, 2 d_sen - d_ij)^2`` [m^2] (to minimise)."""
    return float(np.sum(np.maximum(0.0, prob.two_sen - pair_distances(X)) ** 2))


def _active_set_slsqp(prob: FormationProblem, X0: np.ndarray, max_iter: int, project: bool,
                      rounds: int = 6) -> np.ndarray:
    """SLSQP with collision constraints on the pairs closer than ``d_s + d_mc`` only.

    SLSQP's cost grows with the number of constraints times the variables squared; pairs that end
    closer than ``d_s`` without a constraint are added and the run repeated (active-set rounds).
    """
    p = prob.p
    ii, jj = np.triu_indices(prob.n, 1)
    edge = prob.adj[ii, jj]
    X = np.clip(X0, prob.lo, prob.hi)
    anchor = X.copy() if project else None
    d = np.linalg.norm(X[ii] - X[jj], axis=1)
    active = edge | (d < p.d_safe + p.d_comm)
    # Box constraints cost SLSQP time too, so only coordinates near a box face get one.
    reach = 2.0 * p.d_comm
    near_lo, near_hi = X - prob.lo < reach, prob.hi - X < reach
    for _ in range(rounds):
        X = _slsqp(prob, X, ii[active], jj[active], edge[active], near_lo, near_hi, max_iter, anchor)
        d = np.linalg.norm(X[ii] - X[jj], axis=1)
        missed = ~active & (d < p.d_safe + 1e-3 * p.d_comm)
        outside = (~near_lo & (X < prob.lo)) | (~near_hi & (X > prob.hi))
        if not missed.any() and not outside.any():
            break
        active |= d < p.d_safe + p.d_comm
        near_lo |= X - prob.lo < reach
        near_hi |= prob.hi - X < reach
    return np.clip(X, prob.lo, prob.hi)


def _slsqp(prob: FormationProblem, X0: np.ndarray, ii: np.ndarray, jj: np.ndarray, edge: np.ndarray,
           near_lo: np.ndarray, near_hi: np.ndarray, max_iter: int,
           anchor: Optional[np.ndarray] = None) -> np.ndarray:
    """One SLSQP run with collision constraints on the pairs ``(ii, jj)`` (``edge`` marks edges)
    and the box faces ``X >= B_min`` / ``X <= B_max`` only on the coordinates flagged in
    ``near_lo`` / ``near_hi`` (n, 3).

    Minimises the coverage deficit over all pairs, or with ``anchor`` (n, 3) the squared distance
    to it (projection onto the constraints).
    """
    n, p = prob.n, prob.p
    L = p.d_comm
    ai, aj = np.triu_indices(n, 1)
    ei, ej = ii[edge], jj[edge]
    two_sen = prob.two_sen / L
    # A hair of margin so that SLSQP's own tolerance cannot leave a violation above 1e-6 m (none
    # when d_s = d_mc: edges must then sit exactly at that length).
    margin = min(1e-7, 0.25 * (p.d_comm - p.d_safe) / L)
    ds2 = (p.d_safe / L + margin) ** 2
    dc2 = (1.0 - margin) ** 2
    e2 = (max(p.team_target_distance / L - margin, 0.0)) ** 2
    tgt = prob.target / L
    m_pairs, m_edges = ii.size, ei.size
    rows_p = np.arange(m_pairs)
    rows_e = np.arange(m_edges)

    a = None if anchor is None else anchor.ravel() / L

    def fun(y):
        if a is not None:
            return 0.5 * np.sum((y - a) ** 2), y - a
        Y = y.reshape(n, 3)
        diff = Y[ai] - Y[aj]
        d = np.sqrt((diff ** 2).sum(axis=1))
        over = np.maximum(0.0, two_sen - d)
        coef = -2.0 * over / np.maximum(d, 1e-12)
        g_pair = coef[:, None] * diff
        g = np.zeros((n, 3))
        np.add.at(g, ai, g_pair)
        np.subtract.at(g, aj, g_pair)
        return np.sum(over ** 2), g.ravel()

    def cons(y):
        Y = y.reshape(n, 3)
        dp = Y[ii] - Y[jj]
        de = Y[ei] - Y[ej]
        c = Y[:, :2].mean(axis=0) - tgt
        return np.concatenate([(dp ** 2).sum(axis=1) - ds2, dc2 - (de ** 2).sum(axis=1), [e2 - c @ c]])

    def cons_jac(y):
        Y = y.reshape(n, 3)
        J = np.zeros((m_pairs + m_edges + 1, n, 3))
        dp = 2.0 * (Y[ii] - Y[jj])
        J[rows_p, ii] = dp
        J[rows_p, jj] = -dp
        de = 2.0 * (Y[ei] - Y[ej])
        J[m_pairs + rows_e, ei] = -de
        J[m_pairs + rows_e, ej] = de
        c = Y[:, :2].mean(axis=0) - tgt
        J[-1, :, :2] = -2.0 * c / n
        return J.reshape(m_pairs + m_edges + 1, 3 * n)

    # The box as linear inequalities on the flagged coordinates (see _active_set_slsqp).
    i_lo, i_hi = np.flatnonzero(near_lo.ravel()), np.flatnonzero(near_hi.ravel())
    lo = np.tile(prob.lo / L, n)[i_lo]
    hi = np.tile(prob.hi / L, n)[i_hi]
    box_jac = np.zeros((i_lo.size + i_hi.size, 3 * n))
    box_jac[np.arange(i_lo.size), i_lo] = 1.0
    box_jac[i_lo.size + np.arange(i_hi.size), i_hi] = -1.0
    box = {'type': 'ineq', 'fun': lambda y: np.concatenate([y[i_lo] - lo, hi - y[i_hi]]),
           'jac': lambda y: box_jac}
    res = minimize(fun, X0.ravel() / L, jac=True, method='SLSQP',
                   constraints=[{'type': 'ineq', 'fun': cons, 'jac': cons_jac}, box],
                   options={'maxiter': int(max_iter), 'ftol': 1e-12})
    return res.x.reshape(n, 3) * L
