"""Start the ROS 2 team: world, base station, n trackers and the MCAP recorder; run K steps.

Example::

    python scripts/start_team.py --robots 5 --steps 40 --fault-every 15 --strategy tc \
        --fusion gmf --record out/run.mcap --summary out/summary.json

Same flags and summary JSON as scripts/simulate.py, plus --record, --in-process, --rate, --fuzz and
--cpu-policy.
Every run uses localhost-only discovery and its own ROS domain (unless ROS_DOMAIN_ID is set).
Exits 0 after a clean shutdown; a node that fails gives its log tail and exit code 1. A lockstep
run that could not keep lockstep (a step advanced at its deadline, or a tracker fused without a
neighbour's packet) still writes and prints its summary, then exits with code 3: it does not
equal the headless engine. ``--rate`` runs promise no lockstep and exit 0.
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads: the same BLAS threading in every layout

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Optional

from mtt_bringup.cli import add_run_arguments, scenario_from_args, write_summary
from mtt_bringup.cpu_policy import POLICIES
from sim_world.run_summary import format_summary
from mtt_bringup.orchestration import MAX_FUZZ_RATE_HZ, TeamError, TeamRun, run_team
from mtt_bringup.progress import ProgressBar


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text!r}') from None
    if not value > 0 or value != value or value == float('inf'):
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text!r}')
    return value


def _bounded_float(lo: float, hi: float):
    """An argparse type: a float within ``lo .. hi`` (the nodes' parameter range)."""
    def parse(text: str) -> float:
        value = _positive_float(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f'expected a number within {lo:g}..{hi:g}, got {text!r}')
        return value
    return parse


def _unwritable(outputs) -> Optional[str]:
    """Check the run's outputs, then create their folders; the first problem, as a message.

    ``outputs`` holds ``(flag, path, kind)`` with ``kind`` ``'folder'`` (the run folder),
    ``'file'`` (opened for writing: must be writable if it exists) or ``'replaced'`` (written
    to a temporary file and renamed over, so only its folder must be writable); a ``None``
    path is skipped. Checked before any node starts, so a bad path does not cost a whole run
    (the summary is written at the very end).
    """
    items = [(flag, Path(path), kind) for flag, path, kind in outputs if path is not None]
    targets: dict = {}
    for flag, path, kind in items:
        if kind != 'folder' and path.is_dir():
            return f'{flag}: {str(path)!r} is a folder, expected a file path'
        if kind == 'file' and path.exists() and not os.access(path, os.W_OK):
            return f'{flag}: {str(path)!r} exists and is not writable'
        other = targets.setdefault(path.resolve(), flag)
        if other != flag:
            return f'{flag}: {str(path)!r} is also the path of {other}'
        folder = path if kind == 'folder' else path.parent
        base = folder.absolute()
        while not base.exists():        # the nearest existing folder must take the new ones
            base = base.parent
        if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
            return f'{flag}: cannot create or write the folder {str(folder)!r} for {str(path)!r} ({str(base)!r} is not a writable folder)'
    created: list = []
    for flag, path, kind in items:
        folder = (path if kind == 'folder' else path.parent).absolute()
        new = [f for f in [folder, *folder.parents] if not f.exists()]
        try:
            folder.mkdir(parents=True, exist_ok=True)
            created.extend(reversed(new))
        except OSError as exc:
            for f in reversed(created + [n for n in reversed(new) if n.exists()]):
                f.rmdir()           # leave nothing behind for a run that does not start
            return f'{flag}: cannot create the folder {str(folder)!r} for {str(path)!r}: {exc.strerror or exc}'
    return None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument('--record', metavar='PATH.mcap', default=None, help='record every topic to this MCAP file')
    parser.add_argument('--in-process', action='store_true',
                        help='all nodes in one process on one executor (default: one process per node)')
    parser.add_argument('--rate', type=_positive_float, default=None, metavar='HZ',
                        help='fixed-rate real time at HZ steps/s instead of lockstep')
    parser.add_argument('--out', metavar='DIR', default=None,
                        help='run folder for logs and parameter files (default out/team-<time>)')
    parser.add_argument('--step-timeout', type=_bounded_float(0.01, 86400.0), default=60.0,
                        help='lockstep: longest wait for the team at one step [s], 0.01..86400 (default 60)')
    parser.add_argument('--round-timeout', type=_bounded_float(0.01, 3600.0), default=10.0,
                        help="a tracker's wait for a neighbour's packet before it fuses the round without it "
                             '[s], 0.01..3600 (default 10)')
    parser.add_argument('--fuzz', type=_bounded_float(0.01, MAX_FUZZ_RATE_HZ), default=None, metavar='RATE',
                        help='start the fuzzer node: RATE malformed messages per second on each topic the team '
                             f'decodes, 0.01..{MAX_FUZZ_RATE_HZ:g}; each is rejected, so the results do not change '
                             '(rejected_messages in the summary)')
    parser.add_argument('--cpu-policy', choices=POLICIES, default='batch',
                        help="process per node: the nodes' CPU scheduling policy; batch (the default) keeps a "
                             'waking thread from preempting the running one, normal is the system default')
    parser.add_argument('--progress', dest='show_progress', action='store_true', default=None,
                        help='show the progress bar even when stderr is not a terminal')
    parser.add_argument('--quiet', action='store_true',
                        help="do not print the summary, and in-process only the nodes' warnings and errors "
                             '(process-per-node logs go to files in full)')
    args = parser.parse_args(argv)
    if args.record is not None and not args.record.endswith('.mcap'):
        parser.error(f'--record: expected a path ending in .mcap, got {args.record!r}')
    scenario = scenario_from_args(parser, args)
    out_dir = Path(args.out or f'out/team-{time.strftime("%Y%m%d-%H%M%S")}')
    try:
        run = TeamRun(scenario=scenario, robots=args.robots, steps=args.steps, seed=args.seed, fusion=args.fusion,
                      strategy=args.strategy, layout='in-process' if args.in_process else 'process-per-node',
                      out_dir=out_dir, record=Path(args.record) if args.record else None, rate_hz=args.rate,
                      step_timeout_s=args.step_timeout, round_timeout_s=args.round_timeout, burn_in=args.burn_in,
                      log_level='warn' if args.quiet and args.in_process else 'info', fuzz_rate_hz=args.fuzz,
                      cpu_policy=args.cpu_policy)
    except ValueError as exc:    # team.node_timeout_s against --step-timeout
        parser.error(str(exc))
    problem = _unwritable([('--out', out_dir, 'folder'), ('--record', run.record, 'file'),
                           ('--summary', args.summary, 'replaced')])
    if problem:
        print(f'start_team: {problem}', file=sys.stderr)
        return 2
    terminated = []

    def on_sigterm(signum, frame):
        # `kill`, a job system or CI stopping the run: the same orderly stop as Ctrl-C, or the
        # process-per-node children would be left running
        terminated.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        summary = run_team(run, progress=ProgressBar(args.steps, enabled=args.show_progress))
    except TeamError as exc:
        print(f'start_team: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        # in-process, the team's StopSignal turns the signal into KeyboardInterrupt(signum)
        term = bool(terminated) or (bool(exc.args) and exc.args[0] == signal.SIGTERM)
        print(f"start_team: {'terminated' if term else 'interrupted'}; every node was stopped", file=sys.stderr)
        return 143 if term else 130
    try:
        write_summary(summary, args.summary)
    except OSError as exc:
        print(format_summary(summary))
        print(f'start_team: --summary: cannot write {args.summary!r}: {exc.strerror or exc} '
              f'(a copy is in {out_dir / "summary.json"})', file=sys.stderr)
        return 1
    if not args.quiet:
        print(format_summary(summary))
        if args.record:
            print(f'  recording: {args.record}  (inspect: python scripts/inspect_bag.py {args.record})')
        if args.summary:
            print(f'  summary written to {args.summary}')
        print(f'  logs and parameters: {out_dir}')
    if args.rate is None and not summary.get('lockstep_kept', True):
        print(f"start_team: lockstep broken: {len(summary.get('late_steps', []))} steps advanced at their deadline, "
              f"{summary.get('lost_packets', 0)} neighbour packets lost; this run does not equal the headless "
              f"engine (late_steps and lost_packet_steps in the summary; logs in {out_dir / 'log'})", file=sys.stderr)
        return 3
    return 0

