"""One cell of the sweep: a headless run and the rows it adds to the tables.

:func:`run_cell` is what a Dask worker executes. It never raises: a run that fails gives a row
with ``status = 'error'``, the error and its traceback, so the sweep goes on.
"""

from __future__ import annotations

import dataclasses
import os
import time
import traceback
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mtt_bringup.scenario import Scenario, load_scenario
from mtt_bringup.sweep.grid import CENTRALISED, UNDEGRADED, Cell, Grid, run_seed

#: Columns of the runs table, in order (what one cell gives).
#:
#: ``*_edge_density`` counts the edges of the graph Pi; ``*_support_edge_density`` counts only the
#: edges whose weight in A is above ``base_station.graphs.SUPPORT_TOL`` (:func:`support_density`).
#: ``degradation_magnitude`` [m^2] is the degraded runs' ``degradation.magnitude`` (for the
#: undegraded arm: that of its paired runs). ``degraded_robot_ospa`` and ``other_robots_ospa``
#: are per decision window (:func:`window_ospa`); ``degradation_windows`` lists the windows,
#: ``step:robots:degraded:others``.
RUN_COLUMNS = ('key', 'n', 'sequence', 'seed', 'strategy', 'fusion', 'variant', 'steps', 'mean_ospa',
               'mean_ospa_after_burn_in', 'nmse', 'initial_edge_density', 'final_edge_density', 'max_edge_density',
               'final_support_edge_density', 'max_support_edge_density', 'reconfigurations',
               'decisions', 'kept', 'kept_reasons', 'near_isolating', 'degradation_magnitude', 'degradations',
               'degraded_robot_ospa', 'other_robots_ospa', 'degradation_windows', 'median_solve_s', 'wall_s', 'cpu_s',
               'status', 'error', 'traceback')
#: Columns of the per-step table.
STEP_COLUMNS = ('key', 'n', 'sequence', 'strategy', 'fusion', 'step', 'team_ospa', 'cardinality_error',
                'truth_count', 'truth_total')


def cell_scenario(grid: Grid, n: int, degraded: bool = True) -> Scenario:
    """The scenario of every run of ``grid`` (``n`` is not used by the scenario: the team size is the engine's).

    ``degraded=False`` gives the undegraded arm's: the same scenario with ``degradation.mode: none``.
    """
    scenario = load_scenario(grid.scenario_file or None, preset=grid.preset)
    fault = dict(mode='every' if degraded else 'none', every=grid.fault_every)
    if grid.degradation_magnitude is not None:
        fault['magnitude'] = grid.degradation_magnitude
    return dataclasses.replace(
        scenario,
        degradation=dataclasses.replace(scenario.degradation, **fault),
        reconfig=dataclasses.replace(scenario.reconfig, edge_budget=grid.edge_budget))


def paired_degradations(grid: Grid, n: int, seed: int, steps: int) -> List[Tuple[int, int]]:
    """The ``(step, robot)`` degradations of the degraded runs of (``n``, ``seed``) before ``steps``.

    What the undegraded arm's world would have degraded: the schedule of :func:`cell_scenario`
    drawn from the world's degradation stream (:func:`sim_world.world.world_streams`).
    """
    from sim_world.degradation import DegradationSchedule
    from sim_world.world import world_streams
    schedule = DegradationSchedule(cell_scenario(grid, n).degradation, n, np.random.default_rng(world_streams(seed)[2]))
    return [(k, robot) for k in range(steps) for robot, _ in schedule.events_at(k)]


def window_ospa(per_step: Sequence[dict], events: Sequence[Tuple[int, int]]) -> Tuple[Optional[float], Optional[float], str]:
    """OSPA of the degraded robot and of the others, per decision window.

    A window runs from a step with degradations to the next such step (or to the run's end);
    its degraded robots are those degraded at its first step. At each step of a window the
    degraded robots' mean OSPA and the other robots' mean OSPA are taken (lost robots left out);
    the run's values are their means over every step of every window (so a longer window
    weighs more).

    Parameters
    ----------
    per_step : sequence of dict
        The summary's ``per_step`` entries (``step`` and per-robot ``ospa``, None for a lost robot).
    events : sequence of (step, robot)
        The degradations.

    Returns
    -------
    degraded, others : float or None
        None without degradations (or without other robots).
    windows : str
        ``step:r1+r2:degraded:others`` per window, comma-separated (``nan`` where undefined).
    """
    starts = sorted({int(k) for k, _ in events})
    if not starts:
        return None, None, ''
    ospa = {int(e['step']): e['ospa'] for e in per_step}
    end = max(ospa) + 1 if ospa else 0
    deg_all: List[float] = []
    oth_all: List[float] = []
    parts = []
    for start, stop in zip(starts, starts[1:] + [max(end, starts[-1] + 1)]):
        hit = sorted({int(r) for k, r in events if int(k) == start})
        deg: List[float] = []
        oth: List[float] = []
        for k in range(start, stop):
            row = ospa.get(k)
            if row is None:
                continue
            d = [row[i] for i in hit if i < len(row) and row[i] is not None]
            o = [v for i, v in enumerate(row) if i not in hit and v is not None]
            if d:
                deg.append(float(np.mean(d)))
            if o:
                oth.append(float(np.mean(o)))
        deg_all += deg
        oth_all += oth
        parts.append(f"{start}:{'+'.join(map(str, hit))}:{np.mean(deg) if deg else float('nan'):.6g}:"
                     f"{np.mean(oth) if oth else float('nan'):.6g}")
    return (float(np.mean(deg_all)) if deg_all else None, float(np.mean(oth_all)) if oth_all else None,
            ','.join(parts))


def support_density(weights: np.ndarray, members: int) -> float:
    """Edge density of the support of ``A``: pairs with a weight above ``SUPPORT_TOL``, over ``m (m - 1) / 2``.

    ``members`` is ``m``, the robots in the team (those with an edge of Pi), so the density of
    the support is at most Pi's and equals it when every edge carries weight.
    """
    from base_station.graphs import support
    m = int(members)
    return 0.0 if m < 2 else float(np.triu(support(weights), 1).sum() / (m * (m - 1) / 2))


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
               strategy=cell.strategy, fusion=cell.fusion, steps=grid.steps, status='ok', error='', traceback='',
               degradation_magnitude=grid.degradation_magnitude)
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
        initial_support = None
        if cell.strategy == CENTRALISED:
            summary, variant, initial = run_centralised(grid, cell, seed), CENTRALISED, None
            summary.update(reconfigurations=[], final_edge_density=None)
        else:
            undegraded = cell.strategy == UNDEGRADED
            team = HeadlessTeam(cell_scenario(grid, cell.n, degraded=not undegraded), cell.n, seed, fusion=cell.fusion,
                                strategy='none' if undegraded else cell.strategy)
            variant, initial = team.station.variant, team.configuration.edge_density
            start = team.configuration
            initial_support = support_density(start.weights, int(start.adjacency.any(axis=1).sum()))
            summary = team.run(grid.steps, burn_in=grid.burn_in).summary
        records = summary['reconfigurations']
        reasons = [r for r in (_kept_reason(rec) for rec in records) if r is not None]
        densities = [float(rec['edge_density']) for rec in records if rec.get('edge_density') is not None]
        supports = [support_density(np.asarray(rec['weights'], float), len(rec['team'])) for rec in records
                    if rec.get('weights') is not None and rec.get('team') is not None]
        solve = [float(rec['solve_s']) for rec in records if rec.get('solve_s') is not None]
        if cell.strategy == CENTRALISED:      # one estimate for every robot: no robot apart from the others
            windows: tuple = (None, None, '')
        elif cell.strategy == UNDEGRADED:     # the windows of the paired degraded runs
            windows = window_ospa(summary['per_step'], paired_degradations(grid, cell.n, seed, grid.steps))
        else:
            windows = window_ospa(summary['per_step'], [(d['step'], d['robot']) for d in summary['degradations']])
        row.update(variant=variant, mean_ospa=summary['mean_ospa'],
                   degradation_magnitude=float(cell_scenario(grid, cell.n).degradation.magnitude),
                   mean_ospa_after_burn_in=summary['mean_ospa_after_burn_in'], nmse=summary['nmse'],
                   initial_edge_density=initial, final_edge_density=summary.get('final_edge_density', initial),
                   max_edge_density=None if initial is None else max([initial] + densities),
                   final_support_edge_density=None if initial_support is None else ([initial_support] + supports)[-1],
                   max_support_edge_density=None if initial_support is None else max([initial_support] + supports),
                   reconfigurations=len(records) - len(reasons),
                   decisions=len(records), kept=len(reasons),
                   kept_reasons=','.join(f'{r}:{reasons.count(r)}' for r in sorted(set(reasons))),
                   near_isolating=sum(1 for rec in records if rec.get('near_isolating')),
                   degradations=','.join(f"{d['step']}:{d['robot']}" for d in summary['degradations']),
                   degraded_robot_ospa=windows[0], other_robots_ospa=windows[1], degradation_windows=windows[2],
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


__all__ = ['RUN_COLUMNS', 'STEP_COLUMNS', 'cell_scenario', 'paired_degradations', 'window_ospa', 'support_density',
           'failed_result', 'run_cell']
