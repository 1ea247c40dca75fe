"""Soak the team: a long run with a sensor degradation every F steps, and its memory over time.

Example::

    python scripts/soak.py --json out/soak.json                       # n = 10, 2000 steps, F = 50
    python scripts/soak.py --robots 5 --steps 300 --fault-every 50 --out out/soak5 --json out/soak5.json

Every ``--sample-every`` steps the PSS of each process of the team is read
(:mod:`mtt_bringup.soak`); the JSON holds the samples per process, the growth after the first
``--warmup`` steps and the verdict against the 10 % bound, and a short table is printed. Exits
0 when every tracker and the recorder grew less than 10 %, 1 when one grew more or the run
failed, 2 on a bad flag. Not part of ``make test``.
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads: the same BLAS threading in every layout

import argparse
import sys
import time
from pathlib import Path

from mtt_bringup.soak import SoakOptions, format_table, run_soak


def parse_options(argv=None) -> tuple:
    """``(SoakOptions, json path)`` from the command line; a bad value ends in ``parser.error`` naming its flag."""
    from base_station.strategies import STRATEGIES
    from mtt_bringup.orchestration import LAYOUTS
    d = SoakOptions()
    parser = argparse.ArgumentParser(prog='soak.py', description=__doc__.split('\n\n')[0])
    parser.add_argument('--robots', type=int, default=d.robots, help=f'team size n (default {d.robots})')
    parser.add_argument('--steps', type=int, default=d.steps, help=f'number of steps (default {d.steps})')
    parser.add_argument('--fault-every', type=int, default=d.fault_every, metavar='F',
                        help=f'a sensor degradation every F steps (default {d.fault_every})')
    parser.add_argument('--layout', default=d.layout, help=f"{' or '.join(LAYOUTS)} (default {d.layout})")
    parser.add_argument('--out', metavar='DIR', default=None,
                        help='run folder: logs, parameters, the recording (default out/soak-<time>)')
    parser.add_argument('--json', metavar='PATH', default=None, help='write the report here (default DIR/soak.json)')
    parser.add_argument('--warmup', type=int, default=d.warmup,
                        help=f'steps before the memory is judged (default {d.warmup})')
    parser.add_argument('--sample-every', type=int, default=d.sample_every,
                        help=f'steps between two memory samples (default {d.sample_every})')
    parser.add_argument('--seed', type=int, default=d.seed, help=f'random seed (default {d.seed})')
    parser.add_argument('--strategy', choices=STRATEGIES, default=d.strategy,
                        help=f'reconfiguration strategy (default {d.strategy})')
    args = parser.parse_args(argv)
    out = Path(args.out or f'out/soak-{time.strftime("%Y%m%d-%H%M%S")}')
    opts = SoakOptions(robots=args.robots, steps=args.steps, fault_every=args.fault_every, layout=args.layout,
                       out_dir=out, warmup=args.warmup, sample_every=args.sample_every, seed=args.seed,
                       strategy=args.strategy)
    try:
        opts.check()
    except ValueError as exc:
        parser.error(str(exc))
    return opts, Path(args.json) if args.json else out / 'soak.json'


def main(argv=None) -> int:
    from mtt_bringup.cli import write_summary
    from mtt_bringup.orchestration import TeamError
    opts, json_path = parse_options(argv)
    print(f'soak: n = {opts.robots}, {opts.steps} steps, a degradation every {opts.fault_every}, {opts.layout}, '
          f'run folder {opts.out_dir}', file=sys.stderr, flush=True)
    try:
        doc = run_soak(opts)
    except TeamError as exc:
        print(f'soak: the run failed: {exc}', file=sys.stderr)
        return 1
    write_summary(doc, str(json_path))
    print(format_table(doc))
    run = doc.get('run', {})
    print(f"{opts.steps} steps in {doc['wall_s']:.0f} s, lockstep kept: {run.get('lockstep_kept')}, "
          f"{run.get('reconfigurations')} decisions; report {json_path}")
    return 0 if doc['pass'] else 1


if __name__ == '__main__':
    sys.exit(main())
