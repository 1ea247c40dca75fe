"""Run a whole team headless (no ROS): world, n GM-PHD trackers, base station, in one loop.

Example::

    python scripts/simulate.py --robots 5 --steps 60 --seed 1 --fusion gmf --strategy tc \
        --fault-every 20 --summary out/summary.json

Prints a readable summary and, with ``--summary``, writes the summary JSON (keys: robots,
steps, seed, fusion, strategy, mean_ospa, nmse, wall_s, per_step, reconfigurations, ...).
With ``--record PATH.mcap`` it writes the MCAP a ROS run records (the same topics, messages and
sim times; :mod:`mtt_bringup.headless_recording`), without starting any ROS node.
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads: the same BLAS threading in every layout

import argparse
import sys

from mtt_bringup.cli import add_run_arguments, int_in_range, scenario_from_args, write_summary
from sim_world.run_summary import format_summary
from mtt_bringup.engine import MAX_THREADS, HeadlessTeam
from mtt_bringup.headless_recording import RecordedTeam
from mtt_bringup.progress import ProgressBar


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument('--record', metavar='PATH.mcap', default=None,
                        help='write the recording a ROS run makes (every topic) to this MCAP file')
    parser.add_argument('--quiet', action='store_true', help='do not print the summary')
    parser.add_argument('--threads', type=int_in_range(1, MAX_THREADS), default=1, metavar='T',
                        help=f'threads for the trackers (1..{MAX_THREADS}, default 1; the same results, less wall '
                             'time on several cores)')
    args = parser.parse_args(argv)
    if args.record is not None and not args.record.endswith('.mcap'):
        parser.error(f'--record: expected a path ending in .mcap, got {args.record!r}')
    scenario = scenario_from_args(parser, args)
    if args.record is None:
        team = HeadlessTeam(scenario, args.robots, args.seed, fusion=args.fusion, strategy=args.strategy,
                            threads=args.threads)
    else:
        try:
            team = RecordedTeam(args.record, scenario, args.robots, args.seed, fusion=args.fusion,
                                strategy=args.strategy, threads=args.threads)
        except OSError as exc:
            print(f'simulate: --record: cannot write {args.record!r}: {exc.strerror or exc}', file=sys.stderr)
            return 2
    result = team.run(args.steps, burn_in=args.burn_in, progress=ProgressBar(args.steps))
    write_summary(result.summary, args.summary)
    if not args.quiet:
        print(format_summary(result.summary))
        if args.record:
            print(f'  recording: {args.record}  (inspect: python scripts/inspect_bag.py {args.record})')
        if args.summary:
            print(f'  summary written to {args.summary}')
    return 0

