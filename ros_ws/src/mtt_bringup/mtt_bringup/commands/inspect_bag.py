"""Inspect an MCAP recording of a run: topics, run summary, decision log, and plots.

Usage::

    inspect_bag.py PATH.mcap [--plots DIR] [--full]
    inspect_bag.py --recover IN.mcap OUT.mcap

Prints every topic with its type, message count and rate in Hz of sim time (log time), the
run's summary (the file's ``summary`` metadata, see :mod:`mtt_recorder.mcap_recorder`) and the
base station's decision log (arrays of more than 16 numbers shown by their shape unless
``--full``). With ``--plots DIR`` it writes the PNGs of :mod:`mtt_bringup.bag_plots`.

``--recover IN OUT`` writes OUT, a valid MCAP file (summary and indexes) holding every
complete chunk of IN, a recording whose recorder was killed
(:func:`mtt_recorder.mcap_recorder.recover`), and says what it kept.

A missing file or one that is not a readable MCAP ends with a message and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import List, Optional

from mtt_bringup.bag import BagError, format_decisions, format_summary, format_topics, load
from mtt_bringup.bag_plots import write_plots


def recover_command(source: Path, output: Path) -> int:
    """``--recover``: write the valid copy, print what was kept; 0, or 2 with a message."""
    from mtt_recorder.mcap_recorder import recover
    if not source.is_file():
        print(f'error: {source}: no such file', file=sys.stderr)
        return 2
    try:
        r = recover(source, output)
    except (ValueError, OSError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    state = 'complete (it was finished)' if r.complete else f'cut short: {r.stopped}'
    print(f'{source}: {state}')
    print(f'kept {r.messages} messages in {r.chunks} chunks, {r.metadata} metadata and {r.attachments} '
          f'attachments; {r.valid_bytes} of {r.total_bytes} bytes were complete records')
    print(f'wrote {output}')
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('path', type=Path, nargs='?', help='MCAP file')
    parser.add_argument('--plots', type=Path, metavar='DIR', help='write PNG plots into DIR')
    parser.add_argument('--full', action='store_true', help='print decision records in full (no array abbreviation)')
    parser.add_argument('--recover', type=Path, nargs=2, metavar=('IN', 'OUT'),
                        help='write OUT, a valid MCAP file of every complete chunk of IN (a killed recording)')
    args = parser.parse_args(argv)
    if args.recover is not None:
        if args.path is not None or args.plots is not None or args.full:
            parser.error('--recover IN OUT takes no PATH, --plots or --full')
        return recover_command(*args.recover)
    if args.path is None:
        parser.error('the following arguments are required: path (or --recover IN OUT)')
    try:
        run = load(args.path)
        print(format_topics(run))
        print()
        print(format_summary(run.summary))
        print()
        print(format_decisions(run, full=args.full))
        if run.dropped:
            print(f'\n{run.dropped} messages failed validation and were skipped')
        if args.plots is not None:
            paths = write_plots(run, args.plots)
            print('\nplots:')
            for p in paths:
                print(f'  {p}')
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        sys.stdout = open(os.devnull, 'w')
    return 0
