"""The base station's brain without ROS: detect a degradation, reconfigure, synthesise a formation.

Behaviour
---------
* A robot's sensor *degraded* at step ``k`` when its ``trace(R)`` report exceeds its previous one
  (paper Sec. Tracking under Sensor Quality Deterioration). The first report of a robot only sets
  its reference.
* On a degradation ``observe`` calls the strategy's entry of
  :data:`base_station.strategies.STRATEGIES` with the degraded robot, the current configuration,
  the T-GC covariances and the sensor traces.
* Several robots degrading at the same step: the *worst* one (largest ratio of new to old
  ``trace(R)``, lowest index on ties) is handled; the others are listed in the record
  (``also_degraded``). One reconfiguration per step keeps the edge budget ``e`` per decision.
* Every robot contributes its ``alpha`` heaviest T-GC covariances. By default
  (``reconfig.short_tgcs = 'prior'``) ``alpha`` is the largest T-GC count of the team, capped
  by ``max_alpha``, and a robot with fewer pads its list with the prior covariance
  (``reconfig.prior_covariance``); the record's ``padded`` counts them per robot. With the
  paper's rule (``'drop'``) ``alpha`` is the smallest count. With ``alpha = 0`` (nobody has a
  T-GC, or with ``'drop'`` one robot has none) the MISDP strategies have nothing to optimise
  and the configuration stays as it is (status ``'no_tgcs'``); the baselines do not need T-GCs.
* The formation's target centroid ``X_target`` (``eqn: teamdist2target``) is the mean ``(x, y)``
  of the degraded robot's T-GC means that lie in the robots' ground box (``FormationParams``
  ``box_min[:2]`` .. ``box_max[:2]``, ``eqn: con-box``): a mean outside it stands for a target
  the team cannot follow, and the mean of points in the box is in the box, so within ``E`` of a
  team centroid the box allows. With no T-GC mean in the box (or no T-GC), the team's current
  ground centroid, clipped to the box (the team stays where it is on average). The record gives
  ``target_centroid``, ``target_source`` (``'tgcs'`` or ``'team'``) and ``tgcs_outside_box``.
* A new configuration is flown only with a feasible formation. When the strategy's
  configuration has none (``FormationResult.feasible`` False, or the synthesis raised), the
  configuration in force stays, with its waypoints (``record['status']`` is
  ``'formation_infeasible'``, ``solver_status`` keeps the strategy's status, ``rejected`` gives
  the rejected configuration's edges and formation outcome). After a loss the fallback is the
  reconnected graph, which is flown even when its own formation is infeasible (the previous
  graph still links the lost robots); its record then has ``formation_feasible`` False.
* Whenever the previous configuration stays in force (strategy ``'none'``, ``alpha = 0``, a
  solver failure or an infeasible MISDP) ``observe`` still returns a :class:`Decision` whose
  ``configuration`` *is* the previous one (same epoch and start step) and whose ``waypoints`` are
  the last ones issued, with ``record['status']`` saying why. Consumers can compare epochs.
* ``record['proven']`` is True when an MISDP decision's gap is at most
  :data:`~base_station.branch_and_bound.PROVEN_GAP` (1e-6), False when the search ended above it
  (time limit, or solves that failed after their retries and whose bounds did not close the gap:
  the configuration is then the best found, and the run's printed summary says "not proven"),
  None for the baselines. ``retried_solves`` and ``failed_solves`` count such solves.
* **A lost robot** (``observe(..., lost=...)``, our extension of the paper; docs/DECISIONS.md).
  At the step a robot is first listed as lost the station decides even without a degradation:
  it takes the graph in force without the lost robots; if that graph is disconnected it adds
  the fewest edges that reconnect it (one per extra component, the closest pairs of robots by
  current position, :func:`~base_station.graphs.reconnecting_edges`; ``record['reconnected']``),
  with Metropolis-Hastings weights; then it runs the strategy on that graph over the remaining
  robots, with its edge budget (the reconnecting edges do not count against it). The strategy
  works for the degraded robot of the step, or, on a loss alone, for the remaining robot with
  the largest ``trace(R)`` (lowest index on ties). A strategy that gives nothing (``'none'``, a
  solver fault, ``alpha = 0``) leaves the reconnected graph (``record['adopted']``:
  ``'strategy'``, ``'reconnected'`` or ``'previous'``). In every configuration from then on a
  lost robot has no edge and ``A_ll = 1``; later decisions solve over the remaining robots only
  (``record['team']``; ``covariances`` and ``padded`` are listed in that order). The formation
  places the remaining robots; a lost robot's waypoint is its current position. Without a
  degradation the formation's target centroid is the remaining robots' ground centroid.
* **A configuration at the connectivity margin.** Every new configuration's record gives
  ``consensus_gap`` (:func:`~base_station.graphs.consensus_gap` of the team's weights) and the
  ``connectivity_margin`` ``nu`` it is bounded by (:meth:`ReconfigParams.margin` of the graph in
  force); ``near_isolating`` is True when the gap is within :data:`NEAR_MARGIN` times ``nu``.
  Such a graph is adopted (it is the MISDP's optimum), but a robot then hangs on by a weight of
  about ``nu`` and barely takes part in consensus. ``disconnected`` is True when the gap is
  below :data:`DISCONNECTED_GAP` or the support of ``A`` is not connected: only a margin of 0
  (the paper-literal arms) allows it, and the configuration is flown all the same (its graph
  ``Pi`` is connected; a robot whose weights are 0 fuses nothing).
* **The strategy's settings.** ``reconfig`` with the strategy's ``overrides``
  (:data:`~base_station.strategies.STRATEGIES`) is what every decision uses, ``alpha`` included.
  An MISDP decision's ``proves`` says what ``proven`` certifies (the configuration, the graph
  alone or the weights alone, :class:`~base_station.branch_and_bound.ConfigResult`), and the
  strategy's own numbers (e.g. the relaxation's bound) are merged into the record.
* Deterministic for a seed: the random baseline and the formation search use generators spawned
  from ``numpy.random.SeedSequence(seed)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from mtt_msgs_py.types import Configuration, Estimate, Waypoints

from .branch_and_bound import ConfigResult
from .graphs import (consensus_gap, edge_changes, is_connected, line_graph, metropolis_hastings, reconnecting_edges, support,
                     with_edges)
from .params import FormationParams, ReconfigParams
from .strategies import STRATEGIES, Problem, variant_for

#: A consensus gap below this, or a support of ``A`` that is not connected, is a disconnected
#: configuration (``record['disconnected']``; the paper-literal ``nu = 0`` allows it).
DISCONNECTED_GAP = 1e-9
#: A consensus gap at most this many times ``nu`` counts as the connectivity constraint binding
#: (solver tolerances put a binding gap within 1e-6 of ``nu``; 5 % leaves room for rounding of weights).
NEAR_MARGIN = 1.05


def _num(v: float) -> Optional[float]:
    v = float(v)
    return v if np.isfinite(v) else None


@dataclass(frozen=True)
class Decision:
    """A reconfiguration: the configuration and waypoints to apply from ``configuration.start_step``."""

    configuration: Configuration
    waypoints: Waypoints
    record: dict


class BaseStation:
    """Watches sensor-quality reports and reconfigures the team (see module docstring).

    Parameters
    ----------
    n : int
        Team size.
    reconfig, formation : ReconfigParams, FormationParams
        Solver and formation settings. ``self.reconfig`` is ``reconfig`` with the strategy's
        :attr:`~base_station.strategies.Strategy.overrides` applied: what every decision uses.
    strategy : str
        A name of :data:`base_station.strategies.STRATEGIES` (``'tc'``, ``'rc'``, ``'greedy'``,
        ``'random'``, ``'none'``): what ``observe`` does on a degradation.
    fusion : str
        A name of :data:`tracker_node.fusion_rules.RULES` (its model selects the MISDP variant
        of an MISDP strategy).
    seed : int
        Seed of every random choice.
    initial_positions : ndarray, shape (n, 3)
        Robot positions at the start [m]; the initial waypoints.
    """

    def __init__(self, n: int, reconfig: ReconfigParams, formation: FormationParams, strategy: str, fusion: str,
                 seed: int, initial_positions: np.ndarray) -> None:
        if int(n) < 1:
            raise ValueError(f'n: must be >= 1, got {n!r}')
        self.n = int(n)
        self.variant = variant_for(strategy, fusion)
        self.strategy, self.fusion = strategy, fusion
        self.reconfig, self.formation = STRATEGIES[strategy].params(reconfig), formation
        # loaded with the station, not in its first decision: the compiled kernels take about 1.7 s to load
        from . import formation as _formation  # noqa: F401
        pos = np.asarray(initial_positions, float)
        if pos.shape != (self.n, 3) or not np.all(np.isfinite(pos)):
            raise ValueError(f'initial_positions: expected finite shape ({self.n}, 3), got {pos.shape}')
        ss = np.random.SeedSequence(int(seed))
        rand_ss, form_ss = ss.spawn(2)
        self._rng_random = np.random.default_rng(rand_ss)
        self._rng_formation = np.random.default_rng(form_ss)
        adj = line_graph(self.n)
        self._config = Configuration(0, 0, adj, metropolis_hastings(adj))
        self._waypoints = Waypoints(0, pos.copy())
        self._trace: dict = {}
        self._lost: set = set()

    @property
    def configuration(self) -> Configuration:
        """The configuration currently in force."""
        return self._config

    @property
    def lost(self) -> list:
        """The robots lost so far, ascending."""
        return sorted(self._lost)

    def resume(self, configuration: Configuration) -> None:
        """Continue from ``configuration``, the one in force, as a restarted station does.

        Its robots without an edge are taken as lost (a configuration gives a lost robot no
        edge); the waypoints keep their positions under its epoch. The next decision gets epoch
        ``configuration.epoch + 1``. Sensor traces start anew, so the first reports after a
        restart are no degradation.
        """
        if configuration.adjacency.shape != (self.n, self.n):
            raise ValueError(f'configuration: expected a team of {self.n}, got shape {configuration.adjacency.shape}')
        self._config = configuration
        self._waypoints = Waypoints(configuration.epoch, self._waypoints.positions)
        if self.n > 1:
            self._lost = {i for i in range(self.n) if not configuration.adjacency[i].any()}

    def _degraded(self, qualities: list) -> tuple:
        rises = []
        for q in sorted(qualities, key=lambda q: q.robot):
            if not 0 <= q.robot < self.n:
                raise ValueError(f'qualities: robot index {q.robot!r} outside [0, {self.n})')
            if q.robot in self._lost:
                continue
            prev = self._trace.get(q.robot)
            if prev is not None and q.trace_r > prev:
                rises.append((q.trace_r / prev, q.robot))
            self._trace[q.robot] = float(q.trace_r)
        if not rises:
            return None, []
        worst = max(rises, key=lambda r: (r[0], -r[1]))[1]
        return worst, [r for _, r in rises if r != worst]

    def _heaviest_covs(self, est: Estimate, alpha: int) -> np.ndarray:
        """The ``alpha`` heaviest T-GC covariances of ``est``, padded with the prior covariance."""
        order = np.argsort(-est.tgcs.weights, kind='stable')[:alpha]
        covs = est.tgcs.covs[order]
        short = alpha - covs.shape[0]
        if short > 0:
            covs = np.concatenate([covs, np.repeat(self.reconfig.prior_covariance[None], short, axis=0)])
        return covs

    def _embed(self, team: list, adjacency: np.ndarray, weights: np.ndarray) -> tuple:
        """``(n, n)`` adjacency and weights from the team's: a lost robot has no edge and ``A_ii = 1``."""
        idx = np.ix_(team, team)
        adj, w = np.zeros((self.n, self.n), bool), np.eye(self.n)
        adj[idx], w[idx] = adjacency, weights
        return adj, w

    def _new_losses(self, lost) -> list:
        robots = sorted({int(r) for r in lost})
        bad = [r for r in robots if not 0 <= r < self.n]
        if bad:
            raise ValueError(f'lost: robot index {bad[0]!r} outside [0, {self.n})')
        if len(robots) >= self.n:
            raise ValueError(f'lost: every robot of the team is lost ({robots}); one must stay')
        return [r for r in robots if r not in self._lost]

    def _target_centroid(self, est: Optional[Estimate], team_positions: np.ndarray) -> tuple:
        """``X_target`` of ``eqn: teamdist2target``, its source and the T-GC means left out (module docstring).

        Returns ``(centroid (2,) [m], 'tgcs' or 'team', number of T-GC means outside the box)``.
        """
        lo = np.asarray(self.formation.box_min, float)[:2]
        hi = np.asarray(self.formation.box_max, float)[:2]
        outside = 0
        if est is not None and len(est.tgcs):
            xy = est.tgcs.means[:, :2]
            inside = np.all((xy >= lo) & (xy <= hi), axis=1)
            outside = int(np.count_nonzero(~inside))
            if inside.any():
                return xy[inside].mean(axis=0), 'tgcs', outside
        return np.clip(team_positions[:, :2].mean(axis=0), lo, hi), 'team', outside

    def _formation(self, adjacency: np.ndarray, centroid: np.ndarray, pos: np.ndarray, team: list,
                   epoch: int) -> tuple:
        """Waypoints realising ``adjacency`` over ``team`` (None if the synthesis raised) and the record's formation keys.

        The lost robots' waypoints are their current positions.
        """
        from .formation import synthesize_formation  # loaded by __init__
        try:
            fres = synthesize_formation(adjacency, centroid, self.formation, self._rng_formation, initial=pos[team])
        except Exception as exc:  # a synthesis fault is reported as no formation, never raised into the station
            return None, {'formation_violation': None, 'formation_feasible': False,
                          'formation_message': f'formation_error: {type(exc).__name__}: {exc}'[:300]}
        positions_out = pos.copy()
        positions_out[team] = fres.positions
        return Waypoints(epoch, positions_out), {
            'formation_violation': _num(fres.max_violation), 'formation_feasible': bool(fres.feasible),
            'formation_objective': _num(fres.objective), 'formation_s': float(fres.solve_s),
            'formation_message': fres.message}

    def observe(self, step: int, qualities: list, estimates: list, positions: np.ndarray,
                lost: Sequence[int] = ()) -> Optional[Decision]:
        """Process step ``step``'s reports; a :class:`Decision` when a sensor degraded or a robot was lost, else None.

        ``qualities`` are :class:`SensorQuality` reports, ``estimates`` one :class:`Estimate` per
        remaining robot (any order; entries of lost robots are ignored), ``positions`` the
        robots' current positions (n, 3) [m], ``lost`` every robot lost at or before ``step``.
        """
        new_losses = self._new_losses(lost)
        self._lost.update(new_losses)
        degraded, others = self._degraded(qualities)
        if degraded is None and not new_losses:
            return None
        pos = np.asarray(positions, float)
        if pos.shape != (self.n, 3):
            raise ValueError(f'positions: expected shape ({self.n}, 3), got {pos.shape}')
        team = [i for i in range(self.n) if i not in self._lost]
        by_robot = {e.robot: e for e in estimates if e.robot not in self._lost}
        if set(by_robot) != set(team):
            raise ValueError(f'estimates: need one per remaining robot {team}, got robots {sorted(by_robot)}')
        prev = self._config
        idx = np.ix_(team, team)
        base_adj, base_w = prev.adjacency[idx], prev.weights[idx]
        reconnect: list = []
        if new_losses:
            # the graph without the lost robots, made connected by the fewest edges (graphs.reconnecting_edges)
            reconnect = reconnecting_edges(prev.adjacency, team, pos)
            local = {r: a for a, r in enumerate(team)}
            base_adj = with_edges(base_adj, [(local[i], local[j]) for i, j in reconnect])
            base_w = metropolis_hastings(base_adj)
        # the robot the strategy works for: the degraded one, else (a loss alone) the worst sensor left
        traces = np.array([self._trace.get(i, np.inf) for i in team])
        focus = degraded if degraded is not None else team[int(np.argmax(np.where(np.isfinite(traces), traces,
                                                                                      -np.inf)))]
        # ReconfigParams.max_alpha caps the heaviest T-GCs per robot (see its docstring for why weight).
        counts = [len(by_robot[i].tgcs) for i in team]
        pick = max if self.reconfig.short_tgcs == 'prior' else min
        alpha = min(pick(counts), int(self.reconfig.max_alpha))
        covs = [self._heaviest_covs(by_robot[i], alpha) for i in team]
        record = {'step': int(step), 'robot': int(focus), 'also_degraded': [int(r) for r in others],
                  'degraded': degraded is not None, 'lost': new_losses, 'team': team,
                  'reconnected': reconnect, 'variant': self.variant, 'alpha': int(alpha),
                  'padded': [max(alpha - c, 0) for c in counts],
                  'covariances': [c.tolist() for c in covs],
                  'previous_adjacency': prev.adjacency.astype(int).tolist(),
                  'previous_epoch': int(prev.epoch)}
        spec = STRATEGIES[self.strategy]
        result: ConfigResult = spec.decide(Problem(self.variant, covs, base_adj, base_w, team.index(focus),
                                                   traces, self.reconfig, self._rng_random))
        record.update({'objective': _num(result.objective), 'bound': _num(result.bound), 'gap': _num(result.gap),
                       'nodes': int(result.nodes), 'solve_s': float(result.solve_s), 'status': result.status,
                       'incumbent_s': float(result.heuristic_s), 'inaccurate_solves': int(result.inaccurate),
                       # an MISDP decision is proven when its gap is at most PROVEN_GAP; baselines optimise nothing
                       'proven': result.proven if spec.misdp is not None or spec.optimises else None,
                       'proves': result.proves if spec.misdp is not None or spec.optimises else None,
                       'retried_solves': int(result.retried), 'failed_solves': int(result.failed),
                       **result.details})
        # a strategy that finds nothing keeps the configuration in force, after a loss the reconnected one
        fallback = 'reconnected' if new_losses else 'previous'
        adopted = 'strategy'
        if result.adjacency is None or result.status in ('unchanged', 'no_tgcs'):
            adopted = fallback
        new_adj, new_w = (result.adjacency, result.weights) if adopted == 'strategy' else (base_adj, base_w)
        new = None
        if adopted == 'strategy':
            full_adj, full_w = self._embed(team, new_adj, new_w)
            if np.array_equal(full_adj, prev.adjacency) and np.allclose(full_w, prev.weights, rtol=0.0, atol=1e-12):
                # e.g. greedy for a robot that is linked to everyone: nothing to change, no new epoch
                adopted = 'previous'
                record['unchanged'] = True
            else:
                try:
                    new = Configuration(prev.epoch + 1, int(step) + 1, full_adj, full_w)
                except ValueError as exc:  # never adopt an invalid configuration
                    adopted, (new_adj, new_w) = fallback, (base_adj, base_w)
                    record['status'] = f'invalid_configuration: {exc}'
        if adopted == 'strategy' or adopted == 'reconnected':
            centroid, source, outside = self._target_centroid(by_robot[degraded] if degraded is not None else None,
                                                              pos[team])
            record.update({'target_centroid': centroid.tolist(), 'target_source': source,
                           'tgcs_outside_box': outside})
        if adopted == 'strategy':
            waypoints, form = self._formation(new_adj, centroid, pos, team, new.epoch)
            if not form['formation_feasible']:
                # not flown: the robots could not realise this graph (module docstring)
                added, removed = edge_changes(prev.adjacency, new.adjacency)
                record.update({'status': 'formation_infeasible', 'solver_status': result.status,
                               'rejected': {'added': added, 'removed': removed, **form}})
                adopted, (new_adj, new_w) = fallback, (base_adj, base_w)
        if adopted == 'reconnected':
            new = Configuration(prev.epoch + 1, int(step) + 1, *self._embed(team, base_adj, base_w))
            waypoints, form = self._formation(base_adj, centroid, pos, team, new.epoch)
        record['adopted'] = adopted
        if adopted == 'previous':
            record.update({'added': [], 'removed': [], 'weights': prev.weights.tolist(),
                           'formation_violation': None, 'epoch': int(prev.epoch),
                           'edge_density': prev.edge_density})
            return Decision(prev, self._waypoints, record)
        added, removed = edge_changes(prev.adjacency, new.adjacency)
        gap, margin = consensus_gap(new_w), self.reconfig.margin(base_adj)
        record.update({'added': added, 'removed': removed, 'weights': new.weights.tolist(),
                       'epoch': int(new.epoch), 'edge_density': new.edge_density,
                       'consensus_gap': gap, 'connectivity_margin': margin, 'near_isolating': bool(gap <= NEAR_MARGIN * margin),
                       'disconnected': bool(gap < DISCONNECTED_GAP or not is_connected(support(new_w)))})
        record.update(form)
        if waypoints is None:  # the synthesis raised: the robots hold the last waypoints
            waypoints = Waypoints(new.epoch, self._waypoints.positions)
        self._config, self._waypoints = new, waypoints
        return Decision(new, waypoints, record)


__all__ = ['BaseStation', 'Decision', 'NEAR_MARGIN', 'DISCONNECTED_GAP']
