#!/usr/bin/env python3
"""Benchmark the fusion rules' tracking quality against the centralised reference, on the same scans.

Every rule of :data:`tracker_node.fusion_rules.RULES` runs as a headless team
(:class:`mtt_bringup.engine.HeadlessTeam`, strategy ``none``: the robots keep their initial
formation and graph), and the centralised reference
(:class:`tracker_node.centralised.CentralisedFilter`, one GM-PHD updated with every robot's scan
by the iterated corrector, same filter parameters) runs on the same world. Robots that do not
move see the same scans whatever the rule (each scan draws from the stream of its (step,
robot), ``World.sensor_rng``), so every row of a scenario and seed is scored on identical data.

Scenarios (``--scenarios``):

* ``paper``: the paper preset (``--steps``, default the preset's 200; its degradation every
  20 steps), n = 5 and 10 (``--sizes``), the initial line formation and line graph with
  Metropolis-Hastings weights, ``L = ceil(n / 2)`` rounds;
* ``grid3x3``: nine static robots on a 3 x 3 lattice of spacing 25 m (the initial formation
  for n = 9), FOV radius 25 m, 0.4 births per step, no degradation, 80 steps, the snake line
  graph, ``L = 5`` rounds;
* ``grid3x3_complete``: the same on the complete graph with uniform weights ``1/9`` (not run by
  default: about 1.5 s per step).

Every team uses ``filter.kernel: compiled``. Per scenario, n and rule (the reference's rule is
``centralised``), over ``--seeds`` seeds (default 8, seeds ``base-seed + s``):

* ``mean_ospa``: OSPA (the scenario's c = 5, p = 1, inside the union of the robots' FOVs)
  averaged over robots, steps ``>= --burn-in`` (default 20) and seeds;
* ``nmse``: cardinality NMSE against the true number of targets in the box
  (:func:`sim_world.evaluation.summarise`), averaged over seeds;
* ``ospa_ratio_to_centralised``: ``mean_ospa`` / the reference's ``mean_ospa`` (1 for it);
* ``ms_per_step``: wall time of one whole step [ms] (world, the n trackers' local updates and
  fusion rounds in one process, or the reference's update, and the evaluation), averaged over
  steps and seeds;
* ``ospa_per_seed``: the per-seed ``mean_ospa`` values (paired by seed across rules).

Example::

    python scripts/bench_quality.py --json out/bench_quality.json
    python scripts/bench_quality.py --json out/q.json --scenarios grid3x3 --seeds 2 --rules gmf
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.scenario import Scenario
from mtt_msgs_py.types import Configuration
from sim_world.evaluation import RunLog, summarise
from sim_world.world import World
from tracker_node import fusion_rules
from tracker_node.centralised import CentralisedFilter

CENTRALISED = 'centralised'
SCENARIOS = ('paper', 'grid3x3', 'grid3x3_complete')
DEFAULT_SCENARIOS = ('paper', 'grid3x3')
GRID_OVERRIDES = {'world': {'steps': 80}, 'sensor': {'fov_radius': 25.0}, 'robots': {'initial_spacing': 25.0},
                  'targets': {'birth_rate': 0.4}, 'degradation': {'mode': 'none'}}


def scenario_of(name: str, steps: Optional[int] = None) -> Scenario:
    """The scenario ``name`` (module docstring), with ``filter.kernel: compiled``."""
    if name not in SCENARIOS:
        raise ValueError(f'scenario: expected one of {SCENARIOS}, got {name!r}')
    d: dict = {'preset': 'paper', 'filter': {'kernel': 'compiled'}}
    if name.startswith('grid3x3'):
        d.update({k: dict(v) for k, v in GRID_OVERRIDES.items()})
    if steps is not None:
        d.setdefault('world', {})['steps'] = int(steps)
    return Scenario.from_dict(d)


def complete_graph(n: int) -> Configuration:
    """The complete graph on ``n`` robots with uniform weights ``1/n`` (epoch 0)."""
    return Configuration(epoch=0, start_step=0, adjacency=(np.ones((n, n)) - np.eye(n)).astype(int),
                         weights=np.full((n, n), 1.0 / n))


def run_team(scenario: Scenario, n: int, seed: int, rule: str, burn_in: int, complete: bool = False) -> dict:
    """One headless team run: its summary's metrics and the mean wall time per step [ms]."""
    team = HeadlessTeam(scenario, n, seed, fusion=rule, strategy='none')
    if complete:
        team.configuration = complete_graph(n)
    steps = scenario.world.steps
    evaluations, wall = [], 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        evaluations.append(team.step().evaluation)
        wall += time.perf_counter() - t0
    s = summarise(evaluations, burn_in)
    return {'mean_ospa': s['mean_ospa_after_burn_in'], 'nmse': s['nmse'], 'ms_per_step': 1e3 * wall / steps}


def run_centralised(scenario: Scenario, n: int, seed: int, burn_in: int) -> dict:
    """The centralised reference on the world of the team runs (same seed, robots on their formation)."""
    world, central, log = World(scenario, n, seed), CentralisedFilter(scenario.filter), RunLog(scenario)
    steps = scenario.world.steps
    wall = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        ws = world.step()
        log.degraded(ws.step, ws.degraded, world.R)
        central.update(ws.measurements)
        log.evaluate(ws.truth, ws.positions, [central.estimate(ws.step, i) for i in range(n)])
        wall += time.perf_counter() - t0
    s = summarise(log.evaluations, burn_in)
    return {'mean_ospa': s['mean_ospa_after_burn_in'], 'nmse': s['nmse'], 'ms_per_step': 1e3 * wall / steps}


def cases(scenarios: Sequence[str], sizes: Sequence[int]) -> List[tuple]:
    """(scenario name, n) pairs: ``paper`` at every size, the grids at n = 9."""
    out = []
    for name in scenarios:
        out.extend((name, n) for n in (sizes if name == 'paper' else (9,)))
    return out


def benchmark(scenarios: Sequence[str], sizes: Sequence[int], rules: Sequence[str], seeds: Sequence[int],
              burn_in: int, steps: Optional[int] = None, log=print,
              on_case: Optional[Callable[[List[Dict]], None]] = None) -> List[Dict]:
    """Rows of the JSON's ``results`` (module docstring), the reference first in each (scenario, n).

    ``on_case`` is called with the rows so far after each (scenario, n) (the script writes them).
    """
    rows = []
    for name, n in cases(scenarios, sizes):
        scenario = scenario_of(name, steps if name == 'paper' else None)
        per_rule: Dict[str, List[dict]] = {}
        for rule in (CENTRALISED, *rules):
            runs = []
            for seed in seeds:
                if rule == CENTRALISED:
                    runs.append(run_centralised(scenario, n, seed, burn_in))
                else:
                    runs.append(run_team(scenario, n, seed, rule, burn_in, complete=name.endswith('_complete')))
                log(f'{name} n={n} {rule} seed {seed}: OSPA {runs[-1]["mean_ospa"]:.3f}, '
                    f'{runs[-1]["ms_per_step"]:.1f} ms/step')
            per_rule[rule] = runs
        ref = float(np.mean([r['mean_ospa'] for r in per_rule[CENTRALISED]]))
        for rule, runs in per_rule.items():
            mean_ospa = float(np.mean([r['mean_ospa'] for r in runs]))
            rows.append({'scenario': name, 'n': n, 'rule': rule, 'mean_ospa': mean_ospa,
                         'nmse': float(np.mean([r['nmse'] for r in runs])),
                         'ospa_ratio_to_centralised': mean_ospa / ref,
                         'ms_per_step': float(np.mean([r['ms_per_step'] for r in runs])),
                         'ospa_per_seed': [r['mean_ospa'] for r in runs]})
        if on_case is not None:
            on_case(rows)
    return rows


def table(rows: Sequence[Dict]) -> str:
    """The rows as a Markdown table (what the README's "Tracking quality" shows)."""
    lines = ['| scenario | n | rule | mean OSPA | ratio to centralised | NMSE | ms per step |',
             '|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['n']} | {r['rule']} | {r['mean_ospa']:.3f} | "
                     f"{r['ospa_ratio_to_centralised']:.3f} | {r['nmse']:.3f} | {r['ms_per_step']:.1f} |")
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--json', required=True, help='output file (parent folders are created)')
    parser.add_argument('--scenarios', nargs='+', choices=SCENARIOS, default=list(DEFAULT_SCENARIOS))
    parser.add_argument('--sizes', nargs='+', type=int, default=[5, 10], help='team sizes of the paper scenario')
    parser.add_argument('--rules', nargs='+', choices=fusion_rules.RULES, default=list(fusion_rules.RULES),
                        help='fusion rules (default every entry of tracker_node.fusion_rules.RULES)')
    parser.add_argument('--seeds', type=int, default=8, help='seeds per scenario (default 8)')
    parser.add_argument('--base-seed', type=int, default=15000, help='first seed (default 15000)')
    parser.add_argument('--burn-in', type=int, default=20, help='steps left out of the mean OSPA (default 20)')
    parser.add_argument('--steps', type=int, default=None, help="steps of the paper scenario (default the preset's)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f'--seeds: must be >= 1, got {args.seeds}')
    if any(n < 1 for n in args.sizes):
        parser.error(f'--sizes: must be >= 1, got {args.sizes}')
    if args.burn_in < 0:
        parser.error(f'--burn-in: must be >= 0, got {args.burn_in}')
    if args.steps is not None and args.steps <= args.burn_in:
        parser.error(f'--steps: must exceed --burn-in ({args.burn_in}), got {args.steps}')
    seeds = [args.base_seed + s for s in range(args.seeds)]
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    config = {'scenarios': list(args.scenarios), 'sizes': list(args.sizes), 'seeds': seeds, 'burn_in': args.burn_in,
              'steps': args.steps, 'kernel': 'compiled', 'strategy': 'none'}

    def write(rows: List[Dict]) -> None:
        # after every (scenario, n): a long run that is stopped keeps the cases it finished
        path.write_text(json.dumps({'results': rows, 'config': config}, indent=2) + '\n')

    rows = benchmark(args.scenarios, args.sizes, args.rules, seeds, args.burn_in, args.steps,
                     log=lambda msg: print(msg, file=sys.stderr, flush=True), on_case=write)
    write(rows)
    print(table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
