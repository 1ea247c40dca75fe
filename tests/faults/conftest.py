"""Helpers of the fault tests that kill a node from outside: the killer and the shared-memory check."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from mtt_bringup.orchestration import run_team


def _progress(folder: Path) -> int:
    try:
        return int((folder / 'progress').read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def kill_at(folder: Path, label: str, at: int, log: dict, stop: threading.Event) -> None:
    """Once ``at`` steps are done, SIGKILL the node ``label`` (its pid from ``pids.json``)."""
    while not stop.is_set() and _progress(folder) < at:
        time.sleep(0.005)
    if stop.is_set():
        return
    pid = json.loads((folder / 'pids.json').read_text())[label]
    os.kill(pid, signal.SIGKILL)
    log['killed'] = (time.monotonic(), _progress(folder), pid)


def _run_with_kill(run, label: str, at: int, timeout_s: float) -> tuple:
    """Run the team while a thread kills ``label`` at ``at`` steps; ``(summary, log, wall)``."""
    log: dict = {}
    stop = threading.Event()
    killer = threading.Thread(target=kill_at, args=(run.out_dir, label, at, log, stop), daemon=True)
    killer.start()
    start = time.monotonic()
    try:
        summary = run_team(run, timeout_s=timeout_s)
    finally:
        stop.set()
        killer.join(timeout=5)
    return summary, log, time.monotonic() - start


@pytest.fixture
def run_with_kill():
    """``run_with_kill(run, label, at, timeout_s)``: run the team while a thread SIGKILLs the
    node ``label`` once ``at`` steps are done; returns ``(summary, log, wall)``, ``log['killed']``
    = (time, steps done at the kill, pid)."""
    return _run_with_kill
