"""What a run's nodes leave in its folder, read back: progress, liveness, rejections, barrier waits.

The world writes ``progress`` (the steps it has finished), ``liveness.json`` (the robots it
declared lost, the base station's outages) and ``summary.json``; each node of a
process-per-node run writes its rejected-message counts to ``rejections/`` at its exit, and rcl
writes every process's log to ``log/``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Dict, List


def read_progress(path: Path) -> int:
    """The number of steps the world has finished (its ``progress`` file; 0 if it is not readable)."""
    try:
        return int(path.read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def read_liveness(path: Path) -> dict:
    """The world's liveness declarations: ``{'lost': [{'step', 'robot', 'detected'}], 'base_station': [...]}``."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {'lost': [], 'base_station': []}


def world_finished(progress_file: Path, summary_file: Path, steps: int) -> bool:
    """Whether the world ran all ``steps`` and wrote its summary (then how its process ended
    afterwards, e.g. a teardown that ended itself, does not change the run's result)."""
    return read_progress(progress_file) >= steps and summary_file.is_file()


def read_rejections(folder: Path) -> Dict[str, Dict[str, int]]:
    """``{node name: {key: count}}`` from the files the nodes wrote at exit (:func:`mtt_runtime.rejections.write_rejections`).

    A node that was killed (a scheduled loss) wrote none; an unreadable file is skipped.
    """
    out = {}
    for path in sorted(folder.glob('*.json')):
        try:
            entry = json.loads(path.read_text(encoding='utf-8'))
            out[str(entry['node'])] = {str(k): int(v) for k, v in entry['rejections'].items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
    return out


def with_rejections(summary: dict, counts: dict) -> dict:
    """``summary`` with ``rejected_messages``: ``{node: {key: count}}`` of the messages each node's
    decoders rejected (the key names the subscription: ``tgc``, ``meas``, ``config``, ``est``, ...),
    nodes that rejected none left out, and ``rejected_total``."""
    kept = {node: dict(sorted((k, int(v)) for k, v in c.items() if v)) for node, c in sorted(counts.items())}
    kept = {node: c for node, c in kept.items() if c}
    return {**summary, 'rejected_messages': kept, 'rejected_total': int(sum(sum(c.values()) for c in kept.values()))}


#: A ready-barrier line of a node's log: ``[<node>]: ready barrier: waiting for <what>``.
_BARRIER_LINE = re.compile(r'\[([^\]\[]+)\]: ready barrier: waiting for (.*?)(?: \(\d+ similar messages suppressed\))?$')


def barrier_waits(log_dir: Path) -> List[str]:
    """``'<node>: <what it waits for>'``: the last ready-barrier line of every node that logged one.

    Read from rcl's own log files in ``log_dir`` (one per process, written as the lines come).
    """
    last: dict = {}
    for path in sorted(log_dir.glob('*.log')):
        try:
            text = path.read_text(errors='replace')
        except OSError:
            continue
        for line in text.splitlines():
            m = _BARRIER_LINE.search(line)
            if m:
                last[m.group(1)] = m.group(2)
    return [f'{node}: {what}' for node, what in sorted(last.items())]
