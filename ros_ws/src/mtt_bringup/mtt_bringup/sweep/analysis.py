"""The paper's evaluation from a sweep's runs table: paired differences, tests and the claims' verdicts.

Normalised difference from the baseline
---------------------------------------
For a metric ``m >= 0`` where smaller is better (mean OSPA, cardinality NMSE), a run ``x`` and
its paired baseline run ``b`` (strategy ``none``: same size, sequence and fusion, so the same
world) give

.. math:: d(x, b) = \\frac{m_b - m_x}{\\max(m_b, m_x)} \\in [-1, 1], \\qquad d = 0 \\text{ if } m_b = m_x = 0,

positive when ``x`` is better than the baseline, ``+1`` when it is perfect and the baseline is
not, ``-1`` the other way round. The paper plots an unspecified normalisation of the same
difference (Fig. 3); this one is bounded, symmetric in the two runs and scale-free.

Tests
-----
Each comparison is paired over the (size, sequence, fusion) units both strategies ran: the
Wilcoxon signed-rank test of the paired differences (two-sided, zero differences dropped),
Holm-corrected over the comparisons of one claim, and a percentile bootstrap 95 % confidence
interval of their mean. A claim is *supported* when every comparison it makes goes its way at
the 5 % level after correction, *contradicted* when one goes significantly the other way, and
*inconclusive* otherwise.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from typing import Dict, List, Sequence

import numpy as np

#: The metrics compared with the baseline (runs-table columns; smaller is better).
METRICS = ('mean_ospa', 'nmse')
#: The paper's edge-density bound for the MISDP strategies.
DENSITY_BOUND = 0.6
ALPHA = 0.05
MISDP = ('rc', 'tc')
HEURISTICS = ('random', 'greedy')


def normalised_difference(baseline: np.ndarray, other: np.ndarray) -> np.ndarray:
    """:math:`d(x, b) = (m_b - m_x) / \\max(m_b, m_x)`, 0 where both are 0 (module docstring)."""
    b, x = np.asarray(baseline, float), np.asarray(other, float)
    if (b < 0).any() or (x < 0).any():
        raise ValueError('metric values must be non-negative')
    top = np.maximum(b, x)
    return np.divide(b - x, top, out=np.zeros_like(top), where=top > 0)


def wilcoxon_p(diff: Sequence[float], alternative: str = 'two-sided') -> float:
    """Wilcoxon signed-rank p-value of paired differences (zeros dropped; 1 if none left).

    ``alternative`` as scipy's: ``'two-sided'``, or ``'less'`` for the one-sided test that the
    differences lie below 0.
    """
    from scipy.stats import wilcoxon
    d = np.asarray(diff, float)
    d = d[d != 0]
    if d.size == 0:
        return 1.0
    return float(wilcoxon(d, zero_method='wilcox', alternative=alternative).pvalue)


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values: ``max_{j <= i} min(1, (m - j) p_(j))`` in sorted order."""
    p = np.asarray(pvalues, float)
    m = p.size
    order = np.argsort(p, kind='stable')
    adjusted = np.empty(m)
    running = 0.0
    for rank, idx in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[idx]))
        adjusted[idx] = running
    return adjusted


def bootstrap_ci(diff: Sequence[float], level: float = 0.95, resamples: int = 10000, seed: int = 0) -> tuple:
    """Percentile bootstrap confidence interval of the mean of ``diff`` (fixed ``seed``: reproducible)."""
    d = np.asarray(diff, float)
    if d.size == 0:
        return (float('nan'), float('nan'))
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, size=(resamples, d.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


@dataclass
class Comparison:
    """One paired comparison: ``better`` against ``worse`` on ``metric`` (positive mean: as claimed)."""

    claim: int
    better: str
    worse: str
    metric: str
    pairs: int
    mean: float
    ci_low: float
    ci_high: float
    p: float
    p_holm: float = 1.0

    def verdict(self) -> str:
        """``'as claimed'``, ``'against'`` or ``'not significant'`` at :data:`ALPHA` after correction."""
        if self.pairs and self.p_holm < ALPHA:
            return 'as claimed' if self.mean > 0 else 'against'
        return 'not significant'


def paired_improvements(runs, strategy: str, metric: str):
    """Per (n, sequence, fusion): :func:`normalised_difference` of ``strategy`` from ``none``."""
    import pandas as pd
    ok = runs[runs['status'] == 'ok']
    base = ok[ok['strategy'] == 'none'].set_index(['n', 'sequence', 'fusion'])[metric]
    other = ok[ok['strategy'] == strategy].set_index(['n', 'sequence', 'fusion'])[metric]
    both = pd.concat([base.rename('base'), other.rename('other')], axis=1, join='inner').dropna()
    return pd.Series(normalised_difference(both['base'].to_numpy(), both['other'].to_numpy()), index=both.index)


def _compare(runs, claim: int, better: str, worse: str, metric: str) -> Comparison:
    import pandas as pd
    a, b = paired_improvements(runs, better, metric), paired_improvements(runs, worse, metric)
    both = pd.concat([a.rename('a'), b.rename('b')], axis=1, join='inner').dropna()
    diff = (both['a'] - both['b']).to_numpy()
    lo, hi = bootstrap_ci(diff)
    return Comparison(claim, better, worse, metric, int(diff.size), float(diff.mean()) if diff.size else float('nan'),
                      lo, hi, wilcoxon_p(diff))


def _density_comparison(runs, better: str, worse: str) -> Comparison:
    """``better`` keeps a lower maximum edge density than ``worse`` (paired; positive: lower)."""
    ok = runs[runs['status'] == 'ok']
    idx = ['n', 'sequence', 'fusion']
    a = ok[ok['strategy'] == better].set_index(idx)['max_edge_density']
    b = ok[ok['strategy'] == worse].set_index(idx)['max_edge_density']
    joined = a.to_frame('a').join(b.to_frame('b'), how='inner').dropna()
    diff = (joined['b'] - joined['a']).to_numpy()
    lo, hi = bootstrap_ci(diff)
    return Comparison(2, better, worse, 'max_edge_density', int(diff.size),
                      float(diff.mean()) if diff.size else float('nan'), lo, hi, wilcoxon_p(diff))


def evaluate_claims(runs) -> Dict[str, object]:
    """The paper's three claims on a runs table: statistics, comparisons and a verdict each."""
    present = set(runs.loc[runs['status'] == 'ok', 'strategy'])
    claims: List[dict] = []

    def verdict(comps: List[Comparison], extra_ok: bool = True) -> str:
        if not comps:
            return 'inconclusive'
        if any(c.verdict() == 'against' for c in comps) or not extra_ok:
            return 'contradicted'
        return 'supported' if all(c.verdict() == 'as claimed' for c in comps) else 'inconclusive'

    def corrected(comps: List[Comparison]) -> List[Comparison]:
        for c, p in zip(comps, holm([c.p for c in comps])):
            c.p_holm = float(p)
        return comps

    # 1. the team-centric strategy performs best: tc against every other strategy, on both metrics
    comps1 = corrected([_compare(runs, 1, 'tc', s, m) for s in ('rc',) + HEURISTICS for m in METRICS
                        if 'tc' in present and s in present])
    claims.append({'claim': 1, 'text': 'The team-centric strategies perform best.',
                   'statistic': 'mean paired difference of the normalised improvement over the baseline, '
                                'tc minus each other strategy',
                   'comparisons': [asdict(c) | {'verdict': c.verdict()} for c in comps1], 'verdict': verdict(comps1)})
    # 2. MISDP strategies stay at or below 60 % edge density; greedy and random exceed it. Only
    # teams whose starting line graph is within the bound can keep it (n >= 4).
    ok = runs[runs['status'] == 'ok']
    if 'initial_edge_density' in ok:
        ok = ok[ok['initial_edge_density'] <= DENSITY_BOUND + 1e-12]
    misdp_max = float(ok.loc[ok['strategy'].isin(MISDP), 'max_edge_density'].max()) \
        if ok['strategy'].isin(MISDP).any() else float('nan')
    heur = ok[ok['strategy'].isin(HEURISTICS)]
    share = {s: float((heur.loc[heur['strategy'] == s, 'max_edge_density'] > DENSITY_BOUND).mean())
             for s in HEURISTICS if s in present}
    comps2 = corrected([_density_comparison(ok, a, b) for a, b in itertools.product(MISDP, HEURISTICS)
                        if a in present and b in present])
    within = bool(np.isfinite(misdp_max) and misdp_max <= DENSITY_BOUND + 1e-12)
    # the same bound on the edges that carry weight (the support of A), beside Pi's count
    on_misdp = ok['strategy'].isin(MISDP)
    misdp_support_max = float(ok.loc[on_misdp, 'max_support_edge_density'].astype(float).max()) \
        if 'max_support_edge_density' in ok and on_misdp.any() else float('nan')
    claims.append({'claim': 2, 'text': f'The MISDP strategies never exceed {DENSITY_BOUND:.0%} edge density; '
                                       'greedy and random quickly do.',
                   'statistic': 'over the teams whose initial line graph is within the bound: the largest edge '
                                'density of any MISDP run; the share of greedy/random runs above the bound; the '
                                'paired difference of the maximum edge density (heuristic minus MISDP)',
                   'runs': int(len(ok)),
                   'misdp_max_edge_density': misdp_max, 'misdp_max_support_edge_density': misdp_support_max,
                   'heuristic_share_above_bound': share,
                   'comparisons': [asdict(c) | {'verdict': c.verdict()} for c in comps2],
                   'verdict': verdict(comps2, extra_ok=within or not np.isfinite(misdp_max))
                   if np.isfinite(misdp_max) else 'inconclusive'})
    # 3. both MISDP strategies beat random and greedy in OSPA and NMSE difference from the baseline
    comps3 = corrected([_compare(runs, 3, a, b, m) for a, b in itertools.product(MISDP, HEURISTICS) for m in METRICS
                        if a in present and b in present])
    claims.append({'claim': 3, 'text': 'Both MISDP strategies beat random and greedy in the OSPA and NMSE '
                                       'difference from the baseline.',
                   'statistic': 'mean paired difference of the normalised improvement over the baseline, '
                                'MISDP strategy minus heuristic',
                   'comparisons': [asdict(c) | {'verdict': c.verdict()} for c in comps3], 'verdict': verdict(comps3)})
    return {'alpha': ALPHA, 'claims': claims}


def format_report(result: Dict[str, object], runs) -> str:
    """``report.md``: the claims, one table of comparisons each, and the kept decisions per strategy."""
    lines = ['# Sweep report', '',
             f"{len(runs)} runs ({int((runs['status'] != 'ok').sum())} failed); sizes "
             f"{sorted(int(n) for n in set(runs['n']))}, {runs['sequence'].nunique()} sequences, strategies "
             f"{sorted(set(runs['strategy']))}, fusions "
             f"{sorted(set(runs.loc[runs['strategy'] != 'centralised', 'fusion']))}.",
             '', f"Paired Wilcoxon signed-rank tests, Holm-corrected per claim, at {result['alpha']:.0%}; "
             'bootstrap 95 % intervals of the mean paired difference (normalisation: '
             '`mtt_bringup.sweep.analysis`).', '']
    for c in result['claims']:
        lines += [f"## Claim {c['claim']}: {c['verdict']}", '', c['text'], '', f"Statistic: {c['statistic']}.", '']
        if c['claim'] == 2:
            lines += [f"Largest MISDP edge density: {c['misdp_max_edge_density']:.3f} on Pi, "
                      f"{c.get('misdp_max_support_edge_density', float('nan')):.3f} on the support of A; share of runs "
                      f"above the bound: " + ', '.join(f'{k} {v:.0%}' for k, v in c['heuristic_share_above_bound'].items()), '']
        lines += ['| better | worse | metric | pairs | mean diff | 95 % CI | p | p (Holm) | verdict |',
                  '|---|---|---|---|---|---|---|---|---|']
        for r in c['comparisons']:
            lines.append(f"| {r['better']} | {r['worse']} | {r['metric']} | {r['pairs']} | {r['mean']:+.3f} | "
                         f"[{r['ci_low']:+.3f}, {r['ci_high']:+.3f}] | {r['p']:.3g} | {r['p_holm']:.3g} | "
                         f"{r['verdict']} |")
        lines.append('')
    lines += ['## Decisions that kept the configuration', '',
              'A near-isolating decision changed the configuration to a graph whose consensus gap is at the '
              "connectivity margin nu (`base_station.station.NEAR_MARGIN`): a robot barely takes part in consensus.", '',
              '| strategy | decisions | kept | reasons | near-isolating |', '|---|---|---|---|---|']
    # the reference arms make no decisions
    ok = runs[(runs['status'] == 'ok') & ~runs['strategy'].isin(('centralised', 'undegraded'))]
    for s, g in ok.groupby('strategy'):
        reasons: Dict[str, int] = {}
        for text in g['kept_reasons'].fillna(''):
            for item in filter(None, text.split(',')):
                k, v = item.rsplit(':', 1)
                reasons[k] = reasons.get(k, 0) + int(v)
        lines.append(f"| {s} | {int(g['decisions'].sum())} | {int(g['kept'].sum())} | "
                     + ', '.join(f'{k} {v}' for k, v in sorted(reasons.items()))
                     + f" | {int(g['near_isolating'].fillna(0).sum()) if 'near_isolating' in g else 0} |")
    lines += ['']
    gap = reference_gap(runs)
    if gap is None:
        lines += ['No centralised reference runs in this table (grid key `centralised: false`).', '']
    else:
        lines += ['## Distance from the centralised reference', '',
                  'Mean over sequences of (mean OSPA of the run) minus (mean OSPA of the centralised filter on the '
                  'same world); smaller is closer.', '',
                  '| strategy | fusion | ' + ' | '.join(f'n = {n}' for n in gap.columns) + ' |',
                  '|---|---|' + '---|' * len(gap.columns)]
        for (strategy, fusion), row in gap.iterrows():
            lines.append(f'| {strategy} | {fusion} | ' + ' | '.join(f'{v:+.3f}' for v in row.to_numpy()) + ' |')
        lines.append('')
    return '\n'.join(lines)


def reference_gap(runs):
    """Per (strategy, fusion) and team size: mean paired ``mean_ospa - mean_ospa(centralised)``; None without it."""
    ok = runs[runs['status'] == 'ok']
    ref = ok[ok['strategy'] == 'centralised'].set_index(['n', 'sequence'])['mean_ospa']
    if ref.empty:
        return None
    team = ok[ok['strategy'] != 'centralised'].copy()
    team['gap'] = team['mean_ospa'].to_numpy() - ref.reindex(list(zip(team['n'], team['sequence']))).to_numpy()
    return team.groupby(['strategy', 'fusion', 'n'])['gap'].mean().unstack('n')


__all__ = ['METRICS', 'DENSITY_BOUND', 'normalised_difference', 'wilcoxon_p', 'holm', 'bootstrap_ci',
           'Comparison', 'paired_improvements', 'evaluate_claims', 'format_report', 'reference_gap']
