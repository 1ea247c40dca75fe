"""Exact configuration generation: branch and bound over the candidate edge additions.

The binary variables are the off-diagonal entries of ``Pi`` outside the current graph (removals
never help, see :mod:`base_station.objectives`).

The search (``_SubsetSearch``, on :class:`~base_station.fixed_graph.FixedGraphSolver`): a node
``(F, S, r)`` is "the current graph plus the fixed additions F plus at most r of the allowed
candidates S". Its bound is the edge-weight relaxation over S only, whose LMIs stay sparse while
S is small (Clarabel's chordal decomposition), raised by the dual bounds of every exact solve so
far: weak duality makes one solve's multipliers a bound on *every* graph. For ``e = 1`` the root is
a partition of the candidates into stars (the degraded robot's first) instead of one dense
relaxation, and a candidate whose pool bound cannot beat the incumbent is dropped without a
solve. Each relaxation's largest ``x`` is settled exactly (incumbent heuristic) and the rest is
split by relaxed mass (SOS1, one addition left) or on that candidate. TCGMC settles graphs and
bounds nodes first with outer approximations (tangent cuts of ``Tr(Delta^-1)``, Kelley iterations
on linear-objective SDPs, started from "probe" tangents where the new edge carries weight); only a
graph they can neither prune nor close gets an exact solve: Newton steps from the outer
approximation's weights, each certifying a lower bound, stopped as soon as they prune or certify
the optimum (:meth:`~base_station.fixed_graph.FixedGraphSolver.solve`; the Schur-complement SDP when
they do not), so an exact graph is settled when its own lower bound is within the tolerance of its
value or of the incumbent. Its ``e = 1`` search
settles the candidates one by one (no relaxations): the probe bounds of the current graph's
multipliers (:meth:`~base_station.fixed_graph.FixedGraphSolver.probe_bounds`) leave few. With
``e >= 2`` a greedy incumbent (``e`` successive exact ``e = 1`` searches) comes first. A solve
that fails even after the retries of :meth:`~base_station.fixed_graph.FixedGraphSolver.solve`
leaves its graph with the bound of its multipliers, and a failed relaxation is branched on; the
result is then proven only if those bounds close the gap (:attr:`ConfigResult.proven`). Ties
(objectives within ``rel_gap``) go to the configuration with fewer added edges. Times:
``scripts/bench_reconfig.py`` (README); the choices and their measurements: ``docs/DECISIONS.md``.
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .dense_model import DenseGraphModel
from .graphs import SUPPORT_TOL, check_reconfiguration, metropolis_hastings, non_edges
from .fixed_graph import LINK_BOUND, NEWTON_GAP, FixedGraphSolver
from .objectives import VARIANTS, clean_weights, objective_value, stack_covariances
from .params import ReconfigParams

#: Relative gap up to which a configuration counts as proven optimal (:attr:`ConfigResult.proven`).
PROVEN_GAP = 1e-6
#: TCGMC: outer-approximation (tangent-cut) iterations per graph or node before an exact solve.
OA_ITERATIONS = 4
#: Single additions with the best dual bounds settled before the search.
SUBSET_HEURISTIC_K = 8
#: TCGMC: tangent-cut iterations per relaxation node (the node is split after them).
OA_RELAX_ITERATIONS = 2
#: Nodes with at most this many candidates left (one addition) are settled graph by graph (TCGMC:
#: every one-addition node without fixed additions, cheaper than its relaxations).
SUBSET_LEAF = 2
#: TCGMC: tangents every OA solve starts from (the current graph's and the latest incumbents').
OA_BASE_CUTS = 4
#: e >= 2: share of the time limit the greedy incumbent (repeated e = 1 searches) may use.
GREEDY_SHARE = 0.25
#: TCGMC: weight moved onto a graph's new edges for its extra starting tangents (see _probe_cuts).
OA_PROBES = (0.1, 0.25)


@dataclass
class ConfigResult:
    """Outcome of configuration generation.

    Attributes
    ----------
    adjacency : ndarray of bool (n, n) or None
        The new graph ``Pi`` without its diagonal (``None`` when nothing feasible was found: the
        caller keeps its previous configuration).
    weights : ndarray (n, n) or None
        Fusion weights ``A``: symmetric, doubly stochastic, supported on ``adjacency``.
    objective : float
        The variant's objective at ``weights`` (numpy evaluation of the cleaned ``A``).
    bound : float
        Best proven lower bound on the optimum.
    gap : float
        ``(objective - bound) / max(|objective|, 1e-12)``, 0 when proven optimal.
    nodes : int
        Continuous SDPs solved (relaxations and candidate evaluations).
    solve_s : float
        Wall time [s].
    status : str
        ``'optimal'``, ``'time_limit'``, ``'no_tgcs'`` (alpha = 0), ``'numerical: ...'`` (some node
        failed, the best found is returned with its gap) or ``'solver_error: ...'`` / ``'infeasible'``
        (nothing returned).
    added : list of [i, j]
        Edges added to the current graph.
    heuristic_s : float
        Time at which the final incumbent was found [s].
    inaccurate : int
        Solves Clarabel ended as 'optimal_inaccurate' (used with a weakened bound).
    retried : int
        Solves that needed more than one try (the Haar basis, other Clarabel settings or the cvxpy
        model, see :meth:`~base_station.fixed_graph.FixedGraphSolver.solve`).
    failed : int
        Solves that failed after every retry (bounded by their iterate's multipliers and branched
        on; the search may still prove optimality). Time limits are not counted.
    proves : {'configuration', 'graph', 'weights'}
        What ``bound``, ``gap`` and :attr:`proven` certify: ``'configuration'``, the graph and
        the weights are the MISDP's optimum; ``'graph'``, the graph is the MISDP optimum's, the
        weights are not optimised (``objective`` is at the returned weights, ``details`` gives
        the MISDP's); ``'weights'``, the weights are optimal for the returned graph, the graph
        is not proven optimal (``details`` says how it was chosen).
    nu : float or None
        The connectivity margin the weights were bounded by (:meth:`ReconfigParams.margin`);
        None for a result that optimised nothing.
    details : dict
        Strategy-specific numbers for the decision record (JSON-ready).
    """

    adjacency: Optional[np.ndarray]
    weights: Optional[np.ndarray]
    objective: float
    bound: float
    gap: float
    nodes: int
    solve_s: float
    status: str
    added: list = field(default_factory=list)
    heuristic_s: float = 0.0
    inaccurate: int = 0
    retried: int = 0
    failed: int = 0
    proves: str = 'configuration'
    nu: Optional[float] = None
    details: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when a valid configuration is returned."""
        return self.adjacency is not None

    @property
    def proven(self) -> bool:
        """True when a configuration is returned with ``gap <= PROVEN_GAP`` (optimal to that tolerance)."""
        return self.ok and bool(np.isfinite(self.gap)) and self.gap <= PROVEN_GAP


def _gap(obj: float, bound: float) -> float:
    if not np.isfinite(obj):
        return np.inf
    return float(max(0.0, obj - bound) / max(abs(obj), 1e-12))


class _SubsetSearch:
    """Branch and bound over sets of allowed candidates on the sparse fixed-graph solver.

    A node ``(F, S, r)`` holds the graphs "current + F + at most r of S". Its bound is the
    relaxation of :meth:`~base_station.fixed_graph.FixedGraphSolver.solve` over ``S`` (sparse when
    ``S`` is small), raised by the dual bounds of every exact solve so far (``pool``). Every
    relaxation's largest ``x`` is evaluated exactly (the incumbent heuristic) and leaves the node;
    the rest is split in two by relaxed mass (``r = 1``, SOS1) or on that candidate (``r >= 2``).
    With ``e = 1`` the root is not the dense all-candidate relaxation but a partition of the
    candidates into stars (the degraded robot's star first, then by lower endpoint), each a sparse
    relaxation.
    """

    def __init__(self, solver: FixedGraphSolver, candidates: list, budget: int, rel_gap: float,
                 deadline: float, t0: float, degraded: int, factory=None, root_limited: bool = False) -> None:
        self.solver, self.cands, self.e = solver, [tuple(c) for c in candidates], int(budget)
        # the top-level search solves the current graph without a time limit (it must always have
        # an answer); a sub-search's root is bounded by the deadline like every other solve
        self.root_limited = bool(root_limited)
        self.factory = factory  # adjacency -> FixedGraphSolver (greedy incumbent for e >= 2)
        self.ci = np.array(self.cands, np.int64).reshape(-1, 2)
        self.m = len(self.cands)
        self.rel_gap, self.deadline, self.t0, self.degraded = rel_gap, deadline, t0, int(degraded)
        self.inc_value = np.inf
        self.inc_set: Optional[tuple] = None
        self.inc_sol = None
        self.inc_time = 0.0
        self.nodes = 0
        self.cache: dict = {}
        self.errors: list = []
        self.inaccurate = 0
        self.retried = 0  # solves that needed a retry (FixedGraphSolver.solve)
        self.failed = 0  # solves that failed after every retry
        self.lb1 = np.full(self.m, -np.inf)  # pool bound on "current + c" (e = 1 pruning)
        self.hit_time_limit = False  # a solve stopped at the deadline (Clarabel's MaxTime)
        self.pool: list = []
        # TCGMC: bound with outer-approximation (tangent-cut) solves before any SDP-block solve.
        self.oa = solver.variant == 'tcgmc'
        self.base_cuts: list = []
        self.ref_weights: Optional[np.ndarray] = None

    def _kelley(self, added: tuple, relax: tuple, rest: int, bound: float):
        """Outer-approximation loop (TCGMC): solve with the base tangents plus those of this loop, add
        the tangent at each solution, stop once the bound prunes, the gap closes or after
        OA_ITERATIONS. Returns ``(lower bound, last solution or None)``; every fixed-graph iterate
        is a feasible configuration and is offered as incumbent."""
        local = self._probe_cuts(added) if not relax else []
        sol = None
        for _ in range(OA_ITERATIONS if not relax else OA_RELAX_ITERATIONS):
            if self.timed_out():
                break
            sol = self.solver.solve(added, relax, rest, time_limit_s=self.remaining(), oa=True,
                                    cut_ids=self.base_cuts + local)
            self._record(sol)
            if not sol.ok:
                return bound, sol
            bound = max(bound, sol.lower)
            local.append(self.solver.add_cut(sol.weights))
            if not relax:
                key = tuple(sorted(self.cands.index(p) for p in added))
                self.add_to_pool(sol)
                self.offer(sol, key)
                if sol.value - bound <= self.tol() + self.rel_gap * abs(sol.value):
                    break
            if bound >= self.inc_value - self.tol():
                break
        return bound, sol

    def tol(self) -> float:
        return self.rel_gap * max(abs(self.inc_value), 1e-12) if np.isfinite(self.inc_value) else 0.0

    def remaining(self) -> float:
        return self.deadline - time.perf_counter()

    def timed_out(self) -> bool:
        return self.remaining() <= 0

    def _record(self, sol) -> None:
        self.nodes += 1
        if sol.ok:
            self.inaccurate += int(sol.inaccurate)
            self.retried += int(getattr(sol, 'attempts', 1) > 1)
        elif sol.status != 'infeasible':
            self.errors.append(sol.status)
            if 'MaxTime' in sol.status:
                self.hit_time_limit = True
            else:
                self.failed += 1

    def evaluate(self, chosen: tuple, limited: bool = True, start: Optional[np.ndarray] = None,
                 prune_above: Optional[float] = None):
        """Exact SDP of "current + chosen" (candidate indices), cached; offered as incumbent.

        Solves stop at the deadline (Clarabel's own time limit, so one long solve cannot overrun it)
        unless ``limited`` is False. ``start``: weights feasible for the graph (TCGMC's Newton start);
        ``prune_above``: TCGMC's Newton solve may stop once its lower bound reaches it.
        """
        key = tuple(sorted(int(c) for c in chosen))
        if key in self.cache:
            return self.cache[key]
        sol = self.solver.solve(tuple(self.cands[c] for c in key), time_limit_s=self.remaining() if limited else None,
                                start=start, prune_above=prune_above)
        self._record(sol)
        self.cache[key] = sol
        # a failed solve's multipliers still bound every graph (FixedGraphSolver.solve)
        self.add_to_pool(sol)
        if sol.ok:
            self.offer(sol, key)
        return sol

    def add_to_pool(self, sol) -> None:
        """Keep a fixed-graph solve's dual bound (valid for every graph, see :mod:`base_station.fixed_graph`)."""
        if sol.red is None:
            return
        if self.e > 1:
            self.pool.append(sol)
        if self.m:
            self.lb1 = np.maximum(self.lb1, sol.bound(self.ci[:, None, :]))

    def probe(self, sol) -> None:
        """TCGMC: raise lb1 by :meth:`~base_station.fixed_graph.FixedGraphSolver.probe_bounds` of ``sol``."""
        if not (self.oa and self.m and sol.ok and sol.mult is not None):
            return
        open_ = np.flatnonzero(self.lb1 < self.inc_value - self.tol())
        for delta in OA_PROBES + (0.2,):
            if open_.size == 0:
                break
            self.lb1[open_] = np.maximum(self.lb1[open_], self.solver.probe_bounds(sol, self.ci[open_], delta))
            open_ = open_[self.lb1[open_] < self.inc_value - self.tol()]

    def _probe_cuts(self, added: tuple) -> list:
        """Tangents at the current graph's optimal weights with ``delta`` moved onto the added edges
        (``A_ij += delta``, ``A_ii, A_jj -= delta``), for each ``delta`` in OA_PROBES.

        A first outer approximation with only the current graph's tangent over-rates a new edge
        (the linearisation sees no curvature) and puts much weight on it; a tangent taken where the
        new edge already carries weight corrects that before any solve (``docs/DECISIONS.md``).
        """
        if self.ref_weights is None or not added:
            return []
        ids = []
        for delta in OA_PROBES:
            W = self.ref_weights.copy()
            for i, j in added:
                d = min(delta, 0.5 * W[i, i], 0.5 * W[j, j])
                W[i, j] += d
                W[j, i] += d
                W[i, i] -= d
                W[j, j] -= d
            ids.append(self.solver.add_cut(W))
        return ids

    def resolve_graph(self, chosen: tuple, bound: float) -> float:
        """Settle one graph: prune it by bound or find its optimum.

        Returns ``inf`` when the graph is settled, else the lower bound left on it (its solve failed
        even after the retries of :meth:`~base_station.fixed_graph.FixedGraphSolver.solve`):
        ``bound``, raised by the outer approximation's bound and by the failed solve's own dual
        bound. TCGMC first runs the outer-approximation loop (cheap); only a graph it can neither
        prune nor close gets the exact SDP-block solve.
        """
        key = tuple(sorted(int(c) for c in chosen))
        if key in self.cache:
            # a cached failure (solver error, time limit) has settled nothing
            return self._left(self.cache[key], bound)
        start = prune = None
        if self.oa:
            lower, sol = self._kelley(tuple(self.cands[c] for c in key), (), 0, bound)
            if sol is not None and sol.status == 'infeasible':
                # the outer approximation has the graph's exact constraints: no feasible weights
                self.cache[key] = sol
                return np.inf
            if sol is not None and sol.ok:
                if lower >= self.inc_value - self.tol() or sol.value - lower <= self.rel_gap * abs(sol.value):
                    self.cache[key] = sol
                    return np.inf
                # Newton from the outer approximation's weights, stopped as soon as it prunes
                start, prune = sol.weights, self.inc_value - self.tol()
            bound = max(bound, lower)
        return self._left(self.evaluate(key, start=start, prune_above=prune), bound)

    def _left(self, sol, bound: float) -> float:
        """``inf`` if ``sol`` settles its graph, else the graph's lower bound (``bound`` or the solve's own).

        An exact solve settles its graph when its own lower bound (below its value for a TCGMC
        Newton solve, :meth:`~base_station.fixed_graph.FixedGraphSolver._solve_newton`) is within
        the tolerance of its value or of the incumbent.
        """
        if sol.status == 'infeasible':
            return np.inf
        if sol.ok:
            if sol.lower >= min(sol.value, self.inc_value) - self.tol():
                return np.inf
            return max(bound, float(sol.lower))
        return max(bound, float(sol.lower))

    def offer(self, sol, chosen: tuple) -> None:
        """Incumbent update; ties (within ``rel_gap``) go to fewer edges that carry weight."""
        eff = tuple(c for c in chosen if sol.weights[self.cands[c]] > SUPPORT_TOL)
        v, tol = sol.value, self.tol()
        better = v < self.inc_value - tol
        tie = (not better and abs(v - self.inc_value) <= tol and self.inc_set is not None
               and len(eff) < len(self.inc_set))
        if self.inc_set is None or better or tie:
            self.inc_value, self.inc_set, self.inc_sol = v, eff, sol
            self.inc_time = time.perf_counter() - self.t0
            if self.oa and better:
                # The incumbent's tangent is close for most graphs: every later OA solve starts with it.
                self.base_cuts = self.base_cuts[:1] + self.base_cuts[1:][-(OA_BASE_CUTS - 2):] + \
                    [self.solver.add_cut(sol.weights)]

    def pool_bound(self, F: tuple, S: np.ndarray, rest: int) -> float:
        """Pool dual bound on "current + F + at most ``rest`` of S" (every pair's reduced cost <= 0 part)."""
        best = -np.inf
        Fp = self.ci[list(F)] if F else np.zeros((0, 2), np.int64)
        for sol in self.pool:
            base = float(sol.bound(Fp[None])[0])
            if rest > 0 and S.size:
                red = np.minimum(sol.red[self.ci[S, 0], self.ci[S, 1]], 0.0) * LINK_BOUND
                base += float(np.sort(red)[:rest].sum())
            best = max(best, base)
        return best

    def _run_pairs(self) -> tuple:
        """TCGMC, ``e = 2``: bound every single addition and every pair, settle those left.

        Pair relaxations of TCGMC are weak and dense, while bounds per graph are cheap: the pool's
        dual bounds and the current graph's probe bounds (which settle most pairs), then, per pair,
        the probe bounds of its two single additions' own solves (``docs/DECISIONS.md``).
        """
        m = self.m
        unresolved = np.inf
        status = 'optimal'
        left = []
        for c in np.argsort(self.lb1, kind='stable'):
            if self.lb1[c] >= self.inc_value - self.tol():
                continue
            if self.timed_out():
                status = 'time_limit'
                left.append(float(self.lb1[c]))
                continue
            unresolved = min(unresolved, self.resolve_graph((int(c),), float(self.lb1[c])))
        ia, ib = np.triu_indices(m, 1)
        sets = np.stack([self.ci[ia], self.ci[ib]], axis=1)  # (P, 2, 2)
        plb = np.full(ia.size, -np.inf)
        for sol in self.pool:
            plb = np.maximum(plb, sol.bound(sets))
        v0 = self.cache.get(())
        if v0 is not None and v0.ok and v0.mult is not None:
            open_ = np.flatnonzero(plb < self.inc_value - self.tol())
            for delta in (0.2,) + OA_PROBES:
                # in chunks: about 0.1 ms a pair, so the deadline is checked in between
                for chunk in np.array_split(open_, max(1, open_.size // 500)):
                    if self.timed_out():
                        break
                    plb[chunk] = np.maximum(plb[chunk], self.solver.probe_bounds_sets(v0, sets[chunk], delta))
                open_ = open_[plb[open_] < self.inc_value - self.tol()]
        for t in np.argsort(plb, kind='stable'):
            b = float(plb[t])
            if b >= self.inc_value - self.tol():
                continue
            if self.timed_out():
                status = 'time_limit'
                left.append(b)
                continue
            a, c = int(ia[t]), int(ib[t])
            for own, other in ((a, c), (c, a)):
                sol = self.cache.get((own,))
                if sol is not None and sol.ok and sol.mult is not None and b < self.inc_value - self.tol():
                    b = max(b, float(sol.bound(sets[t][None])[0]),
                            float(self.solver.probe_bounds(sol, self.ci[[other]], 0.2, fixed=self.ci[[own]])[0]))
            if b >= self.inc_value - self.tol():
                continue
            unresolved = min(unresolved, self.resolve_graph((a, c), b))
        global_bound = min([self.inc_value, unresolved] + left)
        if status == 'optimal' and np.isfinite(unresolved) and unresolved < self.inc_value - self.tol():
            status = 'time_limit' if self.hit_time_limit else f'numerical: {self.errors[0] if self.errors else "node failure"}'
        return global_bound, status

    def greedy_incumbent(self) -> None:
        """``e >= 2``: add the best single edge ``e`` times (each an exact ``e = 1`` subset search from
        the graph so far, within GREEDY_SHARE of the remaining time) and settle that set.

        The ``e = 1`` searches are fast (their bounds prune most candidates), while the pair
        relaxations of the main search are weak early on; a good incumbent first makes them prune.
        """
        adj = self.solver.adjacency.copy()
        stop = time.perf_counter() + GREEDY_SHARE * self.remaining()
        chosen: list = []
        for _ in range(self.e):
            cands = non_edges(adj)
            if not cands or time.perf_counter() >= stop:
                break
            sub = _SubsetSearch(self.factory(adj), cands, 1, self.rel_gap, stop, time.perf_counter(), self.degraded,
                                root_limited=True)
            sub.run()
            self.nodes += sub.nodes
            if sub.inc_sol is None or not sub.inc_set:
                break
            i, j = sub.cands[sub.inc_set[0]]
            chosen.append(self.cands.index((i, j)))
            adj[i, j] = adj[j, i] = True
        if chosen and not self.timed_out():
            self.resolve_graph(tuple(chosen), -np.inf)

    def fixed_bounds(self, F: tuple, S: np.ndarray) -> np.ndarray:
        """Bounds on "current + F + c" for every ``c`` in S: every pool solve's dual bound and, for
        TCGMC, the probe bounds of the graph "current + F"'s own solve."""
        Fp = self.ci[list(F)]
        pairs = np.concatenate([np.repeat(Fp[None], S.size, axis=0), self.ci[S][:, None, :]], axis=1)
        lb = np.full(S.size, -np.inf)
        for sol in self.pool:
            lb = np.maximum(lb, sol.bound(pairs))
        own = self.cache.get(tuple(sorted(F)))
        if self.oa and own is not None and own.ok and own.mult is not None:
            for delta in OA_PROBES + (0.2,):
                lb = np.maximum(lb, self.solver.probe_bounds(own, self.ci[S], delta, fixed=Fp))
        return lb

    def groups(self) -> list:
        """Root partition for ``e = 1``: the degraded robot's star, then the others by lower endpoint."""
        star = [k for k, (a, b) in enumerate(self.cands) if self.degraded in (a, b)]
        rest: dict = {}
        for k, (a, b) in enumerate(self.cands):
            if self.degraded not in (a, b):
                rest.setdefault(a, []).append(k)
        out = [star] if star else []
        return out + [rest[a] for a in sorted(rest)]

    def run(self) -> tuple:
        """Search; returns ``(bound, status)``."""
        e, m = self.e, self.m
        v0 = self.evaluate((), limited=self.root_limited)  # the current graph: an answer unless infeasible
        if self.oa and v0.ok:
            self.base_cuts.append(self.solver.add_cut(v0.weights))
            self.ref_weights = v0.weights
            self.probe(v0)
        elif self.oa:
            # no optimum of the current graph (e.g. an 'exact' margin it does not reach): a tangent is a
            # valid cut at any A with every Delta_rk > 0, e.g. the lazy Metropolis-Hastings weights
            lazy = 0.5 * (np.eye(self.solver.n) + metropolis_hastings(self.solver.adjacency))
            self.base_cuts.append(self.solver.add_cut(lazy))
        # Incumbent heuristic: the single additions the current graph's duals rate best.
        for c in np.argsort(self.lb1, kind='stable')[:SUBSET_HEURISTIC_K]:
            if self.timed_out() or self.lb1[c] >= self.inc_value - self.tol():
                break
            self.resolve_graph((int(c),), -np.inf)
        if e >= 2 and m and self.factory is not None:
            self.greedy_incumbent()
        if m == 0 or e == 0:
            if self.inc_sol is None:
                return -np.inf, self.errors[0] if self.errors else v0.status
            return self.inc_value, 'optimal'
        if self.oa and e == 2:
            return self._run_pairs()
        tick = itertools.count()
        if e == 1:
            # Groups in the order of their best pool bound (the current graph's duals): the
            # incumbent heuristic then looks where the duals say the gain is.
            heap = [(float(self.lb1[g].min()), next(tick), (), np.array(g, np.int64), 1) for g in self.groups()]
            heapq.heapify(heap)
        else:
            heap = [(-np.inf, next(tick), (), np.arange(m), e)]
        unresolved = np.inf
        status = 'optimal'
        while heap:
            bound, _, F, S, rest = heapq.heappop(heap)
            if bound >= self.inc_value - self.tol():
                continue
            if self.timed_out():
                heapq.heappush(heap, (bound, next(tick), F, S, rest))
                status = 'time_limit'
                break
            if rest == 1:
                lb = self.fixed_bounds(F, S) if F else self.lb1[S]
                S = S[lb < self.inc_value - self.tol()]
                # TCGMC settles single graphs cheaply (tangent cuts); its relaxations did not pay.
                if S.size <= SUBSET_LEAF or (self.oa and not F):
                    for c in S:
                        if self.timed_out():
                            status = 'time_limit'
                            unresolved = min(unresolved, bound)
                            break
                        unresolved = min(unresolved, self.resolve_graph(F + (int(c),), bound))
                    continue
            # e = 1: every candidate's best pool bound is kept in lb1 (stronger than one pool bound for S)
            bound = max(bound, float(self.lb1[S].min()) if rest == 1 and not F else self.pool_bound(F, S, rest))
            if bound >= self.inc_value - self.tol():
                continue
            if self.oa:
                bound, rel = self._kelley(tuple(self.cands[c] for c in F), tuple(self.cands[c] for c in S), rest,
                                          bound)
                if rel is None:
                    unresolved = min(unresolved, bound)
                    continue
            else:
                rel = self.solver.solve(tuple(self.cands[c] for c in F), tuple(self.cands[c] for c in S), rest,
                                        time_limit_s=self.remaining())
                self._record(rel)
            if not rel.ok:
                if 'MaxTime' in rel.status:
                    unresolved = min(unresolved, bound)
                elif rel.status != 'infeasible':
                    # The relaxation failed even after its retries: branch without it (the children
                    # keep this node's bound); the single graphs at the leaves are solved exactly.
                    if rest == 1:
                        for part in (S[:S.size // 2], S[S.size // 2:]):
                            if part.size:
                                heapq.heappush(heap, (bound, next(tick), F, part, 1))
                    else:
                        top = int(S[0])
                        unresolved = min(unresolved, self.resolve_graph(F + (top,), bound))
                        if S.size > 1:
                            heapq.heappush(heap, (bound, next(tick), F + (top,), S[1:], rest - 1))
                            heapq.heappush(heap, (bound, next(tick), F, S[1:], rest))
                continue
            bound = max(bound, rel.value)
            if bound >= self.inc_value - self.tol():
                continue
            order = np.argsort(-rel.x, kind='stable')
            top = int(S[order[0]])
            unresolved = min(unresolved, self.resolve_graph(F + (top,), bound))
            others = S[order[1:]]
            xo = rel.x[order[1:]]
            if rest == 1:
                # SOS1 split of the remaining candidates: the first half of the relaxed mass vs the rest
                if others.size == 0:
                    continue
                k = int(np.searchsorted(np.cumsum(xo), 0.5 * xo.sum())) + 1 if xo.sum() > 0 else others.size // 2
                k = min(max(k, 1), max(others.size - 1, 1))
                for part in (others[:k], others[k:]):
                    if part.size:
                        heapq.heappush(heap, (bound, next(tick), F, part, 1))
            else:
                heapq.heappush(heap, (bound, next(tick), F + (top,), others, rest - 1))
                heapq.heappush(heap, (bound, next(tick), F, others, rest))
        open_bound = min([h[0] for h in heap], default=np.inf)
        global_bound = min(open_bound, unresolved, self.inc_value)
        if status == 'optimal' and np.isfinite(unresolved) and unresolved < self.inc_value - self.tol():
            status = 'time_limit' if self.hit_time_limit else f'numerical: {self.errors[0] if self.errors else "node failure"}'
        return global_bound, status


def generate_configuration(variant: str, covariances: list, adjacency: np.ndarray, degraded: int,
                           params: ReconfigParams, current_weights: Optional[np.ndarray] = None,
                           time_limit_s: Optional[float] = None) -> ConfigResult:
    """Solve one configuration-generation MISDP to proven optimality (or to the time limit).

    Parameters
    ----------
    variant : str
        ``'rcgmc'``, ``'tcgmc'``, ``'rcamc'``, ``'tcamc'`` or ``'tcamc_paper'`` (see
        :mod:`base_station.objectives`).
    covariances : list of ndarray (alpha, 4, 4)
        Per robot, its ``alpha`` T-GC covariances (``alpha`` the smallest T-GC count of the team),
        heaviest first: only the first ``params.max_alpha`` are used.
    adjacency : ndarray of bool (n, n)
        Current graph ``A_u[f_p - 1]`` (must be connected; with ``edge_budget = 0`` the weights
        alone are optimised on it).
    degraded : int
        Index of the robot whose sensor degraded.
    params : ReconfigParams
        ``edge_budget`` ``e`` (0: the weights only), ``nu`` and ``nu_rule`` (the margin is
        :meth:`~base_station.params.ReconfigParams.margin` of ``adjacency``), ``eps_diag``,
        ``time_limit_s``, ``rel_gap``.
    current_weights : ndarray (n, n), optional
        Weights kept when ``alpha = 0`` (default: Metropolis-Hastings of ``adjacency``).
    time_limit_s : float, optional
        Overrides ``params.time_limit_s``.

    Returns
    -------
    ConfigResult
        When ``alpha = 0`` there is no T-GC information and every objective is constant: the
        current graph and weights are returned with status ``'no_tgcs'``. A failure or
        infeasibility (e.g. an ``'exact'`` margin no graph within the budget reaches) returns
        ``adjacency=None`` and a status saying why; it never raises for numerical reasons.
    """
    t0 = time.perf_counter()
    if variant not in VARIANTS:
        raise ValueError(f'variant: unknown {variant!r}, expected one of {VARIANTS}')
    adj = check_reconfiguration(adjacency, degraded)
    n = adj.shape[0]
    covs = stack_covariances(covariances, n)
    # ReconfigParams.max_alpha: keep each robot's first (heaviest) T-GCs.
    covs = covs[:, :int(params.max_alpha)]
    if covs.shape[1] == 0 or n == 1:
        w = metropolis_hastings(adj) if current_weights is None else np.asarray(current_weights, float)
        return ConfigResult(adj.copy(), w, 0.0, 0.0, 0.0, 0, time.perf_counter() - t0,
                            'no_tgcs' if covs.shape[1] == 0 else 'optimal')
    nu = params.margin(adj)
    limit = params.time_limit_s if time_limit_s is None else float(time_limit_s)
    # a TCGMC Newton solve counts as exact within half the search's gap (0: Schur-complement SDPs only)
    newton_gap = min(NEWTON_GAP, 0.5 * params.rel_gap) if params.rel_gap >= 2e-9 else 0.0
    try:
        solver = FixedGraphSolver(variant, covs, adj, int(degraded), nu, params.eps_diag, newton_gap,
                                  fallback=DenseGraphModel)
        candidates = non_edges(adj) if int(params.edge_budget) > 0 else []

        def make_solver(graph: np.ndarray) -> FixedGraphSolver:
            return FixedGraphSolver(variant, covs, graph, int(degraded), nu, params.eps_diag, newton_gap,
                                    fallback=DenseGraphModel)

        S = _SubsetSearch(solver, candidates, int(params.edge_budget), params.rel_gap, t0 + limit, t0,
                          int(degraded), make_solver)
        bound, status = S.run()
    except (ArithmeticError, np.linalg.LinAlgError, MemoryError) as exc:  # never crash the caller
        return ConfigResult(None, None, np.inf, -np.inf, np.inf, 0, time.perf_counter() - t0,
                            f'solver_error: {type(exc).__name__}: {exc}'[:300])
    solve_s = time.perf_counter() - t0
    if S.inc_sol is None:
        # nothing found: say why (the search's own status is about an incumbent's gap)
        if status.startswith(('solver_error', 'infeasible')):
            st = status
        elif S.hit_time_limit or status == 'time_limit':
            st = 'solver_error: time_limit'
        elif S.errors:
            st = S.errors[0] if S.errors[0].startswith('solver_error') else f'solver_error: {S.errors[0]}'
        else:
            st = 'infeasible'   # every solve ended infeasible
        return ConfigResult(None, None, np.inf, bound, np.inf, S.nodes, solve_s, st, inaccurate=S.inaccurate,
                            retried=S.retried, failed=S.failed, nu=nu)
    new_adj = adj.copy()
    added = []
    for c in S.inc_set:
        i, j = S.cands[c]
        new_adj[i, j] = new_adj[j, i] = True
        added.append([i, j])
    weights = clean_weights(S.inc_sol.weights, new_adj)
    obj = objective_value(variant, weights, covs, int(degraded))
    # an exact incumbent's own lower bound (a Newton solve's certificate) bounds the optimum too
    bound = min(bound, obj, float(S.inc_sol.lower) if S.inc_sol.exact else obj)
    gap = _gap(obj, bound)
    return ConfigResult(new_adj, weights, obj, bound, gap, S.nodes, solve_s, status, sorted(added), S.inc_time,
                        S.inaccurate, S.retried, S.failed, nu=nu)


__all__ = ['ConfigResult', 'generate_configuration', 'PROVEN_GAP']
