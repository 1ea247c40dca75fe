"""The PNG views of a recorded run (:func:`write_plots`), drawn with matplotlib's Agg backend.

* ``reconfig_<e>_overhead.png``: the overhead view (robots, FOV discs, targets, estimates,
  edges) at the last step before configuration epoch ``e`` took effect, and at the last step it
  was in force (after the robots moved), side by side as in the paper's Fig. 2;
* ``reconfig_<e>_graph.png``: the communication graph and weights before and after;
* ``metrics.png``: OSPA and cardinality per robot over time (from the summary's ``per_step``,
  else ``/metrics``, else recomputed from the recorded truth and estimates). The cardinality (a
  PHD's mass, which estimates the targets in the whole box) is drawn against the whole box's
  true count; the true count in the evaluation region (the targets the OSPA is computed
  against) is drawn beside it, labelled as such.
"""

from __future__ import annotations

from pathlib import Path
from typing import List

import numpy as np

from mtt_bringup.bag import Run, config_at, degraded_at, metric_series, view_steps

#: The evaluation regions (``metrics.region`` of a scenario), as the plots' labels say them.
REGION_WORDS = {'team_fov': 'in the FOV union', 'all': 'over the whole box'}


def _overhead(ax, run: Run, step: int, title: str) -> None:
    from matplotlib.patches import Circle
    pos = run.poses.get(step)
    config = config_at(run, step)
    bad = degraded_at(run, step)
    wp = run.waypoints.get(config.epoch) if config is not None else None
    if wp is not None and config.epoch > 0:
        ax.scatter(wp[:, 0], wp[:, 1], marker='x', s=40, c='#1a9a1a', zorder=3, label='waypoints')
    if pos is not None:
        for i, p in enumerate(pos):
            r = run.fov_radius.get(i, 20.0)
            ax.add_patch(Circle((p[0], p[1]), r, color='#8cc8ff', alpha=0.35, lw=0))
        if config is not None:
            for i, j in config.edges():
                red = i in bad or j in bad
                ax.plot([pos[i, 0], pos[j, 0]], [pos[i, 1], pos[j, 1]], '-', color='#d02020' if red else '#444444',
                        lw=1.2, zorder=2)
        colors = ['#d02020' if i in bad else '#0d2680' for i in range(len(pos))]
        ax.scatter(pos[:, 0], pos[:, 1], marker='^', s=90, c=colors, zorder=4, label='robots')
        for i, p in enumerate(pos):
            ax.annotate(str(i), (p[0], p[1]), xytext=(4, 4), textcoords='offset points', fontsize=8)
    truth = run.truth.get(step)
    if truth is not None and truth.states.shape[0]:
        ax.scatter(truth.states[:, 0], truth.states[:, 1], marker='+', s=70, c='black', zorder=5, label='targets')
    ests = run.estimates.get(step, {})
    pts = [e.positions for e in ests.values() if len(e.tgcs)]
    if pts:
        xy = np.concatenate(pts)
        ax.scatter(xy[:, 0], xy[:, 1], marker='o', s=30, facecolors='none', edgecolors='#ff8c00', zorder=3,
                   label='estimates')
    ax.set_aspect('equal', adjustable='box')
    ax.set_title(title, fontsize=10)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.legend(loc='upper right', fontsize=7)


def _graph(ax, config, bad: set, title: str) -> None:
    n = config.n
    ang = 2 * np.pi * np.arange(n) / n
    xy = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    w = config.weights
    for i, j in config.edges():
        # an edge of the graph that carries (almost) no weight is drawn dashed
        ax.plot(*zip(xy[i], xy[j]), '-' if w[i, j] > 1e-3 else '--',
                color='#d02020' if (i in bad or j in bad) else '#444444', lw=0.5 + 6 * w[i, j], zorder=1)
        mid = 0.5 * (xy[i] + xy[j])
        ax.text(mid[0], mid[1], f'{w[i, j]:.2f}', fontsize=7, ha='center', va='center',
                bbox=dict(boxstyle='round,pad=0.1', fc='white', ec='none', alpha=0.8))
    colors = ['#d02020' if i in bad else '#0d2680' for i in range(n)]
    ax.scatter(xy[:, 0], xy[:, 1], s=350, c=colors, zorder=2)
    for i in range(n):
        ax.text(xy[i, 0], xy[i, 1], f'{i}\n{w[i, i]:.2f}', color='white', fontsize=7, ha='center',
                va='center', zorder=3)
    ax.set_title(title, fontsize=10)
    ax.set_aspect('equal')
    ax.axis('off')


def write_plots(run: Run, out: Path) -> List[Path]:
    """Write the PNGs; returns their paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    steps = sorted(run.poses)
    last = steps[-1] if steps else 0
    epochs = sorted(e for e in run.configurations if e > 0)
    for e in epochs:
        new = run.configurations[e]
        before_step, after_step = view_steps(run, e, last)
        old = config_at(run, before_step)
        fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), sharex=True, sharey=True)
        _overhead(axes[0], run, before_step, f'step {before_step}: before (epoch {old.epoch if old else "?"})')
        _overhead(axes[1], run, after_step, f'step {after_step}: after (epoch {e})')
        fig.suptitle(f'reconfiguration to epoch {e} (from step {new.start_step})')
        fig.tight_layout()
        p = out / f'reconfig_{e}_overhead.png'
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
        if old is not None:
            fig, axes = plt.subplots(1, 2, figsize=(10, 5))
            _graph(axes[0], old, degraded_at(run, before_step), f'before: epoch {old.epoch}, {len(old.edges())} edges')
            _graph(axes[1], new, degraded_at(run, after_step), f'after: epoch {e}, {len(new.edges())} edges')
            fig.suptitle('communication graph (edge labels: fusion weights; node: own weight)')
            fig.tight_layout()
            p = out / f'reconfig_{e}_graph.png'
            fig.savefig(p, dpi=110)
            plt.close(fig)
            written.append(p)
    m = metric_series(run)
    if m is not None:
        where = REGION_WORDS.get(m.region, 'in the evaluation region')
        fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
        for i in range(m.ospa.shape[1]):
            axes[0].plot(m.steps, m.ospa[:, i], lw=1, label=f'robot {i}')
            axes[1].plot(m.steps, m.cardinality[:, i], lw=1, label=f'robot {i}')
        # like with like: the PHD's mass estimates every target in the box, seen or not
        axes[1].plot(m.steps, m.truth_total, 'k--', lw=1.5, label='true, whole box')
        if m.truth_in_region is not None:
            axes[1].plot(m.steps, m.truth_in_region, ls=':', color='grey', lw=1.5,
                         label=f'true {where} (the OSPA\'s targets)')
        for e in epochs:
            for ax in axes:
                ax.axvline(run.configurations[e].start_step, color='grey', ls=':', lw=1)
        axes[0].set_ylabel(f'OSPA {where} [m]')
        axes[1].set_ylabel('cardinality (PHD mass, whole box)')
        axes[1].set_xlabel('step')
        axes[0].set_title(f'OSPA and cardinality per robot ({m.source})', fontsize=10)
        axes[0].legend(fontsize=7, ncol=4)
        axes[1].legend(fontsize=7, ncol=3)
        fig.tight_layout()
        p = out / 'metrics.png'
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
