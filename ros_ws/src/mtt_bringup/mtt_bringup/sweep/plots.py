"""The sweep's figures: Fig. 3 (improvement over the baseline by edge density and by team size),
and the edge-density distribution per strategy. PNG and SVG each, matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import List

import numpy as np

from mtt_bringup.sweep.analysis import DENSITY_BOUND, METRICS, paired_improvements
from mtt_bringup.sweep.grid import CENTRALISED

#: Edge-density bins of Fig. 3.
DENSITY_BINS = np.linspace(0.0, 1.0, 11)
_LABELS = {'mean_ospa': 'OSPA', 'nmse': 'cardinality NMSE'}


def _save(fig, out: Path, name: str) -> List[Path]:
    paths = [out / f'{name}.png', out / f'{name}.svg']
    for p in paths:
        fig.savefig(p, dpi=110)
    return paths


def write_figures(runs, out: Path) -> List[Path]:
    """Write ``fig3_density.{png,svg}``, ``fig3_size.{png,svg}`` and ``edge_density.{png,svg}``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ok = runs[(runs['status'] == 'ok') & (runs['strategy'] != CENTRALISED)]
    strategies = [s for s in ('random', 'greedy', 'rc', 'tc') if s in set(ok['strategy'])]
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

    fig, ax = plt.subplots(figsize=(7, 4))
    present = [s for s in ('none', 'random', 'greedy', 'rc', 'tc') if s in set(ok['strategy'])]
    ax.boxplot([ok.loc[ok['strategy'] == s, 'max_edge_density'].to_numpy() for s in present], tick_labels=present)
    ax.axhline(DENSITY_BOUND, color='red', ls='--', lw=1, label=f'{DENSITY_BOUND:.0%}')
    ax.set_ylabel('largest edge density of the run')
    ax.set_ylim(0, 1.02)
    ax.legend()
    fig.tight_layout()
    written += _save(fig, out, 'edge_density')
    plt.close(fig)
    return written


__all__ = ['DENSITY_BINS', 'write_figures']
