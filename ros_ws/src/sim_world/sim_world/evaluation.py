"""Per-step evaluation of a team and the run summary shared by every runner.

The headless engine (:mod:`sim_world.team`) and the ROS orchestrator (``scripts/start_team.py``)
both build their summary JSON with these functions, so the two are comparable field by field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from mtt_msgs_py.types import Configuration, Estimate, TruthSnapshot
from sim_world.metrics import in_region, nmse, ospa

if TYPE_CHECKING:
    from sim_world.config import Scenario


@dataclass(frozen=True)
class StepEvaluation:
    """Metrics of one time step.

    Attributes
    ----------
    step : int
        Time step ``k``.
    truth_count : int
        Number of true targets in the evaluation region.
    truth_total : int
        Number of true targets in the whole box.
    ospa : list of float
        Per robot, OSPA between the true and estimated positions inside the region.
    cardinality : list of float
        Per robot, its cardinality estimate (the consensus value).
    """

    step: int
    truth_count: int
    truth_total: int
    ospa: list
    cardinality: list

    def to_dict(self) -> dict:
        """JSON-able form (one entry of the summary's ``per_step``)."""
        return {'step': self.step, 'truth_count': self.truth_count, 'truth_total': self.truth_total,
                'ospa': list(self.ospa), 'cardinality': list(self.cardinality)}


def evaluate_step(truth: TruthSnapshot, positions: np.ndarray, estimates: Sequence[Estimate],
                  fov_radius: float, c: float, p: float, region: str) -> StepEvaluation:
    """Evaluate every robot's estimate against the truth of one step.

    With ``region == 'team_fov'`` truth and estimates are both restricted to the union of
    the robots' FOV discs (what the team can observe); with ``'all'`` nothing is removed.

    Parameters
    ----------
    truth : TruthSnapshot
        True targets at the step.
    positions : ndarray, shape (n, 3)
        Robot positions at the step [m].
    estimates : sequence of Estimate
        One per robot, in robot order.
    fov_radius : float
        FOV disc radius [m].
    c, p : float
        OSPA cut-off and order.
    region : {'team_fov', 'all'}
        Evaluation region.
    """
    if region not in ('team_fov', 'all'):
        raise ValueError(f"region: expected 'team_fov' or 'all', got {region!r}")
    true_xy = truth.positions
    if region == 'team_fov':
        true_xy = true_xy[in_region(true_xy, positions, fov_radius)]
    scores, cards = [], []
    for est in estimates:
        est_xy = est.positions
        if region == 'team_fov':
            est_xy = est_xy[in_region(est_xy, positions, fov_radius)]
        scores.append(float(ospa(true_xy, est_xy, c=c, p=p)))
        cards.append(float(est.cardinality))
    return StepEvaluation(step=int(truth.step), truth_count=int(true_xy.shape[0]),
                          truth_total=int(truth.states.shape[0]), ospa=scores, cardinality=cards)


def summarise(per_step: Sequence[StepEvaluation], burn_in: int) -> dict:
    """Team-level metrics over a run.

    ``mean_ospa`` averages every robot's OSPA over every step; ``mean_ospa_after_burn_in``
    skips the first ``burn_in`` steps (while the filters fill up). ``nmse`` is
    :func:`sim_world.metrics.nmse` of every robot's cardinality against the number of true
    targets in the whole box (``truth_total``), over all steps and robots: the cardinality is
    the total mass of the PHD, which estimates the targets everywhere, seen or not.
    """
    if not per_step:
        return {'mean_ospa': float('nan'), 'mean_ospa_after_burn_in': float('nan'), 'nmse': float('nan'),
                'burn_in': burn_in}
    ospa_mat = np.array([s.ospa for s in per_step], dtype=float)
    card = np.array([s.cardinality for s in per_step], dtype=float)
    truth = np.array([s.truth_total for s in per_step], dtype=float)
    late = ospa_mat[burn_in:] if len(per_step) > burn_in else ospa_mat[-1:]
    return {
        'mean_ospa': float(ospa_mat.mean()),
        'mean_ospa_after_burn_in': float(late.mean()),
        'per_robot_mean_ospa': [float(v) for v in ospa_mat.mean(axis=0)],
        'nmse': float(nmse(card.T.reshape(-1), np.tile(truth, card.shape[1]))),
        'burn_in': int(burn_in),
    }


def format_summary(summary: dict) -> str:
    """A few readable lines describing a run summary (printed by the runners)."""
    lines = [
        f"team of {summary['robots']} robots, {summary['steps']} steps, seed {summary['seed']}, "
        f"fusion {summary['fusion']}, strategy {summary['strategy']} ({summary.get('runner', '?')})",
        f"  mean OSPA {summary['mean_ospa']:.3f} (after burn-in of {summary['burn_in']} steps: "
        f"{summary['mean_ospa_after_burn_in']:.3f}), cardinality NMSE {summary['nmse']:.4f}",
    ]
    recs = summary.get('reconfigurations', [])
    unchanged = [r for r in recs if (r.get('epoch') or 0) <= (r.get('previous_epoch') or 0)]
    why = ', '.join(sorted({str(r.get('status')) for r in unchanged}))
    kept = f' ({len(unchanged)} decisions kept the configuration: {why})' if unchanged else ''
    # 'proven' is False for an MISDP decision whose gap stayed above the base station's PROVEN_GAP
    unproven = [r for r in recs if r.get('proven') is False]
    not_proven = f', {len(unproven)} not proven' if unproven else ''
    lines.append(f"  degradations {len(summary.get('degradations', []))}, "
                 f"reconfigurations {len(recs) - len(unchanged)}{kept}{not_proven}")
    for r in recs:
        added = ', '.join(f'{a}-{b}' for a, b in r.get('added', [])) or 'none'
        removed = ', '.join(f'{a}-{b}' for a, b in r.get('removed', [])) or 'none'
        obj = r.get('objective')
        obj_s = f'{obj:.4g}' if isinstance(obj, (int, float)) and obj is not None else str(obj)
        gap = r.get('gap')
        gap_s = f'{gap:.3g}' if isinstance(gap, (int, float)) else str(gap)
        if r.get('proven') is False:
            gap_s += ' (not proven)'
        lines.append(f"    step {r['step']}: robot {r['robot']} degraded -> {r.get('variant')} "
                     f"[{r.get('status', '?')}] added {added}; removed {removed}; objective {obj_s}, "
                     f"gap {gap_s}, {r.get('nodes')} nodes, {r.get('solve_s', 0.0):.2f} s, "
                     f"formation violation {r.get('formation_violation')}")
    late = summary.get('late_steps') or []
    if late:
        lines.append(f"  {len(late)} steps advanced at their deadline (first: step {late[0]['step']}, late: "
                     f"{', '.join(late[0]['late']) or 'nobody'}); the run may differ from the headless engine")
    lost = summary.get('lost_packet_steps') or []
    if lost:
        lines.append(f"  {summary.get('lost_packets')} neighbour packets lost in {len({p['step'] for p in lost})} "
                     f"steps (first: step {lost[0]['step']}, robot {lost[0]['robot']}); "
                     f"the run may differ from the headless engine")
    lines.append(f"  wall time {summary['wall_s']:.2f} s ({summary['steps'] / max(summary['wall_s'], 1e-9):.1f} steps/s)")
    return '\n'.join(lines)


def burn_in_steps(steps: int, requested: Optional[int] = None) -> int:
    """Burn-in length: ``requested`` if given, else 10 steps or a fifth of the run, whichever is smaller."""
    if requested is not None:
        return int(requested)
    return int(min(10, steps // 5))


def edge_density(config: Configuration, tol: float = 1e-6) -> float:
    """Fraction of the ``n (n - 1) / 2`` possible edges that carry weight above ``tol``."""
    n = config.n
    if n < 2:
        return 0.0
    w = np.triu(config.weights, 1)
    return float((w > tol).sum() / (n * (n - 1) / 2))


def build_summary(scenario: Scenario, n: int, steps: int, seed: int, fusion: str, strategy: str,
                  evaluations: list, degradations: list, reconfigurations: list, wall_s: float,
                  burn_in: Optional[int], runner: str, final_configuration: Optional[Configuration] = None,
                  late_steps: Optional[list] = None, lost_packets: Optional[list] = None,
                  lockstep: bool = True) -> dict:
    """The run summary JSON shared by ``simulate.py`` and ``start_team.py``.

    ``late_steps`` lists the steps the ROS world advanced at their deadline, each
    ``{'step': k, 'late': [node, ...]}``, and ``lost_packets`` the trackers that fused a step
    without some neighbour's packets, each ``{'step': k, 'robot': i, 'missed': m}`` (the headless
    engine has neither). The summary gets ``late_steps``, ``lost_packet_steps`` (that list),
    ``lost_packets`` (the sum of ``missed``) and ``lockstep_kept``: True when a lockstep run had
    neither, so it equals the headless engine; False otherwise (always False in rate mode,
    ``lockstep=False``, which does not promise lockstep).
    """
    b = burn_in_steps(steps, burn_in)
    summary = {
        'runner': runner,
        'robots': int(n),
        'steps': int(steps),
        'seed': int(seed),
        'fusion': fusion,
        'strategy': strategy,
        'edge_budget': int(scenario.reconfig.edge_budget),
        'consensus_rounds': int(scenario.filter.rounds(n)),
        'metric_region': scenario.metrics.region,
        'wall_s': float(wall_s),
    }
    summary.update(summarise(evaluations, b))
    summary['degradations'] = degradations
    summary['reconfigurations'] = reconfigurations
    summary['late_steps'] = list(late_steps or [])
    summary['lost_packet_steps'] = list(lost_packets or [])
    summary['lost_packets'] = int(sum(int(p['missed']) for p in summary['lost_packet_steps']))
    summary['lockstep_kept'] = bool(lockstep and not summary['late_steps'] and not summary['lost_packets'])
    if final_configuration is not None:
        summary['final_epoch'] = int(final_configuration.epoch)
        summary['final_edges'] = [list(e) for e in final_configuration.edges()]
        summary['final_edge_density'] = edge_density(final_configuration)
    summary['per_step'] = [e.to_dict() for e in evaluations]
    summary['scenario'] = scenario.to_dict()
    return summary
