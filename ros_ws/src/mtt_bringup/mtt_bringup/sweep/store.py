"""Where a sweep keeps its results: one file per finished cell, written atomically, and the tables.

Layout of a sweep folder::

    grid.yaml          the grid (a restart with another grid in the same folder is refused)
    cells/<key>.json   one finished cell: {"run": row, "steps": [rows]}
    runs.parquet       one row per cell (built from cells/ at the end of every sweep)
    steps.parquet      per step: team-mean OSPA and cardinality error

A cell file appears complete or not at all (written to a temporary name in the same folder,
flushed, then renamed), so a sweep killed at any moment loses at most the runs in flight. A cell
file whose row lacks a column of today's runs table (written before the column existed) counts
as missing: the sweep runs that cell again rather than leave its new columns empty.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Dict, Iterable, List

import yaml

from mtt_bringup.sweep.cell import RUN_COLUMNS, STEP_COLUMNS

#: Integer columns of the runs table.
INT_RUN_COLUMNS = ('n', 'sequence', 'seed', 'steps', 'reconfigurations', 'decisions', 'kept', 'near_isolating')
from mtt_bringup.sweep.grid import Cell, Grid


class StoreError(RuntimeError):
    """The folder holds another grid's results, or cannot be written."""


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    with open(tmp, 'w', encoding='utf-8') as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class ResultStore:
    """The results of one grid in ``folder`` (created if needed).

    Parameters
    ----------
    folder : path
        The sweep folder.
    grid : Grid
        The grid; its :meth:`Grid.fingerprint` must match the one the folder was started with.

    Raises
    ------
    StoreError
        The folder was started with a grid whose fixed settings (steps, preset, seed, magnitude, ...) differ.
    """

    def __init__(self, folder: Path, grid: Grid) -> None:
        self.folder = Path(folder)
        self.cells_dir = self.folder / 'cells'
        try:
            self.cells_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f'--out: cannot create {str(self.folder)!r} ({exc.strerror or exc})') from None
        marker = self.folder / 'grid.yaml'
        record = {'fingerprint': grid.fingerprint(), 'grid': grid.to_dict()}
        if marker.exists():
            old = yaml.safe_load(marker.read_text(encoding='utf-8')) or {}
            if old.get('fingerprint') != record['fingerprint']:
                raise StoreError(f'--out: {str(self.folder)!r} holds results of another grid '
                                 '(steps, preset, seed, fault period or degradation magnitude differ: '
                                 f"{old.get('grid')!r}); use another folder")
        _atomic_write(marker, yaml.safe_dump(record, sort_keys=False))
        self.grid = grid

    def path(self, cell: Cell) -> Path:
        """The file of ``cell``."""
        return self.path_of(cell.key)

    def path_of(self, key: str) -> Path:
        """The file of the cell named ``key``."""
        return self.cells_dir / f'{key}.json'

    def done(self, cells: Iterable[Cell]) -> List[Cell]:
        """The cells of ``cells`` that have a result (ok or error) on disk with every column of the runs table."""
        return [c for c in cells if self.path(c).exists() and not self.stale(c)]

    def stale(self, cell: Cell) -> bool:
        """True when ``cell``'s stored row lacks a column of :data:`~mtt_bringup.sweep.cell.RUN_COLUMNS`."""
        try:
            run = self.read(cell)['run']
        except (OSError, ValueError, KeyError, TypeError):
            return True
        return not set(RUN_COLUMNS) <= set(run)

    def write(self, cell: Cell, result: Dict[str, Any]) -> None:
        """Keep one finished cell (atomically)."""
        run = {k: _jsonable(v) for k, v in result['run'].items()}
        _atomic_write(self.path(cell), json.dumps({'run': run, 'steps': result['steps']}, sort_keys=True))

    def read(self, cell: Cell) -> Dict[str, Any]:
        """The stored result of ``cell``."""
        return json.loads(self.path(cell).read_text(encoding='utf-8'))

    def tables(self, cells: Iterable[Cell]):
        """``(runs, steps)`` pandas DataFrames of the stored ``cells``, in the cells' order."""
        import pandas as pd
        runs, steps = [], []
        for cell in self.done(cells):
            res = self.read(cell)
            runs.append(res['run'])
            steps.extend(res['steps'])
        runs_df = pd.DataFrame(runs, columns=list(RUN_COLUMNS))
        # nullable integers: a failed cell has no counts, and the column keeps its type
        return (runs_df.astype({c: 'Int64' for c in INT_RUN_COLUMNS}), pd.DataFrame(steps, columns=list(STEP_COLUMNS)))

    def write_tables(self, cells: Iterable[Cell]) -> tuple:
        """Write ``runs.parquet`` and ``steps.parquet`` (atomically); returns their paths."""
        runs, steps = self.tables(list(cells))
        out = []
        for name, df in (('runs', runs), ('steps', steps)):
            path = self.folder / f'{name}.parquet'
            tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
            df.to_parquet(tmp, index=False)
            os.replace(tmp, path)
            out.append(path)
        return tuple(out)


__all__ = ['ResultStore', 'StoreError']
