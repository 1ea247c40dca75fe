"""Run a whole team headless (no ROS): world, n GM-PHD trackers, base station, in one loop.

Example::

    python scripts/simulate.py --robots 5 --steps 60 --seed 1 --fusion gmf --strategy tc \
        --fault-every 20 --summary out/summary.json

Prints a readable summary and, with ``--summary``, writes the summary JSON (keys: robots,
steps, seed, fusion, strategy, mean_ospa, nmse, wall_s, per_step, reconfigurations, ...).
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads: the same BLAS threading in every layout

import argparse

from mtt_bringup.cli import ProgressBar, add_run_arguments, scenario_from_args, write_summary
from sim_world.run_summary import format_summary
from mtt_bringup.engine import HeadlessTeam


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument('--quiet', action='store_true', help='do not print the summary')
    args = parser.parse_args(argv)
    scenario = scenario_from_args(parser, args)
    team = HeadlessTeam(scenario, args.robots, args.seed, fusion=args.fusion, strategy=args.strategy)
    result = team.run(args.steps, burn_in=args.burn_in, progress=ProgressBar(args.steps))
    write_summary(result.summary, args.summary)
    if not args.quiet:
        print(format_summary(result.summary))
        if args.summary:
            print(f'  summary written to {args.summary}')
    return 0

