"""The sweep's figures: Fig. 3 (improvement over the baseline by edge density and by team size),
the edge-density distribution per strategy (on Pi and on the support of A), and the recovered
share of the degradation's cost per strategy against team size. PNG and SVG each, matplotlib's
Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import numpy as np

from mtt_bringup.sweep.analysis import DENSITY_BOUND, METRICS, paired_improvements
from mtt_bringup.sweep.grid import CENTRALISED, UNDEGRADED

#: Edge-density bins of Fig. 3.
DENSITY_BINS = np.linspace(0.0, 1.0, 11)
_LABELS = {'mean_ospa': 'OSPA', 'nmse': 'cardinality NMSE'}


def _save(fig, out: Path, name: str) -> List[Path]:
    paths = [out / f'{name}.png', out / f'{name}.svg']
    for p in paths:
        fig.savefig(p, dpi=110)
    return paths


def write_figures(runs, out: Path, recovery: Optional[dict] = None) -> List[Path]:
    """Write ``fig3_density``, ``fig3_size`` and ``edge_density`` (PNG and SVG each), and
    ``recovered_share`` when ``recovery`` (:func:`mtt_bringup.sweep.recovery.evaluate_recovery`)
    has shares."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ok = runs[(runs['status'] == 'ok') & ~runs['strategy'].isin((CENTRALISED, UNDEGRADED))]
    strategies = [s for s in dict.fromkeys(ok['strategy']) if s != 'none']
    fusions = sorted(set(ok['fusion']))
    density = ok.set_index(['n', 'sequence', 'fusion', 'strategy'])['final_edge_density']
    written: List[Path] = []

    centres = 0.5 * (DENSITY_BINS[1:] + DENSITY_BINS[:-1])
    sizes = sorted(set(ok['n']))

    def by_density(ax, s, d):
        dens = np.array([density.get((n, q, f, s), np.nan) for n, q, f in d.index])
        which = np.clip(np.digitize(dens, DENSITY_BINS) - 1, 0, len(centres) - 1)
        means = [d.to_numpy()[which == b].mean() if (which == b).any() else np.nan for b in range(len(centres))]
        ax.plot(centres, means, 'o-', label=s)

    def by_size(ax, s, d):
        by_n = d.groupby(level='n')
        ax.errorbar(list(by_n.mean().index), by_n.mean().to_numpy(), yerr=by_n.sem().fillna(0).to_numpy(),
                    marker='o', capsize=3, label=s)

    for name, draw, xlabel, note in (('fig3_density', by_density, 'edge density after the run', ''),
                                     ('fig3_size', by_size, 'team size n', ' (mean, standard error)')):
        fig, axes = plt.subplots(len(METRICS), len(fusions), figsize=(5.5 * len(fusions), 7), squeeze=False)
        for col, fusion in enumerate(fusions):
            for row, metric in enumerate(METRICS):
                ax = axes[row][col]
                for s in strategies:
                    d = paired_improvements(ok, s, metric)
                    d = d[d.index.get_level_values('fusion') == fusion]
                    if not d.empty:
                        draw(ax, s, d)
                ax.axhline(0.0, color='grey', lw=0.8)
                if draw is by_density:
                    ax.axvline(DENSITY_BOUND, color='grey', ls=':', lw=0.8)
                    ax.set_xlim(0.0, 1.0)
                else:
                    ax.set_xticks(sizes)
                ax.set_ylim(-1.05, 1.05)
                ax.set_xlabel(xlabel)
                ax.set_ylabel(f'{_LABELS[metric]} improvement over none')
                ax.set_title(f'{fusion.upper()}: {_LABELS[metric]}{note}', fontsize=10)
                ax.legend(fontsize=8)
        fig.suptitle('improvement over the paired baseline (positive: better)', fontsize=11)
        fig.tight_layout()
        written += _save(fig, out, name)
        plt.close(fig)

    present = list(dict.fromkeys(ok['strategy']))
    fig, axes = plt.subplots(1, 2, figsize=(max(8.0, 1.6 * len(present) + 3), 4.2), sharey=True)
    support = 'max_support_edge_density' in ok
    panels = (('max_edge_density', 'max_support_edge_density', 'largest of the run'),
              ('final_edge_density', 'final_support_edge_density', 'at the end of the run'))
    for ax, (pi_col, sup_col, title) in zip(axes, panels):
        x = np.arange(len(present), dtype=float)
        kinds = [(pi_col, -0.18, 'on Pi', 'tab:blue')]
        if support:
            kinds.append((sup_col, 0.18, 'on the support of A', 'tab:orange'))
        for col, dx, label, colour in kinds:
            data = [ok.loc[ok['strategy'] == s, col].dropna().astype(float).to_numpy() for s in present]
            box = ax.boxplot(data, positions=x + dx, widths=0.3, patch_artist=True, manage_ticks=False,
                             medianprops={'color': 'black'})
            for patch in box['boxes']:
                patch.set_facecolor(colour)
                patch.set_alpha(0.5)
            ax.plot([], [], 's', color=colour, alpha=0.5, label=label)
        ax.set_xticks(x, present)
        ax.axhline(DENSITY_BOUND, color='red', ls='--', lw=1, label=f'{DENSITY_BOUND:.0%}')
        ax.set_title(f'edge density, {title}', fontsize=10)
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=8)
    axes[0].set_ylabel('edge density')
    fig.tight_layout()
    written += _save(fig, out, 'edge_density')
    plt.close(fig)
    if recovery and recovery.get('shares'):
        written += _recovered_share_figure(plt, recovery, out)
    return written


#: Most strategies drawn in the recovered-share figure; with more, the attribution arms are left to report.md.
FIGURE_STRATEGIES = 8


def _recovered_share_figure(plt, recovery: dict, out: Path) -> List[Path]:
    """Recovered share per strategy against team size: one panel per metric (rows) and fusion (columns).

    With more than :data:`FIGURE_STRATEGIES` strategies the attribution arms (names with an
    underscore, ``tc_mh`` ..) are not drawn; their shares are in report.md and recovered.json.
    """
    from mtt_bringup.sweep.recovery import METRIC_LABELS as labels
    shares = recovery['shares']
    metrics = [m for m in recovery['metrics'] if any(r['metric'] == m for r in shares)]
    fusions = list(dict.fromkeys(r['fusion'] for r in shares))
    strategies = list(dict.fromkeys(r['strategy'] for r in shares))
    # the attribution arms (named <family>_<arm>) are in report.md: a panel of twenty lines reads as none
    arms = [s for s in strategies if '_' in s]
    if len(strategies) > FIGURE_STRATEGIES and len(strategies) > len(arms):
        strategies = [s for s in strategies if s not in arms]
    sizes = sorted({r['n'] for r in shares if r['n'] != 'all'})
    costs = {(r['fusion'], r['metric'], r['n']): r['cost'] for r in recovery['cost']}
    # a share of a cost that is not measurably positive is noise over noise: such a panel says so instead
    measurable = {(r['fusion'], r['metric']): bool(r['ci_low'] > 0) for r in recovery['cost'] if r['n'] == 'all'}
    pooled_cost = {(r['fusion'], r['metric']): r for r in recovery['cost'] if r['n'] == 'all'}
    fig, axes = plt.subplots(len(metrics), len(fusions), figsize=(max(7.5, 6 * len(fusions)), 4.2 * len(metrics)),
                             squeeze=False)
    spread = np.diff(sizes).min() * 0.25 if len(sizes) > 1 else 0.5
    for row, metric in enumerate(metrics):
        for col, fusion in enumerate(fusions):
            ax = axes[row][col]
            if not measurable.get((fusion, metric), False):
                c = pooled_cost.get((fusion, metric))
                text = 'no cost' if c is None else (f"cost {c['cost']:+.3g} [{c['ci_low']:+.3g}, {c['ci_high']:+.3g}]")
                ax.text(0.5, 0.5, f'the degradation costs no measurable\n{labels[metric]} here ({text}):\n'
                        'no share to recover', ha='center', va='center', transform=ax.transAxes)
                ax.set_title(f'{fusion.upper()}: {labels[metric]}', fontsize=10)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            points = [0.0, 100.0]
            for k, s in enumerate(strategies):
                mine = {r['n']: r for r in shares if (r['strategy'], r['fusion'], r['metric']) == (s, fusion, metric)}
                ns = [n for n in sizes if n in mine]
                if not ns:
                    continue
                y = np.array([100 * mine[n]['share'] for n in ns])
                points += [v for v in y if np.isfinite(v)]
                lo = np.array([100 * mine[n]['ci_low'] for n in ns])
                hi = np.array([100 * mine[n]['ci_high'] for n in ns])
                dx = spread * (k - (len(strategies) - 1) / 2) / max(len(strategies), 1)
                pooled = mine.get('all')
                label = s if pooled is None else f"{s} (pooled {100 * pooled['share']:+.0f} %)"
                ax.errorbar(np.asarray(ns, float) + dx, y, yerr=[np.clip(y - lo, 0, None), np.clip(hi - y, 0, None)],
                            marker='o', capsize=3, label=label)
            ax.axhline(0.0, color='grey', lw=0.8)
            ax.axhline(100.0, color='green', ls='--', lw=0.8)
            # the axes hold every point estimate; an interval wider than that runs off them
            ax.set_ylim(min(points) - 60.0, max(points) + 40.0)
            ax.set_xticks(sizes, [f"{n}\ncost {costs.get((fusion, metric, n), float('nan')):.3g}" for n in sizes])
            ax.set_xlabel('team size n (and the degradation\'s mean cost)')
            ax.set_ylabel('recovered share [%]')
            ax.set_title(f'{fusion.upper()}: {labels[metric]}\n(95 % bootstrap intervals, clipped to the axes)',
                         fontsize=10)
            ax.legend(fontsize=8)
    note = f'; {len(arms)} attribution arms in report.md' if arms and arms[0] not in strategies else ''
    fig.suptitle("recovered share of the degradation's cost\n100 %: as if undegraded; 0 %: as without "
                 f'reconfiguration{note}', fontsize=10)
    fig.tight_layout()
    paths = _save(fig, out, 'recovered_share')
    plt.close(fig)
    return paths


__all__ = ['DENSITY_BINS', 'write_figures']
