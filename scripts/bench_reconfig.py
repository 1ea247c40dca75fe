#!/usr/bin/env python3
"""Benchmark configuration generation (branch and bound vs exhaustive enumeration) and formation synthesis.

For n = 5, 10, 20, 30, alpha = 1, 3, 5, e = 1 (and e = 2 at n = 10, 20), from a line graph with one
degraded robot (index n // 3, covariances 20x larger), random T-GC covariances from a seeded
generator: time to proven optimality of each variant, nodes, gap, the time at which the final
incumbent was found, and in the same run the time of exhaustive enumeration over all candidate
graphs (additions only: removals never help). Enumerations longer than ``--enum-max-s`` stop
early and report ``enumeration_s`` extrapolated (first SDP, which includes cvxpy's compilation,
plus the mean time of the others; ``enumeration_complete`` false). Machine load makes every
timing noisy.

``max_alpha`` is raised to the benchmark's alpha so the cap does not change the instance.

Every row says whether it is ``proven`` (gap <= PROVEN_GAP, 1e-6); the JSON's top level and the
printed summary count the ``proven`` and ``unproven`` rows and list the unproven ones, so that one
failed instance cannot hide in a median, and the exit status is 1 when a row is unproven or
disagrees with a complete enumeration. ``--sweep`` is the regression sweep: n = 30, alpha 1, 3, 5,
seeds 0-19, every variant, e = 1, no formation (about 10 minutes on 2 cores); the enumeration
oracle runs in it only with ``--enumerate`` (about 400 s a row at n = 30).

Usage: scripts/bench_reconfig.py --json out/bench_reconfig.json [--sizes 30 --alphas 3 --variants X
--no-enumeration --no-e2 --seeds 0,1,2 or 0-19 --formation-sizes ''] | --sweep [--enumerate]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from base_station.branch_and_bound import PROVEN_GAP, generate_configuration
from base_station.enumeration import enumerate_configurations
from base_station.graphs import line_graph, non_edges
from base_station.instances import random_covariances
from base_station.params import FormationParams, ReconfigParams

VARIANTS = ('rcgmc', 'rcamc', 'tcamc', 'tcgmc')


def bench_case(variant: str, n: int, alpha: int, e: int, seed: int, enum_max_s: float, time_limit: float,
               enumerate_: bool) -> dict:
    rng = np.random.default_rng(seed)
    degraded = n // 3
    covs = random_covariances(rng, n, alpha, degraded)
    adj = line_graph(n)
    params = ReconfigParams(edge_budget=e, time_limit_s=time_limit, max_alpha=max(alpha, 1))
    res = generate_configuration(variant, covs, adj, degraded, params)
    row = {'variant': variant, 'n': n, 'alpha': alpha, 'e': e, 'seed': seed, 'solve_s': res.solve_s,
           'nodes': res.nodes, 'gap': res.gap, 'status': res.status, 'objective': res.objective,
           'incumbent_s': res.heuristic_s, 'added': res.added, 'proven': res.proven,
           'retried_solves': res.retried, 'failed_solves': res.failed, 'inaccurate_solves': res.inaccurate,
           'enumeration_s': None, 'enumeration_complete': None, 'enumeration_objective': None}
    if enumerate_:
        m = len(non_edges(adj))
        total = sum(math.comb(m, k) for k in range(e + 1))
        ref = enumerate_configurations(variant, covs, adj, degraded, params, additions_only=True,
                                       time_limit_s=enum_max_s)
        complete = ref.evaluated == total
        row.update({'enumeration_complete': complete, 'enumeration_graphs': total,
                    # Extrapolation: the first SDP (with cvxpy's compilation) plus the mean of the others.
                    'enumeration_s': ref.solve_s if complete else (
                        ref.first_solve_s + (ref.solve_s - ref.first_solve_s) / (ref.evaluated - 1) * (total - 1)
                        if ref.evaluated > 1 else None),
                    'enumeration_evaluated': ref.evaluated,
                    'enumeration_objective': ref.objective if complete else None})
        if complete:
            row['matches_enumeration'] = bool(abs(ref.objective - res.objective) <= 1e-6 * max(abs(ref.objective), 1e-12))
    return row


def bench_formation(n: int, seed: int) -> dict:
    from base_station.formation import synthesize_formation
    adj = line_graph(n)
    adj[0, n // 2] = adj[n // 2, 0] = True
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    res = synthesize_formation(adj, np.array([0.0, 10.0]), FormationParams(), rng)
    return {'n': n, 'seed': seed, 'solve_s': time.perf_counter() - t0, 'max_violation': res.max_violation,
            'feasible': bool(res.feasible), 'objective': res.objective}


def parse_ints(text: str) -> list:
    """``'0,1,2'`` or ``'0-19'`` (inclusive ranges may be mixed with single values) -> list of int."""
    out: list = []
    for part in (p for p in text.split(',') if p):
        lo, _, hi = part.partition('-')
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


def tally(results: list) -> dict:
    """Counts of proven and unproven rows (the unproven listed) and of disagreements with the oracle."""
    unproven = [{k: r[k] for k in ('variant', 'n', 'alpha', 'e', 'seed', 'gap', 'status')}
                for r in results if not r['proven']]
    checked = [r for r in results if r.get('matches_enumeration') is not None]
    mismatched = [{k: r[k] for k in ('variant', 'n', 'alpha', 'e', 'seed', 'objective', 'enumeration_objective')}
                  for r in checked if not r['matches_enumeration']]
    return {'rows': len(results), 'proven': len(results) - len(unproven), 'unproven': len(unproven),
            'unproven_rows': unproven, 'enumeration_checked': len(checked),
            'enumeration_mismatches': len(mismatched), 'mismatched_rows': mismatched,
            'proven_gap': PROVEN_GAP}


def format_tally(results: list, counts: dict) -> str:
    """The printed summary: per variant and alpha the rows, proven count, median and max time; then the counts."""
    lines = []
    for v in dict.fromkeys(r['variant'] for r in results):
        for key in dict.fromkeys((r['n'], r['alpha'], r['e']) for r in results if r['variant'] == v):
            rows = [r for r in results if r['variant'] == v and (r['n'], r['alpha'], r['e']) == key]
            t = sorted(r['solve_s'] for r in rows)
            lines.append(f"{v:6s} n {key[0]:3d} alpha {key[1]} e {key[2]}: {len(rows)} rows, "
                         f"{sum(r['proven'] for r in rows)} proven, solve median {t[len(t) // 2]:.2f} s, "
                         f"max {t[-1]:.2f} s")
    lines.append(f"rows {counts['rows']}: proven {counts['proven']}, unproven {counts['unproven']} "
                 f"(gap > {PROVEN_GAP:g}); enumeration checked {counts['enumeration_checked']}, "
                 f"mismatches {counts['enumeration_mismatches']}")
    for r in counts['unproven_rows']:
        lines.append(f"  not proven: {r['variant']} n {r['n']} alpha {r['alpha']} e {r['e']} seed {r['seed']}: "
                     f"gap {r['gap']:.3g}, {r['status']}")
    for r in counts['mismatched_rows']:
        lines.append(f"  disagrees with the enumeration: {r['variant']} n {r['n']} alpha {r['alpha']} e {r['e']} "
                     f"seed {r['seed']}: {r['objective']} vs {r['enumeration_objective']}")
    return '\n'.join(lines)


def main(argv: list | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', required=True, help='output path')
    ap.add_argument('--sizes', default='5,10,20,30')
    ap.add_argument('--alphas', default='1,3,5')
    ap.add_argument('--variants', default=','.join(VARIANTS))
    ap.add_argument('--seeds', default='0', help="e.g. '0,1,2' or '0-19'")
    ap.add_argument('--enum-max-s', type=float, default=400.0, help='cap per enumeration [s]')
    ap.add_argument('--time-limit', type=float, default=600.0, help='branch-and-bound time limit [s]')
    ap.add_argument('--no-enumeration', action='store_true')
    ap.add_argument('--no-e2', action='store_true')
    ap.add_argument('--formation-sizes', default='5,10,20,30')
    ap.add_argument('--sweep', action='store_true',
                    help='regression sweep: n = 30, alpha 1,3,5, seeds 0-19, every variant, e = 1, no formation, '
                         'no enumeration unless --enumerate (overrides --sizes/--alphas/--seeds/--formation-sizes)')
    ap.add_argument('--enumerate', action='store_true', help='with --sweep: run the enumeration oracle too')
    args = ap.parse_args(argv)
    if args.sweep:
        args.sizes, args.alphas, args.seeds, args.formation_sizes = '30', '1,3,5', '0-19', ''
        args.no_e2, args.no_enumeration = True, not args.enumerate
    sizes = parse_ints(args.sizes)
    alphas = parse_ints(args.alphas)
    variants = [v for v in args.variants.split(',') if v]
    seeds = parse_ints(args.seeds)
    cases = [(v, n, a, 1) for n in sizes for a in alphas for v in variants]
    if not args.no_e2:
        cases += [(v, n, 3, 2) for n in sizes if n in (10, 20) for v in variants]
    out = {'machine': {'cpus': os.cpu_count(), 'loadavg_start': os.getloadavg()}, 'results': [], 'formation': []}
    for v, n, a, e in cases:
        for seed in seeds:
            row = bench_case(v, n, a, e, seed, args.enum_max_s, args.time_limit,
                             not args.no_enumeration and not (e == 2 and n > 10))
            out['results'].append(row)
            print(json.dumps({k: row[k] for k in ('variant', 'n', 'alpha', 'e', 'seed', 'solve_s', 'enumeration_s',
                                                   'nodes', 'gap', 'proven', 'status', 'incumbent_s')}), flush=True)
            out.update(tally(out['results']))
            with open(args.json, 'w') as fh:
                json.dump(out, fh, indent=1)
    for n in parse_ints(args.formation_sizes):
        for seed in seeds:
            try:
                row = bench_formation(n, seed)
            except ImportError as exc:
                row = {'n': n, 'error': str(exc)}
            out['formation'].append(row)
            print(json.dumps(row), flush=True)
    out['machine']['loadavg_end'] = os.getloadavg()
    counts = tally(out['results'])
    out.update(counts)
    with open(args.json, 'w') as fh:
        json.dump(out, fh, indent=1)
    if out['results']:
        print(format_tally(out['results'], counts), flush=True)
    return 1 if counts['unproven'] or counts['enumeration_mismatches'] else 0


if __name__ == '__main__':
    sys.exit(main())
