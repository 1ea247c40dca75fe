"""Figures and the claim table of a sweep: ``plot_sweep.py RESULTS --out DIR``.

``RESULTS`` is a sweep folder (or its ``runs.parquet``). Writes into ``DIR``: ``fig3_density``
and ``fig3_size`` (the normalised improvement of each strategy over its paired baseline run, by
edge density and by team size; PNG and SVG), ``edge_density`` (its distribution per strategy),
``report.md`` and ``claims.json`` (each of the paper's claims with its statistic, paired
Wilcoxon tests, Holm correction, bootstrap intervals and verdict). The normalisation and the
tests are defined in :mod:`mtt_bringup.sweep.analysis`.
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
    args = parser.parse_args(argv)
    path = args.results / 'runs.parquet' if args.results.is_dir() else args.results
    if not path.is_file():
        print(f'plot_sweep: {str(path)!r}: no such file (give a sweep folder or its runs.parquet)', file=sys.stderr)
        return 2
    import pandas as pd

    from mtt_bringup.sweep.analysis import evaluate_claims, format_report
    from mtt_bringup.sweep.plots import write_figures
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
    args.out.mkdir(parents=True, exist_ok=True)
    result = evaluate_claims(runs)
    figures = write_figures(runs, args.out)
    (args.out / 'claims.json').write_text(json.dumps(result, indent=2, default=float), encoding='utf-8')
    (args.out / 'report.md').write_text(format_report(result, runs), encoding='utf-8')
    for c in result['claims']:
        print(f"claim {c['claim']}: {c['verdict']}: {c['text']}")
    print(f'written: {", ".join(p.name for p in figures)}, report.md, claims.json in {args.out}')
    return 0
