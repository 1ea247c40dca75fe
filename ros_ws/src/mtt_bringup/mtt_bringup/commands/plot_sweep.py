"""Figures and the claim table of a sweep: ``plot_sweep.py RESULTS --out DIR``.

``RESULTS`` is a sweep folder (or its ``runs.parquet``). Writes into ``DIR``: ``fig3_density``
and ``fig3_size`` (the normalised improvement of each strategy over its paired baseline run, by
edge density and by team size; PNG and SVG), ``edge_density`` (its distribution per strategy,
on Pi and on the support of A), ``recovered_share`` (the share of the degradation's cost each
strategy wins back, against team size), ``report.md``, ``claims.json`` (each of the paper's
claims with its statistic, paired Wilcoxon tests, Holm correction, bootstrap intervals and
verdict) and ``recovered.json`` (the degradation's cost, the recovered shares, the paired
one-sided tests of each ``--target`` strategy against the others, the degraded robot's OSPA
apart and the edge densities). The normalisation and the claims' tests are defined in
:mod:`mtt_bringup.sweep.analysis`, the recovered share and its tests in
:mod:`mtt_bringup.sweep.recovery`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import List, Optional


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('results', type=Path, help='sweep folder or runs.parquet')
    parser.add_argument('--out', type=Path, required=True, metavar='DIR', help='where the figures and report go')
    parser.add_argument('--target', action='append', default=None, metavar='STRATEGY',
                        help='a strategy tested against every other one (repeatable; default: every strategy but none)')
    args = parser.parse_args(argv)
    path = args.results / 'runs.parquet' if args.results.is_dir() else args.results
    if not path.is_file():
        print(f'plot_sweep: {str(path)!r}: no such file (give a sweep folder or its runs.parquet)', file=sys.stderr)
        return 2
    import pandas as pd

    from mtt_bringup.sweep.analysis import evaluate_claims, format_report
    from mtt_bringup.sweep.plots import write_figures
    from mtt_bringup.sweep.recovery import evaluate_recovery, format_recovery, strategies_of
    try:
        runs = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a file that is not Parquet
        print(f'plot_sweep: {str(path)!r} is not a readable Parquet table ({exc})', file=sys.stderr)
        return 2
    missing = {'strategy', 'n', 'sequence', 'fusion', 'status', 'mean_ospa', 'nmse', 'max_edge_density'} - set(runs)
    if missing:
        print(f'plot_sweep: {str(path)!r} lacks the columns {sorted(missing)}', file=sys.stderr)
        return 2
    if 'none' not in set(runs['strategy']):
        print('plot_sweep: the table has no baseline runs (strategy none) to pair with', file=sys.stderr)
        return 2
    unknown = sorted(set(args.target or ()) - set(strategies_of(runs)))
    if unknown:
        print(f'plot_sweep: --target {unknown[0]!r}: no ok runs of that strategy (strategies: '
              f'{strategies_of(runs)})', file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    result = evaluate_claims(runs)
    try:
        recovery = evaluate_recovery(runs, args.target)
    except ValueError as exc:
        print(f'plot_sweep: {str(path)!r}: {exc}', file=sys.stderr)
        return 2
    figures = write_figures(runs, args.out, recovery)
    (args.out / 'claims.json').write_text(json.dumps(result, indent=2, default=float), encoding='utf-8')
    (args.out / 'recovered.json').write_text(json.dumps(recovery, indent=2, default=float), encoding='utf-8')
    (args.out / 'report.md').write_text(format_report(result, runs) + '\n' + format_recovery(recovery), encoding='utf-8')
    for c in result['claims']:
        print(f"claim {c['claim']}: {c['verdict']}: {c['text']}")
    for r in recovery['shares']:
        if r['n'] == 'all' and r['metric'] == 'mean_ospa_after_burn_in':
            print(f"recovered share of the OSPA cost, {r['strategy']} {r['fusion']}: {100 * r['share']:+.0f} % "
                  f"[{100 * r['ci_low']:+.0f}, {100 * r['ci_high']:+.0f}] over {r['pairs']} pairs")
    print(f'written: {", ".join(p.name for p in figures)}, report.md, claims.json, recovered.json in {args.out}')
    return 0
