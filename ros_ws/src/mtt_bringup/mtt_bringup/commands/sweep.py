"""Run the paper's Monte-Carlo evaluation (or any grid) on Dask: one headless run per cell, resumable.

Examples::

    python scripts/sweep.py --grid smoke --out out/sweep-smoke
    python scripts/sweep.py --grid paper --sizes 5 10 30 --sequences 10 --steps 100 --out out/sweep
    python scripts/sweep.py --grid paper --scheduler tcp://10.0.0.5:8786 --out out/sweep

A cell is (team size, sequence, strategy, fusion). Every run of one (size, sequence) shares its
seed, so each strategy is paired with the baseline (``none``) on the same world, and with the
undegraded arm (strategy ``undegraded``: that world with no degradation, ``--no-undegraded``
leaves it out) that measures what the degradation costs. Each finished
cell is written at once (``<out>/cells/<key>.json``); the same command after a Ctrl-C, a kill or
a lost worker runs only the missing cells. At the end ``<out>/runs.parquet`` (one row per cell)
and ``<out>/steps.parquet`` (per-step team-mean OSPA and cardinality error) are written. A cell
that raises is recorded with its error and traceback and listed at the end (exit code 1); the
others still run. ``--retry-failed`` runs those cells again.

By default a ``distributed.LocalCluster`` runs on this machine (``--workers``, one thread each,
on 127.0.0.1, no dashboard unless ``--dashboard``); ``--scheduler ADDRESS`` uses an existing
cluster instead, whose workers need this repository's packages installed (``make setup`` or
``pip install -e ros_ws/src/*`` with ``requirements.txt``).
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads, in this process and in the workers it starts

import argparse
import dataclasses
import signal
import sys
import time
from pathlib import Path
from typing import List, Optional

from sim_world.config import ConfigError


def _parser() -> argparse.ArgumentParser:
    from mtt_bringup.sweep.grid import GRIDS
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--grid', default='smoke', metavar='NAME|FILE',
                   help=f'a grid ({", ".join(GRIDS)}) or a grid YAML file (default smoke)')
    p.add_argument('--out', required=True, metavar='DIR', help='sweep folder (results, tables)')
    p.add_argument('--sizes', type=int, nargs='+', metavar='N', help='team sizes (overrides the grid)')
    p.add_argument('--sequences', type=int, metavar='S', help='degradation sequences per size')
    p.add_argument('--strategies', nargs='+', metavar='NAME', help='strategies (none is the baseline)')
    p.add_argument('--fusions', nargs='+', metavar='NAME', help='fusion rules')
    p.add_argument('--steps', type=int, metavar='K', help='steps per run')
    p.add_argument('--fault-every', type=int, metavar='F', help='a degradation every F steps')
    p.add_argument('--preset', metavar='NAME', help='scenario preset')
    p.add_argument('--config', metavar='FILE', help='scenario YAML overriding the preset')
    p.add_argument('--edge-budget', type=int, metavar='E', help='edges a reconfiguration may change')
    p.add_argument('--degradation-magnitude', type=float, metavar='M',
                   help="degradation.magnitude [m^2] of every run (default: the scenario's)")
    p.add_argument('--no-undegraded', action='store_true',
                   help='leave out the undegraded arm (the same worlds without degradation, strategy none)')
    p.add_argument('--seed', type=int, metavar='S', help='base seed of every run')
    p.add_argument('--workers', type=int, default=None, metavar='N',
                   help='local workers, one thread each (default: the number of cores)')
    p.add_argument('--scheduler', metavar='ADDRESS', help='use this Dask scheduler instead of a local cluster')
    p.add_argument('--dashboard', action='store_true', help="serve the local cluster's dashboard on 127.0.0.1")
    p.add_argument('--retry-failed', action='store_true', help='run the cells recorded as failed again')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    # test hooks: an interruption after k new cells, a cell that fails, a cell that kills its worker once
    p.add_argument('--stop-after', type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument('--fail-cell', action='append', default=[], help=argparse.SUPPRESS)
    p.add_argument('--kill-worker-in-cell', action='append', default=[], help=argparse.SUPPRESS)
    return p


def grid_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """The grid of ``--grid`` with the flags' overrides; a bad value ends in ``parser.error``."""
    from mtt_bringup.sweep.grid import load_grid
    overrides = {'sizes': args.sizes and tuple(args.sizes), 'sequences': args.sequences,
                 'strategies': args.strategies and tuple(args.strategies),
                 'fusions': args.fusions and tuple(args.fusions), 'steps': args.steps,
                 'fault_every': args.fault_every, 'preset': args.preset,
                 'scenario_file': args.config and str(Path(args.config).resolve()),
                 'edge_budget': args.edge_budget, 'base_seed': args.seed,
                 'degradation_magnitude': args.degradation_magnitude, 'undegraded': False if args.no_undegraded else None}
    try:
        grid = load_grid(args.grid)
        grid = dataclasses.replace(grid, **{k: v for k, v in overrides.items() if v is not None})
        from mtt_bringup.sweep.cell import cell_scenario
        cell_scenario(grid, grid.sizes[0])        # the scenario loads: a bad key fails here, not in every cell
    except (ConfigError, ValueError) as exc:
        parser.error(f'grid: {exc}')
    return grid


def main(argv: Optional[List[str]] = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error(f'--workers: expected an integer >= 1, got {args.workers}')
    if args.stop_after is not None and args.stop_after < 1:
        parser.error(f'--stop-after: expected an integer >= 1, got {args.stop_after}')
    grid = grid_from_args(parser, args)
    from mtt_bringup.progress import ProgressBar
    from mtt_bringup.sweep.cluster import connect, default_workers
    from mtt_bringup.sweep.runner import run_sweep
    from mtt_bringup.sweep.store import ResultStore, StoreError
    try:
        store = ResultStore(Path(args.out), grid)
    except StoreError as exc:
        print(f'sweep: {exc}', file=sys.stderr)
        return 2
    cells = grid.cells()
    for flag, keys in (('--fail-cell', args.fail_cell), ('--kill-worker-in-cell', args.kill_worker_in_cell)):
        unknown = sorted(set(keys) - {c.key for c in cells})
        if unknown:
            parser.error(f'{flag}: no cell {unknown[0]!r} in this grid')
    if args.retry_failed:
        for c in store.done(cells):
            if store.read(c)['run']['status'] != 'ok':
                store.path(c).unlink()
    bar = ProgressBar(len(cells), unit='run', enabled=False if args.no_progress else None)

    def progress(done: int, total: int, failures: int) -> None:
        bar(done, total, f'{failures} failed')

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)
    t0 = time.monotonic()
    client = cluster = None
    try:
        client, cluster = connect(args.scheduler, args.workers or default_workers(), args.dashboard)
        if cluster is not None and args.dashboard:
            print(f'sweep: dashboard at {cluster.dashboard_link}', file=sys.stderr)
        report = run_sweep(client, grid, store, progress, stop_after=args.stop_after,
                           fail_keys=frozenset(args.fail_cell), kill_keys=frozenset(args.kill_worker_in_cell))
    except KeyboardInterrupt:
        bar.close()
        kept = len(store.done(cells))
        print(f'sweep: interrupted; {kept} of {len(cells)} cells are kept in {args.out}; '
              'the same command runs the rest', file=sys.stderr)
        return 130
    except OSError as exc:
        print(f'sweep: --scheduler: cannot reach {args.scheduler!r} ({exc})', file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    bar.close()
    runs_path, steps_path = store.write_tables(cells)
    runs, _ = store.tables(cells)
    failed = runs[runs['status'] != 'ok']
    print(f'sweep: {len(runs)} of {len(cells)} cells ({len(report.ran)} run now, {len(report.reused)} found), '
          f'{len(failed)} failed, {time.monotonic() - t0:.1f} s')
    print(f'  tables: {runs_path}  {steps_path}')
    for _, row in failed.iterrows():
        print(f"  failed: {row['key']}: {row['error']} (traceback in {store.path_of(row['key'])})")
    if report.stopped:
        print(f'sweep: stopped after {len(report.ran)} new cells (--stop-after)', file=sys.stderr)
        return 130
    return 1 if len(failed) else 0
