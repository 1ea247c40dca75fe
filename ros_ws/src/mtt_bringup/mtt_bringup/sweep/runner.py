"""Run a grid's missing cells on a Dask client, keeping each result the moment it arrives."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, List, Optional

from mtt_bringup.sweep.cell import failed_result, run_cell
from mtt_bringup.sweep.grid import Cell, Grid
from mtt_bringup.sweep.store import ResultStore


@dataclass
class SweepReport:
    """What a sweep did: cells run now, cells found on disk, and the failed ones (key, error)."""

    ran: List[str] = field(default_factory=list)
    reused: List[str] = field(default_factory=list)
    failed: List[tuple] = field(default_factory=list)
    stopped: bool = False


def run_sweep(client, grid: Grid, store: ResultStore, progress: Optional[Callable[[int, int, int], None]] = None,
              stop_after: Optional[int] = None, fail_keys: frozenset = frozenset(),
              kill_keys: frozenset = frozenset()) -> SweepReport:
    """Run every cell of ``grid`` that ``store`` lacks, one Dask task per cell.

    Each result is written by this process as soon as its task finishes, so a sweep that is
    stopped (Ctrl-C, a kill, a lost client) keeps every finished cell, and the same call later
    runs only the rest. A task whose worker dies is rescheduled by the scheduler; one that has
    killed more workers than the scheduler allows (``distributed.scheduler.allowed-failures``,
    ``KilledWorker``), or whose result cannot be fetched, is recorded as a failed cell and the
    sweep goes on.

    Parameters
    ----------
    client : distributed.Client
        Where the cells run.
    grid, store
        The grid and its results folder.
    progress : callable, optional
        ``progress(done, total, failures)`` after each cell (``done`` counts reused cells too).
    stop_after : int, optional
        Stop after this many new cells (cancelling the rest): the tests' interruption.
    fail_keys : set of str
        Cells that raise inside the run (the tests' failing cell).
    kill_keys : set of str
        Cells whose first attempt ends its worker's process (the tests' dying worker; the
        marker files ``.killed-KEY`` in the results folder record the deaths).
    """
    from distributed import as_completed

    cells = grid.cells()
    done = {c.key for c in store.done(cells)}
    report = SweepReport(reused=sorted(done))
    todo: List[Cell] = [c for c in cells if c.key not in done]
    failures = sum(1 for c in cells if c.key in done and store.read(c)['run']['status'] != 'ok')
    if progress is not None:
        progress(len(done), len(cells), failures)
    if not todo:
        return report
    grid_dict = grid.to_dict()
    markers = {k: str(store.folder / f'.killed-{k}') for k in kill_keys}
    futures = {client.submit(run_cell, grid_dict, c, c.key in fail_keys, markers.get(c.key),
                             key=f'cell-{grid.fingerprint()}-{c.key}', pure=False): c for c in todo}
    finished = 0
    pending = as_completed(list(futures))
    try:
        for fut in pending:
            cell = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:     # the task never returned: a killed worker, a lost result
                result = failed_result(grid, cell, exc)
            store.write(cell, result)
            report.ran.append(cell.key)
            if result['run']['status'] != 'ok':
                failures += 1
                report.failed.append((cell.key, result['run']['error']))
            finished += 1
            if progress is not None:
                progress(len(done) + finished, len(cells), failures)
            if stop_after is not None and finished >= stop_after and finished < len(todo):
                report.stopped = True
                break
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()
    return report


__all__ = ['SweepReport', 'run_sweep']
