"""The run summary JSON shared by every runner (the headless engine, the world node) and its printout.

The world node builds it from what it saw of a ROS run; the headless engine from its own loop.
Both pass the same arguments, so a ROS run and a headless one are comparable key by key.
"""

from __future__ import annotations

from typing import Optional

from mtt_msgs_py.types import Configuration
from sim_world.config import WorldScenario
from sim_world.evaluation import burn_in_steps, loss_segments, summarise


def build_summary(scenario: WorldScenario, scenario_dict: dict, n: int, steps: int, seed: int, fusion: str,
                  strategy: str, edge_budget: int, consensus_rounds: int,
                  evaluations: list, degradations: list, reconfigurations: list, wall_s: float,
                  burn_in: Optional[int], runner: str, final_configuration: Optional[Configuration] = None,
                  late_steps: Optional[list] = None, lost_packets: Optional[list] = None,
                  lockstep: bool = True, dropped_packets: int = 0, losses: Optional[list] = None) -> dict:
    """The run summary JSON.

    ``scenario`` gives the metric settings, ``scenario_dict`` the whole scenario as run (copied
    into the summary's ``scenario`` key), ``edge_budget`` and ``consensus_rounds`` the team's
    reconfiguration budget and consensus rounds ``L``.

    ``late_steps`` lists the steps the ROS world advanced at their deadline, each
    ``{'step': k, 'late': [node, ...]}``, and ``lost_packets`` the trackers that fused a step
    without some neighbour's packets, each ``{'step': k, 'robot': i, 'missed': m}`` (the headless
    engine has neither). The summary gets ``late_steps``, ``lost_packet_steps`` (that list),
    ``lost_packets`` (the sum of ``missed``) and ``lockstep_kept``: True when a lockstep run had
    neither, so it equals the headless engine; False otherwise (always False in rate mode,
    ``lockstep=False``, which does not promise lockstep).

    ``dropped_packets`` counts the T-GC packets the senders dropped by the seeded message-loss
    rule (``faults.drop_rate``): injected on purpose and the same in every runner, they are
    neither lost packets nor a break of lockstep.

    ``losses`` lists the robots lost during the run, each ``{'step': k, 'robot': i, 'detected':
    how}``; with any, the summary also gets ``loss_segments`` (:func:`loss_segments`: the mean
    OSPA of each stretch of steps between losses, over the robots then remaining).
    """
    b = burn_in_steps(steps, burn_in)
    summary = {
        'runner': runner,
        'robots': int(n),
        'steps': int(steps),
        'seed': int(seed),
        'fusion': fusion,
        'strategy': strategy,
        'edge_budget': int(edge_budget),
        'consensus_rounds': int(consensus_rounds),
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
    summary['dropped_packets'] = int(dropped_packets)
    summary['losses'] = list(losses or [])
    if summary['losses']:
        summary['loss_segments'] = loss_segments(evaluations)
    if final_configuration is not None:
        summary['final_epoch'] = int(final_configuration.epoch)
        summary['final_edges'] = [list(e) for e in final_configuration.edges()]
        summary['final_edge_density'] = final_configuration.edge_density
    summary['per_step'] = [e.to_dict() for e in evaluations]
    summary['scenario'] = scenario_dict
    return summary


def _violation(v) -> str:
    return f'{v:.3g} m' if isinstance(v, (int, float)) else str(v)


def _formation_note(r: dict) -> str:
    """What a decision did with the formation, in words (the base station's record keys)."""
    rejected = r.get('rejected')
    if r.get('status') == 'formation_infeasible' and rejected:
        note = (f"strategy's configuration not flown: formation infeasible (violation "
                f"{_violation(rejected.get('formation_violation'))}: {rejected.get('formation_message')}); "
                f"{'reconnected graph flown' if r.get('adopted') == 'reconnected' else 'configuration in force kept'}")
        if r.get('adopted') != 'reconnected':
            return note
        return f'{note}, {_formation_note({k: v for k, v in r.items() if k != "rejected"})}'
    if r.get('formation_feasible') is True:
        return 'formation feasible'
    if r.get('formation_feasible') is False:
        return (f"flown with an infeasible formation (violation {_violation(r.get('formation_violation'))}: "
                f"{r.get('formation_message')})")
    if 'formation_feasible' not in r and r.get('formation_violation') is not None:
        return f"formation violation {r.get('formation_violation')}"   # a record without the flag
    return 'no new formation'


def _outside_note(r: dict) -> str:
    out = r.get('tgcs_outside_box')
    if not out:
        return ''
    src = 'the team\'s centroid' if r.get('target_source') == 'team' else 'the T-GCs in the box'
    return f"; {out} T-GC mean{'s' if out > 1 else ''} outside the box left out, target centroid from {src}"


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
    flown_infeasible = [r for r in recs if r.get('formation_feasible') is False]
    infeasible = f', {len(flown_infeasible)} flown with an infeasible formation' if flown_infeasible else ''
    lines.append(f"  degradations {len(summary.get('degradations', []))}, "
                 f"reconfigurations {len(recs) - len(unchanged)}{kept}{not_proven}{infeasible}")
    for r in recs:
        added = ', '.join(f'{a}-{b}' for a, b in r.get('added', [])) or 'none'
        removed = ', '.join(f'{a}-{b}' for a, b in r.get('removed', [])) or 'none'
        obj = r.get('objective')
        obj_s = f'{obj:.4g}' if isinstance(obj, (int, float)) and obj is not None else str(obj)
        gap = r.get('gap')
        gap_s = f'{gap:.3g}' if isinstance(gap, (int, float)) else str(gap)
        if r.get('proven') is False:
            gap_s += ' (not proven)'
        if r.get('disconnected'):
            gap_s += ", disconnected (a robot's weights are 0: the support of A is not connected)"
        elif r.get('near_isolating'):
            gap_s += ', near-isolating (consensus gap at the connectivity margin)'
        # a record without 'degraded' comes from a runner whose only trigger is a degradation
        why = [f"robot {r['robot']} degraded"] if r.get('degraded', True) else []
        if r.get('lost'):
            why.append(f"robots {', '.join(str(i) for i in r['lost'])} lost")
        lines.append(f"    step {r['step']}: {' and '.join(why) or 'decision'} -> {r.get('variant')} "
                     f"[{r.get('status', '?')}] added {added}; removed {removed}; objective {obj_s}, "
                     f"gap {gap_s}, {r.get('nodes')} nodes, {r.get('solve_s', 0.0):.2f} s, "
                     f"{_formation_note(r)}{_outside_note(r)}")
    if summary.get('dropped_packets'):
        lines.append(f"  {summary['dropped_packets']} T-GC packets dropped at the sender "
                     f"(faults.drop_rate {(summary.get('scenario') or {}).get('faults', {}).get('drop_rate')})")
    for loss in summary.get('losses') or []:
        lines.append(f"  robot {loss['robot']} lost from step {loss['step']} ({loss['detected']})")
    for out in summary.get('base_station_outages') or []:
        back = f"back at step {out['to_step']}" if out.get('to_step') is not None else 'not back by the end of the run'
        lines.append(f"  base station down from step {out['from_step']}, {back} (the configuration in force was kept)")
    rejected = summary.get('rejected_messages') or {}
    if rejected:
        per_node = '; '.join(f"{node.lstrip('/')}: " + ', '.join(f'{k} {v}' for k, v in counts.items())
                             for node, counts in rejected.items())
        lines.append(f"  {summary.get('rejected_total', 0)} malformed messages rejected ({per_node})")
    for seg in summary.get('loss_segments') or []:
        lines.append(f"    steps {seg['first_step']}-{seg['last_step']}: {len(seg['robots'])} robots, "
                     f"mean OSPA {seg['mean_ospa']:.3f}")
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
