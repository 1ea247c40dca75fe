"""What a degradation costs and how much of it a strategy wins back, from a sweep's runs table.

Recovered share
---------------
Over the (size, sequence) pairs ``P`` of one fusion where the baseline (strategy ``none``), the
undegraded arm (the same world with no degradation, :data:`~mtt_bringup.sweep.grid.UNDEGRADED`)
and strategy ``x`` all ran, with ``m`` a metric where smaller is better (mean OSPA after
burn-in, cardinality NMSE),

.. math:: \\rho_x = \\frac{\\sum_{p \\in P} (m_{none,p} - m_{x,p})}{\\sum_{p \\in P} (m_{none,p} - m_{undegraded,p})},

a ratio of pooled means: 1 when the strategy wins back all the degradation costs, 0 when it
does as well as doing nothing, negative when it loses more. A share per run would divide by one
run's cost, a small and noisy number. The denominator over ``|P|`` is the degradation's cost
(:func:`degradation_cost`); where it is not positive the share is undefined (NaN).

Intervals are percentile bootstraps over the pairs: ``B`` resamples of ``|P|`` pairs with
replacement (one seeded generator), the share of each resample, and its 2.5 and 97.5 %
quantiles over the resamples whose cost is positive (``undefined`` counts the others).
"Positive" is above :data:`COST_TOL` times the summed baseline metric, so that a cost at
round-off level gives no share.

Paired tests
------------
For a target strategy ``x`` and each other strategy ``y`` of one fusion: the paired differences
``m_x - m_y`` over the (size, sequence) pairs both ran, the one-sided Wilcoxon signed-rank test
(``x`` lower; zero differences dropped), Holm-corrected over the comparisons of ``x`` in that
fusion and metric.

Degraded robot apart
--------------------
The runs table's ``degraded_robot_ospa`` and ``other_robots_ospa``
(:func:`mtt_bringup.sweep.cell.window_ospa`), averaged over the runs of each strategy and fusion.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import numpy as np

from mtt_bringup.sweep.analysis import ALPHA, bootstrap_ci, holm, wilcoxon_p
from mtt_bringup.sweep.grid import CENTRALISED, UNDEGRADED

#: Metrics of the recovered share and the paired tests (runs-table columns; smaller is better).
SHARE_METRICS = ('mean_ospa_after_burn_in', 'nmse')
#: Bootstrap resamples of every interval.
RESAMPLES = 10000
#: The cost must exceed this fraction of the baseline's summed metric for a share to be defined:
#: a cost at round-off level (a degradation that changed nothing) would give a share of any size.
COST_TOL = 1e-6
#: The arms that are yardsticks, not strategies.
REFERENCE_ARMS = (UNDEGRADED, CENTRALISED)
METRIC_LABELS = {'mean_ospa_after_burn_in': 'mean OSPA after burn-in', 'nmse': 'cardinality NMSE'}


def recovered_share(none: Sequence[float], strategy: Sequence[float], undegraded: Sequence[float]) -> float:
    """:math:`\\sum (m_{none} - m_x) / \\sum (m_{none} - m_{undegraded})` over paired values (module docstring).

    NaN when the cost is not positive (at most :data:`COST_TOL` times the summed baseline).
    """
    b, x, u = (np.asarray(v, float) for v in (none, strategy, undegraded))
    if not b.shape == x.shape == u.shape or b.ndim != 1:
        raise ValueError(f'none, strategy, undegraded: expected paired 1-D arrays, got shapes '
                         f'{b.shape}, {x.shape}, {u.shape}')
    cost = float((b - u).sum())
    return float((b - x).sum() / cost) if b.size and cost > COST_TOL * float(np.abs(b).sum()) else float('nan')


def bootstrap_share(none: Sequence[float], strategy: Sequence[float], undegraded: Sequence[float],
                    level: float = 0.95, resamples: int = RESAMPLES, seed: int = 0) -> tuple:
    """Percentile bootstrap interval of :func:`recovered_share`, resampling the pairs.

    Returns
    -------
    (low, high, undefined) : (float, float, int)
        The interval over the resamples with a positive cost, and how many resamples had none
        (NaN bounds if every one is undefined).
    """
    b, x, u = (np.asarray(v, float) for v in (none, strategy, undegraded))
    if b.size == 0:
        return (float('nan'), float('nan'), 0)
    idx = np.random.default_rng(seed).integers(0, b.size, size=(resamples, b.size))
    gain, cost = (b - x)[idx].sum(axis=1), (b - u)[idx].sum(axis=1)
    good = cost > COST_TOL * np.abs(b)[idx].sum(axis=1)
    if not good.any():
        return (float('nan'), float('nan'), int(resamples))
    lo, hi = np.quantile(gain[good] / cost[good], [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi), int((~good).sum()))


def strategies_of(runs) -> List[str]:
    """The strategies of the table's ok runs other than ``none`` and the yardsticks, in table order."""
    ok = runs[runs['status'] == 'ok']
    return [s for s in dict.fromkeys(ok['strategy']) if s != 'none' and s not in REFERENCE_ARMS]


def paired_metric(runs, metric: str, fusion: str):
    """One fusion's ``metric`` per (n, sequence) row and strategy column (ok runs only)."""
    ok = runs[(runs['status'] == 'ok') & (runs['fusion'] == fusion)]
    return ok.pivot_table(index=['n', 'sequence'], columns='strategy', values=metric, aggfunc='first')


def _fusions(runs) -> List[str]:
    ok = runs[(runs['status'] == 'ok') & (runs['strategy'] != CENTRALISED)]
    return sorted(set(ok['fusion']))


def _groups(table) -> list:
    """``('all', table)`` then ``(n, rows of n)`` per team size."""
    sizes = sorted(set(table.index.get_level_values('n')))
    return [('all', table)] + [(int(n), table[table.index.get_level_values('n') == n]) for n in sizes]


def degradation_cost(runs, seed: int = 0) -> List[dict]:
    """Per fusion, metric and team size (and ``'all'``): the mean of ``m_none - m_undegraded`` over
    the pairs, with its bootstrap 95 % interval."""
    rows = []
    for fusion in _fusions(runs):
        for metric in SHARE_METRICS:
            table = paired_metric(runs, metric, fusion)
            if 'none' not in table or UNDEGRADED not in table:
                continue
            for n, part in _groups(table[['none', UNDEGRADED]].dropna()):
                d = (part['none'] - part[UNDEGRADED]).to_numpy()
                lo, hi = bootstrap_ci(d, resamples=RESAMPLES, seed=seed)
                rows.append({'fusion': fusion, 'metric': metric, 'n': n, 'pairs': int(d.size),
                             'none': float(part['none'].mean()) if d.size else float('nan'),
                             'undegraded': float(part[UNDEGRADED].mean()) if d.size else float('nan'),
                             'cost': float(d.mean()) if d.size else float('nan'), 'ci_low': lo, 'ci_high': hi})
    return rows


def recovered_shares(runs, seed: int = 0) -> List[dict]:
    """Per strategy, fusion, metric and team size (and ``'all'``): :func:`recovered_share` with its interval."""
    rows = []
    for fusion in _fusions(runs):
        for metric in SHARE_METRICS:
            table = paired_metric(runs, metric, fusion)
            if 'none' not in table or UNDEGRADED not in table:
                continue
            for s in strategies_of(runs):
                if s not in table:
                    continue
                for n, part in _groups(table[['none', s, UNDEGRADED]].dropna()):
                    b, x, u = (part[c].to_numpy() for c in ('none', s, UNDEGRADED))
                    lo, hi, undefined = bootstrap_share(b, x, u, seed=seed)
                    rows.append({'strategy': s, 'fusion': fusion, 'metric': metric, 'n': n, 'pairs': int(b.size),
                                 'share': recovered_share(b, x, u), 'ci_low': lo, 'ci_high': hi,
                                 'undefined_resamples': undefined,
                                 'gain': float((b - x).mean()) if b.size else float('nan'),
                                 'cost': float((b - u).mean()) if b.size else float('nan')})
    return rows


def one_sided_wilcoxon(diff: Sequence[float]) -> float:
    """p-value of the Wilcoxon signed-rank test that ``diff`` lies below 0 (zeros dropped; 1 if none left)."""
    return wilcoxon_p(diff, alternative='less')


def paired_tests(runs, targets: Optional[Sequence[str]] = None) -> List[dict]:
    """Each target strategy against every other strategy (``none`` included), per fusion and metric.

    ``targets`` defaults to every strategy but ``none`` (:func:`strategies_of`). The Holm family
    is one target, one fusion and one metric.
    """
    present = strategies_of(runs)
    chosen = present if targets is None else [t for t in targets if t in present]
    rows = []
    for fusion in _fusions(runs):
        for metric in SHARE_METRICS:
            table = paired_metric(runs, metric, fusion)
            for x in chosen:
                if x not in table:
                    continue
                family = []
                for y in ['none'] + present:
                    if y == x or y not in table:
                        continue
                    both = table[[x, y]].dropna()
                    d = (both[x] - both[y]).to_numpy()
                    family.append({'target': x, 'other': y, 'fusion': fusion, 'metric': metric, 'pairs': int(d.size),
                                   'mean_diff': float(d.mean()) if d.size else float('nan'),
                                   'target_lower': int((d < 0).sum()), 'p': one_sided_wilcoxon(d)})
                for r, p in zip(family, holm([r['p'] for r in family])):
                    r['p_holm'] = float(p)
                    r['significant'] = bool(r['pairs'] and p < ALPHA)
                rows += family
    return rows


def window_summary(runs) -> List[dict]:
    """Per strategy (the undegraded arm included) and fusion: mean ``degraded_robot_ospa`` and ``other_robots_ospa``."""
    ok = runs[(runs['status'] == 'ok') & (runs['strategy'] != CENTRALISED)]
    if 'degraded_robot_ospa' not in ok:
        return []
    rows = []
    order = list(dict.fromkeys(ok['strategy']))
    for (fusion, s), g in ok.groupby(['fusion', 'strategy'], sort=False):
        g = g[['degraded_robot_ospa', 'other_robots_ospa']].astype(float).dropna()
        rows.append({'strategy': s, 'fusion': fusion, 'runs': int(len(g)),
                     'degraded_robot_ospa': float(g['degraded_robot_ospa'].mean()) if len(g) else float('nan'),
                     'other_robots_ospa': float(g['other_robots_ospa'].mean()) if len(g) else float('nan')})
    return sorted(rows, key=lambda r: (r['fusion'], order.index(r['strategy'])))


def density_summary(runs) -> List[dict]:
    """Per strategy and fusion: mean and largest of the runs' maximum edge density, on Pi and on the support of A."""
    ok = runs[(runs['status'] == 'ok') & ~runs['strategy'].isin(REFERENCE_ARMS)]
    if 'max_support_edge_density' not in ok:
        return []
    rows = []
    for (fusion, s), g in ok.groupby(['fusion', 'strategy'], sort=False):
        pi, sup = g['max_edge_density'].astype(float), g['max_support_edge_density'].astype(float)
        rows.append({'strategy': s, 'fusion': fusion, 'runs': int(len(g)), 'mean_max_pi': float(pi.mean()),
                     'max_pi': float(pi.max()), 'mean_max_support': float(sup.mean()), 'max_support': float(sup.max()),
                     'mean_final_pi': float(g['final_edge_density'].astype(float).mean()),
                     'mean_final_support': float(g['final_support_edge_density'].astype(float).mean())})
    return rows


def evaluate_recovery(runs, targets: Optional[Sequence[str]] = None, seed: int = 0) -> Dict[str, object]:
    """Everything of this module on one runs table (the content of ``recovered.json``).

    Raises
    ------
    ValueError
        The table holds runs of several degradation magnitudes (one sweep folder each): their
        pairs would mix.
    """
    magnitudes = sorted({float(m) for m in runs['degradation_magnitude'].dropna()}) \
        if 'degradation_magnitude' in runs else []
    if len(magnitudes) > 1:
        raise ValueError(f'degradation_magnitude: the table mixes runs of magnitudes {magnitudes}; '
                         'analyse each sweep apart')
    return {'alpha': ALPHA, 'resamples': RESAMPLES, 'seed': seed, 'metrics': list(SHARE_METRICS),
            'degradation_magnitude': magnitudes[0] if magnitudes else None,
            'cost': degradation_cost(runs, seed), 'shares': recovered_shares(runs, seed),
            'paired_tests': paired_tests(runs, targets), 'degraded_robot': window_summary(runs),
            'edge_density': density_summary(runs)}


def _pct(v: float) -> str:
    return 'n/a' if not np.isfinite(v) else f'{np.round(100 * v) + 0.0:+.0f} %'


def format_recovery(result: Dict[str, object]) -> str:
    """The report's sections on the degradation's cost, the recovered shares and the paired tests."""
    lines = ['## What the degradation costs', '']
    if result.get('degradation_magnitude') is not None:
        lines += [f"Degradation magnitude (`degradation.magnitude`): {result['degradation_magnitude']:g} m^2.", '']
    if not result['cost']:
        return '\n'.join(lines + ['No undegraded arm in this table (grid key `undegraded: false`): no cost and no '
                                  'recovered share.', ''])
    lines += ['Mean over the (size, sequence) pairs of the baseline (`none`) minus the undegraded arm (the same '
              'world without degradation); bootstrap 95 % interval over the pairs. No strategy can win more than this '
              'on average.', '',
              '| fusion | metric | n | pairs | none | undegraded | cost | 95 % CI |', '|---|---|---|---|---|---|---|---|']
    for r in result['cost']:
        lines.append(f"| {r['fusion']} | {METRIC_LABELS[r['metric']]} | {r['n']} | {r['pairs']} | {r['none']:.3f} | "
                     f"{r['undegraded']:.3f} | {r['cost']:+.4f} | [{r['ci_low']:+.4f}, {r['ci_high']:+.4f}] |")
    lines += ['', '## Recovered share of the degradation\'s cost', '',
              '`sum(m_none - m) / sum(m_none - m_undegraded)` over the pairs (`mtt_bringup.sweep.recovery`); 100 % wins '
              'back all the cost, 0 does as well as no reconfiguration. Bootstrap 95 % interval over the pairs '
              f"({result['resamples']} resamples, seed {result['seed']}).", '']
    for metric in result['metrics']:
        rows = [r for r in result['shares'] if r['metric'] == metric]
        if not rows:
            continue
        sizes = list(dict.fromkeys(r['n'] for r in rows))
        lines += [f'### {METRIC_LABELS[metric]}', '',
                  '| strategy | fusion | ' + ' | '.join(f'n = {n}' if n != 'all' else 'pooled' for n in sizes) + ' |',
                  '|---|---|' + '---|' * len(sizes)]
        for key in dict.fromkeys((r['strategy'], r['fusion']) for r in rows):
            cell = {r['n']: r for r in rows if (r['strategy'], r['fusion']) == key}
            lines.append(f'| {key[0]} | {key[1]} | ' + ' | '.join(
                f"{_pct(cell[n]['share'])} [{_pct(cell[n]['ci_low'])}, {_pct(cell[n]['ci_high'])}]" if n in cell else ''
                for n in sizes) + ' |')
        lines.append('')
    lines += ['## Paired tests of each strategy against the others', '',
              'Over the (size, sequence) pairs of one fusion: mean of `m_target - m_other` (negative: the target is '
              'lower), the pairs where the target is lower, the one-sided Wilcoxon signed-rank p (target lower) and '
              f"its Holm correction over the target's comparisons in that fusion and metric, at {result['alpha']:.0%}.", '',
              '| target | other | fusion | metric | pairs | mean diff | target lower | p | p (Holm) | significant |',
              '|---|---|---|---|---|---|---|---|---|---|']
    for r in result['paired_tests']:
        lines.append(f"| {r['target']} | {r['other']} | {r['fusion']} | {METRIC_LABELS[r['metric']]} | {r['pairs']} | "
                     f"{r['mean_diff']:+.4f} | {r['target_lower']} | {r['p']:.3g} | {r['p_holm']:.3g} | "
                     f"{'yes' if r['significant'] else 'no'} |")
    lines.append('')
    if result['degraded_robot']:
        lines += ['## The degraded robot apart from the others', '',
                  'Per decision window (a degradation step to the next, or to the end): the OSPA of the robot degraded '
                  'at its start and the mean OSPA of the other robots, averaged over the window steps of a run, then '
                  'over the runs. The undegraded arm is taken over the windows of its paired degraded runs.', '',
                  '| strategy | fusion | runs | degraded robot | other robots | difference |', '|---|---|---|---|---|---|']
        for r in result['degraded_robot']:
            lines.append(f"| {r['strategy']} | {r['fusion']} | {r['runs']} | {r['degraded_robot_ospa']:.3f} | "
                         f"{r['other_robots_ospa']:.3f} | {r['degraded_robot_ospa'] - r['other_robots_ospa']:+.3f} |")
        lines.append('')
    if result['edge_density']:
        lines += ['## Edge density on Pi and on the support of A', '',
                  "Per run, the largest and the final density; the support counts the edges whose weight is above "
                  '`base_station.graphs.SUPPORT_TOL`.', '',
                  '| strategy | fusion | runs | mean max (Pi) | max (Pi) | mean max (support) | max (support) | '
                  'mean final (Pi) | mean final (support) |', '|---|---|---|---|---|---|---|---|---|']
        for r in result['edge_density']:
            lines.append(f"| {r['strategy']} | {r['fusion']} | {r['runs']} | {r['mean_max_pi']:.3f} | {r['max_pi']:.3f} | "
                         f"{r['mean_max_support']:.3f} | {r['max_support']:.3f} | {r['mean_final_pi']:.3f} | "
                         f"{r['mean_final_support']:.3f} |")
        lines.append('')
    return '\n'.join(lines)


__all__ = ['SHARE_METRICS', 'METRIC_LABELS', 'RESAMPLES', 'COST_TOL', 'REFERENCE_ARMS', 'recovered_share',
           'bootstrap_share', 'strategies_of', 'paired_metric', 'degradation_cost', 'recovered_shares',
           'one_sided_wilcoxon', 'paired_tests', 'window_summary', 'density_summary', 'evaluate_recovery',
           'format_recovery']
