"""One cell of the sweep: a headless run and the rows it adds to the tables.

:func:`run_cell` is what a Dask worker executes. It never raises: a run that fails gives a row
with ``status = 'error'``, the error and its traceback, so the sweep goes on.
"""

from __future__ import annotations

import dataclasses
import os
import time
import traceback
from typing import Any, Dict, List, Optional

import numpy as np

from mtt_bringup.scenario import Scenario, load_scenario
from mtt_bringup.sweep.grid import CENTRALISED, Cell, Grid, run_seed

#: Columns of the runs table, in order (what one cell gives).
RUN_COLUMNS = ('key', 'n', 'sequence', 'seed', 'strategy', 'fusion', 'variant', 'steps', 'mean_ospa',
               'mean_ospa_after_burn_in', 'nmse', 'initial_edge_density', 'final_edge_density', 'max_edge_density', 'reconfigurations',
               'decisions', 'kept', 'kept_reasons', 'near_isolating', 'degradations', 'median_solve_s', 'wall_s', 'cpu_s', 'status', 'error',
               'traceback')
#: Columns of the per-step table.
STEP_COLUMNS = ('key', 'n', 'sequence', 'strategy', 'fusion', 'step', 'team_ospa', 'cardinality_error',
                'truth_count', 'truth_total')


def cell_scenario(grid: Grid, n: int) -> Scenario:
    """The scenario of every run of ``grid`` (``n`` is not used by the scenario: the team size is the engine's)."""
    scenario = load_scenario(grid.scenario_file or None, preset=grid.preset)
    return dataclasses.replace(
        scenario,
        degradation=dataclasses.replace(scenario.degradation, mode='every', every=grid.fault_every),
        reconfig=dataclasses.replace(scenario.reconfig, edge_budget=grid.edge_budget))


def _kept_reason(record: dict) -> Optional[str]:
    """Why a decision kept the configuration (None if it changed it)."""
    if record.get('epoch') != record.get('previous_epoch'):
        return None
    if record.get('unchanged'):
        return 'unchanged'
    status = str(record.get('status', ''))
    return status.split(':')[0] or 'kept'


def run_centralised(grid: Grid, cell: Cell, seed: int) -> dict:
    """The centralised reference of (n, sequence): its run summary's metrics and per-step evaluations.

    The world of the paired runs (same seed), robots kept on their initial formation (no
    reconfiguration), one filter with every robot's scans, evaluated like every robot's estimate.
    """
    from sim_world.evaluation import RunLog, burn_in_steps, summarise
    from sim_world.world import World
    from tracker_node.centralised import CentralisedFilter
    scenario = cell_scenario(grid, cell.n)
    world, central, log = World(scenario, cell.n, seed), CentralisedFilter(scenario.filter), RunLog(scenario)
    for _ in range(grid.steps):
        ws = world.step()
        log.degraded(ws.step, ws.degraded, world.R)
        central.update(ws.measurements)
        log.evaluate(ws.truth, ws.positions, [central.estimate(ws.step, i) for i in range(cell.n)])
    summary = summarise(log.evaluations, burn_in_steps(grid.steps, grid.burn_in))
    summary.update(per_step=[e.to_dict() for e in log.evaluations], degradations=log.degradations)
    return summary


def _blank_row(grid: Grid, cell: Cell) -> Dict[str, Any]:
    row: Dict[str, Any] = {c: None for c in RUN_COLUMNS}
    row.update(key=cell.key, n=cell.n, sequence=cell.sequence, seed=run_seed(grid.base_seed, cell.n, cell.sequence),
               strategy=cell.strategy, fusion=cell.fusion, steps=grid.steps, status='ok', error='', traceback='')
    return row


def failed_result(grid: Grid, cell: Cell, exc: BaseException) -> Dict[str, Any]:
    """The result of a cell whose task never returned (its worker died too often, its result was lost)."""
    row = _blank_row(grid, cell)
    row.update(status='error', error=f'{type(exc).__name__}: {exc}'[:500],
               traceback=''.join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    return {'run': row, 'steps': []}


def run_cell(grid_dict: Dict[str, Any], cell: Cell, fail: bool = False,
             die_marker: Optional[str] = None) -> Dict[str, Any]:
    """Run one cell headless and return ``{'run': row, 'steps': [rows]}``.

    Parameters
    ----------
    grid_dict : dict
        :meth:`Grid.to_dict` (a plain dict travels to a worker unchanged).
    cell : Cell
        The run.
    fail : bool
        Raise inside the run (the sweep's test hook for a failing cell).
    die_marker : str, optional
        The test hook for a dying worker: when this file does not exist yet, create it and end
        the worker's process at once (``os._exit``), so the attempt that runs after it finds the
        file and runs the cell.
    """
    if die_marker is not None and not os.path.exists(die_marker):
        with open(die_marker, 'w', encoding='utf-8') as fh:
            fh.write(f'{cell.key} killed worker pid {os.getpid()}\n')
        os._exit(70)
    from mtt_bringup.engine import HeadlessTeam
    from mtt_bringup.sweep.grid import grid_from_dict
    grid = grid_from_dict({'grid': 'smoke', **grid_dict})
    row = _blank_row(grid, cell)
    seed = row['seed']
    t0, c0 = time.perf_counter(), time.process_time()
    steps: List[dict] = []
    try:
        if fail:
            raise RuntimeError(f'injected failure in cell {cell.key}')
        if cell.strategy == CENTRALISED:
            summary, variant, initial = run_centralised(grid, cell, seed), CENTRALISED, None
            summary.update(reconfigurations=[], final_edge_density=None)
        else:
            team = HeadlessTeam(cell_scenario(grid, cell.n), cell.n, seed, fusion=cell.fusion, strategy=cell.strategy)
            variant, initial = team.station.variant, team.configuration.edge_density
            summary = team.run(grid.steps, burn_in=grid.burn_in).summary
        records = summary['reconfigurations']
        reasons = [r for r in (_kept_reason(rec) for rec in records) if r is not None]
        densities = [float(rec['edge_density']) for rec in records if rec.get('edge_density') is not None]
        solve = [float(rec['solve_s']) for rec in records if rec.get('solve_s') is not None]
        row.update(variant=variant, mean_ospa=summary['mean_ospa'],
                   mean_ospa_after_burn_in=summary['mean_ospa_after_burn_in'], nmse=summary['nmse'],
                   initial_edge_density=initial, final_edge_density=summary.get('final_edge_density', initial),
                   max_edge_density=None if initial is None else max([initial] + densities), reconfigurations=len(records) - len(reasons),
                   decisions=len(records), kept=len(reasons),
                   kept_reasons=','.join(f'{r}:{reasons.count(r)}' for r in sorted(set(reasons))),
                   near_isolating=sum(1 for rec in records if rec.get('near_isolating')),
                   degradations=','.join(f"{d['step']}:{d['robot']}" for d in summary['degradations']),
                   median_solve_s=float(np.median(solve)) if solve else None)
        for e in summary['per_step']:
            card = np.asarray(e['cardinality'], float)
            steps.append({'key': cell.key, 'n': cell.n, 'sequence': cell.sequence, 'strategy': cell.strategy,
                          'fusion': cell.fusion, 'step': int(e['step']), 'team_ospa': float(np.mean(e['ospa'])),
                          'cardinality_error': float(np.mean(np.abs(card - e['truth_count']))),
                          'truth_count': int(e['truth_count']), 'truth_total': int(e['truth_total'])})
    except Exception as exc:   # the sweep records it and goes on
        row.update(status='error', error=f'{type(exc).__name__}: {exc}'[:500], traceback=traceback.format_exc())
        steps = []
    row['wall_s'], row['cpu_s'] = time.perf_counter() - t0, time.process_time() - c0
    return {'run': row, 'steps': steps}


__all__ = ['RUN_COLUMNS', 'STEP_COLUMNS', 'cell_scenario', 'failed_result', 'run_cell']
