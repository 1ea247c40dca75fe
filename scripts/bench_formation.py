#!/usr/bin/env python3
"""Benchmark formation synthesis for team sizes 5, 10, 20, 30 (paper parameters).

For each team size and graph family it records the solve time, the coverage objective, the
largest constraint violation and feasibility; for trees also the closed-form optimum
``pi (n d_sen^2 - (n - 1)(2 d_sen - d_mc)^2)`` and the ratio objective / optimum;
for graphs with cycles the edge-count upper bound ``pi (n d_sen^2 - |E| (2 d_sen - d_mc)^2)``
and its ratio. A warm-start case (a line formation, then one edge added) records how far the
robots move.

Usage: ``python scripts/bench_formation.py --json out/bench_formation.json [--seeds 3]
[--kernel numpy|compiled]``.
Timings on a shared machine are noisy; the median over seeds is reported.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import time
from pathlib import Path
from typing import Dict, List

import numpy as np

from base_station.formation import synthesize_formation
from base_station.formation_objective import tree_coverage_optimum
from base_station.graphs import line_graph
from base_station.instances import add_random_edges, random_tree
from base_station.params import FORMATION_KERNELS, FormationParams

SIZES = (5, 10, 20, 30)
TARGET = np.array([0.0, 25.0])


def graphs(n: int, seed: int) -> Dict[str, np.ndarray]:
    rng = np.random.default_rng(1000 * n + seed)
    return {
        'line': line_graph(n),
        'random_tree': random_tree(n, rng),
        'line_plus_1_edge': add_random_edges(line_graph(n), 1, rng),
        'tree_plus_3_edges': add_random_edges(random_tree(n, rng), 3, rng),
    }


def edge_bound(n: int, edges: int, p: FormationParams) -> float:
    return math.pi * (n * p.d_sen ** 2 - edges * max(0.0, 2 * p.d_sen - p.d_comm) ** 2)


def run(seeds: int, kernel: str = 'compiled') -> dict:
    p = FormationParams(kernel=kernel)
    records: List[dict] = []
    for n in SIZES:
        for seed in range(seeds):
            for name, adj in graphs(n, seed).items():
                res = synthesize_formation(adj, TARGET, p, np.random.default_rng(seed))
                edges = int(adj.sum()) // 2
                rec = {'n': n, 'graph': name, 'seed': seed, 'edges': edges, 'time_s': res.solve_s,
                       'objective': res.objective, 'max_violation': res.max_violation,
                       'feasible': res.feasible}
                if edges == n - 1:
                    opt = tree_coverage_optimum(n, p.d_sen, p.d_comm)
                    rec.update(tree_optimum=opt, ratio=res.objective / opt)
                else:
                    bound = edge_bound(n, edges, p)
                    rec.update(edge_bound=bound, ratio_to_bound=res.objective / bound)
                records.append(rec)
            # Warm start: the line's formation, then one new edge (a typical reconfiguration).
            line = synthesize_formation(line_graph(n), TARGET, p, np.random.default_rng(seed))
            new = add_random_edges(line_graph(n), 1, np.random.default_rng(seed + 77))
            warm = synthesize_formation(new, TARGET, p, np.random.default_rng(seed), initial=line.positions)
            cold = synthesize_formation(new, TARGET, p, np.random.default_rng(seed))
            move = lambda r: float(np.linalg.norm(r.positions - line.positions, axis=1).mean())  # noqa: E731
            records.append({'n': n, 'graph': 'warm_line_plus_1_edge', 'seed': seed, 'edges': n,
                            'time_s': warm.solve_s, 'objective': warm.objective,
                            'max_violation': warm.max_violation, 'feasible': warm.feasible,
                            'mean_move_m': move(warm), 'cold_objective': cold.objective,
                            'cold_mean_move_m': move(cold)})
    summary = []
    for n in SIZES:
        for name in sorted({r['graph'] for r in records}):
            rs = [r for r in records if r['n'] == n and r['graph'] == name]
            row = {'n': n, 'graph': name, 'runs': len(rs),
                   'median_time_s': statistics.median(r['time_s'] for r in rs),
                   'max_time_s': max(r['time_s'] for r in rs),
                   'all_feasible': all(r['feasible'] for r in rs),
                   'max_violation': max(r['max_violation'] for r in rs),
                   'median_objective': statistics.median(r['objective'] for r in rs)}
            if 'ratio' in rs[0]:
                row['tree_optimum'] = rs[0]['tree_optimum']
                row['min_ratio'] = min(r['ratio'] for r in rs)
            if 'ratio_to_bound' in rs[0]:
                row['min_ratio_to_bound'] = min(r['ratio_to_bound'] for r in rs)
            if 'mean_move_m' in rs[0]:
                row['median_mean_move_m'] = statistics.median(r['mean_move_m'] for r in rs)
                row['median_cold_mean_move_m'] = statistics.median(r['cold_mean_move_m'] for r in rs)
            summary.append(row)
    return {'machine': {'python': platform.python_version(), 'processor': platform.processor(),
                        'note': 'shared 2-core machine: timings are noisy'},
            'params': {k: v for k, v in vars(p).items()},
            'summary': summary, 'records': records}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--json', type=Path, required=True, help='output file')
    parser.add_argument('--seeds', type=int, default=3, help='runs per team size and graph')
    parser.add_argument('--kernel', choices=FORMATION_KERNELS, default='compiled',
                        help="the annealing's implementation (FormationParams.kernel)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    out = run(args.seeds, args.kernel)
    out['total_s'] = time.perf_counter() - t0
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    for row in out['summary']:
        extra = ''
        if 'min_ratio' in row:
            extra = f" optimum {row['tree_optimum']:.1f} min ratio {row['min_ratio']:.7f}"
        elif 'min_ratio_to_bound' in row:
            extra = f" min ratio to edge bound {row['min_ratio_to_bound']:.4f}"
        if 'median_mean_move_m' in row:
            extra += f" mean move {row['median_mean_move_m']:.2f} m (cold {row['median_cold_mean_move_m']:.2f} m)"
        print(f"n={row['n']:2d} {row['graph']:22s} t_med {row['median_time_s']:.3f}s t_max {row['max_time_s']:.3f}s "
              f"feasible {row['all_feasible']} viol {row['max_violation']:.1e} "
              f"obj {row['median_objective']:.1f}{extra}")


if __name__ == '__main__':
    main()
