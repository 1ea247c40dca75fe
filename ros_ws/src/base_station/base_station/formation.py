r"""Formation synthesis: robot positions that embed a communication graph (no ROS).

Paper Sec. Formation Synthesis, problem ``eqn: obj-coverage`` .. ``eqn: teamdist2target``:

.. math::
    \max_X \; \pi \sum_i \Big(d_{sen}^2 - \sum_{j \ne i} \tfrac12 \max(0, 2 d_{sen} - \|X_i - X_j\|)^2\Big)

subject to ``d_s <= ||X_i - X_j|| <= d_mc`` on edges, ``||X_i - X_j|| >= d_s`` for every pair,
``B_min <= X_i <= B_max`` and ``||mean_i X_i[:2] - X_target|| <= E``. The ``max(0, .)`` is
our correction (the paper's formula also penalises pairs that do not overlap).

Method: a greedy BFS embedding at distance ``d_mc`` (or the current positions as a warm start),
seeded simulated annealing with single-robot moves and incremental energy updates, then an
SLSQP polish with analytic gradients. Necessary conditions are checked first, so that some
infeasible requests are reported with a proof instead of only "not found".

Choices where the paper is loose:

* ``eqn: teamdist2target``: the prose asks every robot to stay within ``E`` of the target, the
  equation bounds the team's mean position; the equation is followed, on the ground plane
  (x, y), because the target centroid is a ground position and robots fly at altitude.
* A formation counts as feasible when no constraint is violated by more than
  ``FEASIBILITY_TOL`` [m]; the polish keeps a ``1e-7 d_mc`` margin so that it lands inside.
* With ``initial``, coverage stays the objective; moving less only breaks near-ties (see
  ``FormationParams.warm_start_tolerance``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from base_station.formation_objective import constraint_violations, coverage_objective
from base_station.formation_search import FormationProblem, anneal, constructive_layout, polish, shift_into_reach
from base_station.params import FormationParams

#: A formation is feasible when its largest constraint violation is at most this [m].
FEASIBILITY_TOL = 1e-6


@dataclass(frozen=True)
class FormationResult:
    """Outcome of :func:`synthesize_formation`.

    Attributes
    ----------
    positions : ndarray, shape (n, 3)
        Robot positions [m; world frame].
    objective : float
        Coverage objective (to maximise) of ``positions`` [m^2], our corrected
        ``eqn: obj-coverage``.
    max_violation : float
        Largest constraint violation [m]; at most ``FEASIBILITY_TOL`` when feasible.
    feasible : bool
        Every constraint holds on ``positions`` (to ``FEASIBILITY_TOL``).
    message : str
        What happened; for an infeasible request, why.
    solve_s : float
        Wall time of the synthesis [s].
    """

    positions: np.ndarray
    objective: float
    max_violation: float
    feasible: bool
    message: str
    solve_s: float


def _validate(adjacency: np.ndarray, target_centroid: np.ndarray, initial: Optional[np.ndarray]):
    adj = np.asarray(adjacency)
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1] or adj.shape[0] < 1:
        raise ValueError(f'adjacency: expected a non-empty square matrix, got shape {adj.shape}')
    if adj.dtype != bool:
        if not np.issubdtype(adj.dtype, np.number) or not np.all((adj == 0) | (adj == 1)):
            raise ValueError(f'adjacency: expected booleans (or 0/1), got dtype {adj.dtype}')
        adj = adj.astype(bool)
    if adj.diagonal().any():
        raise ValueError(f'adjacency: diagonal must be zero, got True at {np.flatnonzero(adj.diagonal()).tolist()}')
    if not np.array_equal(adj, adj.T):
        i, j = np.argwhere(adj != adj.T)[0]
        raise ValueError(f'adjacency: not symmetric, entry ({i}, {j}) differs from ({j}, {i})')
    tgt = np.asarray(target_centroid, dtype=float)
    if tgt.shape != (2,) or not np.all(np.isfinite(tgt)):
        raise ValueError(f'target_centroid: expected 2 finite numbers (x, y) [m], got {target_centroid!r}')
    X0 = None
    if initial is not None:
        X0 = np.asarray(initial, dtype=float)
        if X0.shape != (adj.shape[0], 3) or not np.all(np.isfinite(X0)):
            raise ValueError(f'initial: expected finite positions of shape ({adj.shape[0]}, 3), '
                             f'got shape {np.shape(initial)}')
    return adj, tgt, X0


def infeasibility_reasons(adjacency: np.ndarray, target_centroid: np.ndarray, params: FormationParams) -> List[str]:
    r"""Necessary conditions of feasibility that fail (an empty list proves nothing).

    1. Centroid (``eqn: teamdist2target``): the team centroid lies in the box, so the target must
       be within ``E`` of the box's ground rectangle.
    2. Box (``eqn: con-box``, ``eqn: con-nonneighbor``): balls of radius ``d_s/2`` around the robots
       are disjoint and lie in the box grown by ``d_s/2``: ``n (pi/6) d_s^3 <= prod(B_max - B_min + d_s)``;
       and two robots need a box diagonal of at least ``d_s``.
    3. Degree (``eqn: con-collision``): the ``k`` neighbours of a robot lie in the shell
       ``d_s <= r <= d_mc`` around it, pairwise ``d_s`` apart. Seen from the centre, two of them are
       at least the angle ``theta`` apart with ``cos theta = max(d_mc / (2 d_s), 1 - d_s^2 / (2 d_mc^2))``
       (maximum of the law-of-cosines bound over the shell), so disjoint spherical caps of
       half-angle ``theta/2`` give ``k <= 2 / (1 - cos(theta/2))``; and by volume
       ``k (d_s/2)^3 <= (d_mc + d_s/2)^3 - (d_s/2)^3``.
    """
    p = params
    n = adjacency.shape[0]
    lo, hi = np.asarray(p.box_min, float), np.asarray(p.box_max, float)
    reasons = []
    gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo[:2] - target_centroid, target_centroid - hi[:2])))
    if gap > p.team_target_distance:
        reasons.append(f'target centroid {target_centroid.tolist()} is {gap:.3g} m from the box, more than '
                       f'E = {p.team_target_distance:.3g} m: no team centroid can reach it')
    if n >= 2:
        ext = hi - lo
        if np.linalg.norm(ext) < p.d_safe:
            reasons.append(f'box diagonal {np.linalg.norm(ext):.3g} m is shorter than d_s = {p.d_safe:.3g} m')
        elif n * np.pi / 6.0 * p.d_safe ** 3 > np.prod(ext + p.d_safe):
            reasons.append(f'box {ext.tolist()} m cannot hold {n} robots at spacing d_s = {p.d_safe:.3g} m')
    degree = adjacency.sum(axis=1)
    k_max = int(degree.max(initial=0))
    if k_max > 0:
        cos_t = max(p.d_comm / (2.0 * p.d_safe), 1.0 - p.d_safe ** 2 / (2.0 * p.d_comm ** 2))
        bounds = [((p.d_comm + p.d_safe / 2) ** 3 - (p.d_safe / 2) ** 3) / (p.d_safe / 2) ** 3]
        if cos_t < 1.0:
            bounds.append(2.0 / (1.0 - np.cos(0.5 * np.arccos(cos_t))))
        k_bound = min(bounds)
        if k_max > k_bound:
            reasons.append(f'robot {int(np.argmax(degree))} has {k_max} neighbours, but at most {int(k_bound)} fit '
                           f'within d_mc = {p.d_comm:.3g} m at spacing d_s = {p.d_safe:.3g} m')
    return reasons


def _schedule(params: FormationParams, warm: bool):
    """(t_start, t_end, step_start, step_end) of the annealing [m^2, m^2, m, m]."""
    scale = max(2.0 * params.d_sen, params.d_safe) ** 2
    if warm:
        return 1e-4 * scale, 1e-7 * scale, 0.05 * params.d_comm, 1e-3 * params.d_comm
    return 0.1 * scale, 1e-6 * scale, 0.5 * params.d_comm, 1e-3 * params.d_comm


#: Warm-start anchor weight ``mu`` [1]: moving a robot 5 m costs 2.5 m^2 of energy, far below
#: the gain of any real improvement (one pair's overlap changes by up to 60 m^2 per metre), and
#: at the end temperature the robots' drift along flat directions is about sqrt(T / mu) < 0.1 m.
WARM_ANCHOR_WEIGHT = 0.1


def _choose(runs: list, warm_tolerance: float) -> tuple:
    """Best run: feasible first, then the largest objective; a feasible warm start wins while its
    objective is within ``warm_tolerance`` (relative) of the best. Infeasible: least violation."""
    feasible = [r for r in runs if r[1] <= FEASIBILITY_TOL]
    if not feasible:
        return min(runs, key=lambda r: r[1])
    best = max(feasible, key=lambda r: r[2])
    for r in feasible:
        if r[3] and r[2] >= best[2] - warm_tolerance * abs(best[2]):
            return r
    return best


def synthesize_formation(adjacency: np.ndarray, target_centroid: np.ndarray, params: FormationParams,
                         rng: np.random.Generator, initial: Optional[np.ndarray] = None) -> FormationResult:
    r"""Robot positions realising ``adjacency`` with the largest coverage (``eqn: obj-coverage``).

    Maximises our corrected coverage
    ``pi * sum_i (d_sen^2 - sum_{j != i} max(0, 2 d_sen - ||X_i - X_j||)^2 / 2)`` subject to
    ``eqn: con-collision`` (``d_s <= ||X_i - X_j|| <= d_mc`` on edges), ``eqn: con-nonneighbor``
    (``||X_i - X_j|| >= d_s`` for all pairs), ``eqn: con-box`` and ``eqn: teamdist2target``
    (ground-plane team centroid within ``E`` of ``target_centroid``).

    Parameters
    ----------
    adjacency : ndarray of bool, shape (n, n)
        Communication graph (symmetric, zero diagonal; 0/1 numbers are accepted).
    target_centroid : ndarray, shape (2,)
        ``X_target`` (x, y) [m]: centroid of the degraded robot's T-GCs.
    params : FormationParams
        Distances, box, ``E`` and search settings.
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same result.
    initial : ndarray, shape (n, 3), optional
        Current positions [m]: one search starts there, rigidly shifted the least that brings
        the centroid within reach (cooler annealing with a weak pull to those positions, so
        robots move less), and at least one from the constructive
        layout; the warm result is kept unless the best other is feasible and better by more
        than ``params.warm_start_tolerance`` (relative objective).

    Returns
    -------
    FormationResult
        ``feasible`` is True exactly when ``max_violation <= FEASIBILITY_TOL``; otherwise
        ``message`` says why (a failed necessary condition, or no feasible formation found)
        and ``positions`` is the least-violating formation found.

    Raises
    ------
    ValueError
        On malformed ``adjacency``, ``target_centroid`` or ``initial`` (the message names it).
    """
    t0 = time.perf_counter()
    adj, tgt, X0 = _validate(adjacency, target_centroid, initial)
    n = adj.shape[0]
    prob = FormationProblem(adj, tgt, params)
    reasons = infeasibility_reasons(adj, tgt, params)
    moves = min(int(params.anneal_iterations), int(params.anneal_moves_per_robot) * n)
    attempts = 1 if reasons else 1 + int(params.restarts)
    if X0 is not None and not reasons:
        attempts += 1  # the warm start is compared with at least one cold start
    runs = []  # (positions, violation, objective, warm)
    for attempt in range(attempts):
        warm = X0 is not None and attempt == 0
        start = shift_into_reach(prob, X0) if warm else constructive_layout(prob, rng)
        X = anneal(prob, start, rng, moves, *_schedule(params, warm), int(params.anneal_candidates),
                   anchor=start if warm else None, anchor_weight=WARM_ANCHOR_WEIGHT)
        X = polish(prob, X, params.polish_max_iter, FEASIBILITY_TOL)
        viol = max(constraint_violations(X, adj, tgt, params).values())
        runs.append((X, viol, coverage_objective(X, params.d_sen), warm))
        if any(r[1] <= FEASIBILITY_TOL for r in runs) and (X0 is None or attempt >= 1):
            break
        if time.perf_counter() - t0 > params.time_limit_s:
            break
    X, viol, obj, warm = _choose(runs, params.warm_start_tolerance)
    feasible = viol <= FEASIBILITY_TOL
    if feasible:
        message = (f'feasible formation found ({"warm start" if warm else "cold start"}, '
                   f'{len(runs)} attempt{"s" if len(runs) > 1 else ""})')
    elif reasons:
        message = 'infeasible request: ' + '; '.join(reasons)
    else:
        fam = constraint_violations(X, adj, tgt, params)
        worst = max(fam, key=fam.get)
        message = (f'no feasible formation found in {len(runs)} attempts; largest violation {viol:.3g} m '
                   f'({worst} constraint)')
    return FormationResult(positions=X, objective=obj, max_violation=viol, feasible=feasible,
                           message=message, solve_s=time.perf_counter() - t0)
