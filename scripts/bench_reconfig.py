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

``--decisions PATH`` benchmarks recorded decisions instead: the inputs the base station's
``observe`` handed to its strategy in real paper-preset runs (T-GC covariances, current graph and
weights, degraded robot, positions, the formation's target centroid), written to the ``.npz`` file
``PATH`` by the headless engine first if it does not exist (``--record-seeds``, ``--record-steps``,
``--record-every``, n = ``--record-n``; strategies tc and rc, fusions gmf and amf). Per decision:
``solve_s``, ``formation_s``, ``total_s``, ``proven``, ``nodes``, the chosen edges and objective;
medians per variant and over all; ``--baseline-rev REV`` also times the base station of git
revision ``REV`` on the same decisions in the same run (a separate interpreter on that revision's
``base_station``) and gives the ratios and whether both chose the same edges.

Usage: scripts/bench_reconfig.py --json out/bench_reconfig.json [--sizes 30 --alphas 3 --variants X
--no-enumeration --no-e2 --seeds 0,1,2 or 0-19 --formation-sizes ''] | --sweep [--enumerate]
| --decisions out/paper_decisions_n30.npz [--baseline-rev HEAD~1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from typing import Optional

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


#: The strategies and fusions of the recorded decisions (their variants: tcgmc, rcgmc, tcamc, rcamc).
RECORD_STRATEGIES = ('tc', 'rc')
RECORD_FUSIONS = ('gmf', 'amf')


def record_decisions(path: str, seeds: list, steps: int, every: int, n: int = 30) -> dict:
    """Run the headless engine (preset ``paper``, ``n`` robots, a degradation every ``every`` steps)
    for every strategy in RECORD_STRATEGIES, fusion in RECORD_FUSIONS and seed, and write what the
    base station's ``observe`` handed to its strategy at each decision to the ``.npz`` file ``path``.

    Per decision ``d``: ``covs_d`` (n, alpha, 4, 4), ``adjacency_d`` and ``weights_d`` (the
    configuration in force), ``positions_d`` (n, 3) and ``centroid_d`` (2,) (the formation's start
    and target), ``trace_d`` (n,); ``meta`` is a JSON list (variant, seed, step, degraded robot,
    alpha and what the run's own solve chose and took), ``params`` the scenario's reconfig and
    formation sections. Returns the file's contents as ``load_decisions`` does.
    """
    from mtt_bringup.engine import HeadlessTeam
    from mtt_bringup.scenario import Scenario

    scenario = Scenario.from_dict({'preset': 'paper', 'degradation': {'mode': 'every', 'every': int(every)}})
    arrays: dict = {}
    meta: list = []
    for strategy in RECORD_STRATEGIES:
        for fusion in RECORD_FUSIONS:
            for seed in seeds:
                team = HeadlessTeam(scenario, n, seed, fusion=fusion, strategy=strategy)
                observe = team.station.observe

                def capture(step, qualities, estimates, positions, *args, _observe=observe, _team=team,
                            _run=(strategy, fusion, seed), **kwargs):
                    prev = _team.station.configuration
                    decision = _observe(step, qualities, estimates, positions, *args, **kwargs)
                    rec = None if decision is None else decision.record
                    if rec is not None and rec.get('alpha', 0) > 0:  # alpha = 0: no MISDP was solved
                        d = len(meta)
                        arrays[f'covs_{d}'] = np.asarray(rec['covariances'], float)
                        arrays[f'adjacency_{d}'] = prev.adjacency.copy()
                        arrays[f'weights_{d}'] = prev.weights.copy()
                        arrays[f'positions_{d}'] = np.asarray(positions, float).copy()
                        by_robot = {e.robot: e for e in estimates}
                        own = by_robot[rec['robot']].tgcs
                        centroid = (own.means[:, :2].mean(axis=0) if len(own)
                                    else np.asarray(positions, float)[:, :2].mean(axis=0))
                        arrays[f'centroid_{d}'] = np.asarray(centroid, float)
                        arrays[f'trace_{d}'] = np.array([_team.station._trace.get(i, np.inf)
                                                         for i in range(_team.n)])
                        meta.append({'strategy': _run[0], 'fusion': _run[1], 'seed': int(_run[2]),
                                     'variant': rec['variant'], 'step': int(step), 'robot': int(rec['robot']),
                                     'alpha': int(rec['alpha']), 'padded': rec['padded'],
                                     'run_status': rec['status'], 'run_added': rec.get('added'),
                                     'run_objective': rec.get('objective'), 'run_solve_s': rec.get('solve_s'),
                                     'run_formation_s': rec.get('formation_s'), 'run_proven': rec.get('proven')})
                        print(json.dumps({k: meta[-1][k] for k in ('variant', 'seed', 'step', 'alpha', 'run_solve_s',
                                                                     'run_formation_s', 'run_proven')}), flush=True)
                    return decision

                team.station.observe = capture
                team.run(steps)
    params = {'reconfig': _fields(scenario.reconfig), 'formation': _fields(scenario.formation), 'n': int(n),
              'seeds': [int(s) for s in seeds], 'steps': int(steps), 'every': int(every)}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), params=np.array(json.dumps(params)), **arrays)
    return load_decisions(path)


def _fields(obj) -> dict:
    import dataclasses
    return {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v)
            for f in dataclasses.fields(obj)}


def load_decisions(path: str) -> dict:
    """``{'params': dict, 'decisions': [dict of the arrays and meta of each decision]}`` of a
    :func:`record_decisions` file."""
    with np.load(path) as z:
        meta = json.loads(str(z['meta']))
        params = json.loads(str(z['params']))
        decisions = []
        for d, m in enumerate(meta):
            row = dict(m)
            for key in ('covs', 'adjacency', 'weights', 'positions', 'centroid', 'trace'):
                row[key] = z[f'{key}_{d}']
            decisions.append(row)
    return {'params': params, 'decisions': decisions}


def time_decisions(path: str, formation: bool = True) -> list:
    """Solve every recorded decision of ``path`` with the base station on ``sys.path`` and
    synthesise the formation of its new graph (warm-started from the recorded positions, as
    ``BaseStation.observe`` does); one row per decision."""
    from base_station.formation import synthesize_formation

    data = load_decisions(path)
    rp = ReconfigParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in data['params']['reconfig'].items()})
    # Only the fields this revision's FormationParams knows (a file recorded by a later revision
    # may name more; their defaults are the recorded values).
    known = {f.name for f in dataclasses.fields(FormationParams)}
    fp = FormationParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in data['params']['formation'].items()
                            if k in known})
    rows = []
    for d, dec in enumerate(data['decisions']):
        adj = dec['adjacency'].astype(bool)
        c0 = time.process_time()
        res = generate_configuration(dec['variant'], list(dec['covs']), adj, dec['robot'], rp,
                                     current_weights=dec['weights'])
        row = {'decision': d, 'variant': dec['variant'], 'seed': dec['seed'], 'step': dec['step'],
               'alpha': dec['alpha'], 'solve_s': res.solve_s, 'solve_cpu_s': time.process_time() - c0,
               'nodes': res.nodes, 'proven': res.proven,
               'gap': res.gap, 'status': res.status, 'objective': res.objective, 'added': res.added,
               'formation_s': None, 'formation_cpu_s': None, 'formation_feasible': None, 'formation_objective': None}
        if formation and res.ok and res.added:
            rng = np.random.default_rng([dec['seed'], dec['step']])
            t0, c0 = time.perf_counter(), time.process_time()
            fres = synthesize_formation(res.adjacency, dec['centroid'], fp, rng, initial=dec['positions'])
            row.update({'formation_s': time.perf_counter() - t0, 'formation_cpu_s': time.process_time() - c0,
                        'formation_feasible': bool(fres.feasible), 'formation_objective': fres.objective,
                        'formation_violation': fres.max_violation, 'formation_message': fres.message})
        row['total_s'] = row['solve_s'] + (row['formation_s'] or 0.0)
        row['total_cpu_s'] = row['solve_cpu_s'] + (row['formation_cpu_s'] or 0.0)
        rows.append(row)
        print(json.dumps({k: row[k] for k in ('decision', 'variant', 'alpha', 'solve_s', 'formation_s', 'total_s',
                                               'nodes', 'proven', 'added')}), flush=True)
    return rows


def baseline_rows(path: str, rev: str, formation: bool = True) -> list:
    """:func:`time_decisions` with the ``base_station`` package of git revision ``rev`` (exported to
    a temporary directory and put first on ``PYTHONPATH`` of a separate interpreter)."""
    import subprocess
    import tempfile

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory() as tmp:
        pkg = 'ros_ws/src/base_station'
        archive = subprocess.run(['git', '-C', root, 'archive', rev, pkg], check=True, capture_output=True).stdout
        subprocess.run(['tar', '-x', '-C', tmp], input=archive, check=True)
        out = os.path.join(tmp, 'rows.json')
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [os.path.join(tmp, pkg)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
        cmd = [sys.executable, os.path.abspath(__file__), '--json', out, '--time-decisions', path]
        if not formation:
            cmd.append('--no-formation')
        subprocess.run(cmd, check=True, env=env)
        with open(out) as fh:
            return json.load(fh)['decisions']


def _median(values: list) -> Optional[float]:
    v = sorted(x for x in values if x is not None)
    return float(np.median(v)) if v else None


def summarise_decisions(rows: list, base: Optional[list] = None) -> dict:
    """Medians of solve, formation and total time over all, per strategy (``tc``, ``rc``) and per
    variant; proven counts; with
    ``base`` (the same decisions on another revision) its medians, the medians of the per-decision
    ratios and the decisions whose chosen edges differ."""
    out: dict = {}
    groups = {'all': rows}
    # per strategy (the variant's MISDP family, RECORD_STRATEGIES), then per variant
    for strategy in dict.fromkeys(r['variant'][:2] for r in rows):
        groups[strategy] = [r for r in rows if r['variant'][:2] == strategy]
    for v in dict.fromkeys(r['variant'] for r in rows):
        groups[v] = [r for r in rows if r['variant'] == v]
    for name, grp in groups.items():
        ids = {r['decision'] for r in grp}
        entry = {'decisions': len(grp), 'proven': sum(bool(r['proven']) for r in grp),
                 'median_solve_s': _median([r['solve_s'] for r in grp]),
                 'median_formation_s': _median([r['formation_s'] for r in grp]),
                 'median_total_s': _median([r['total_s'] for r in grp]),
                 'max_total_s': max(r['total_s'] for r in grp),
                 'median_solve_cpu_s': _median([r.get('solve_cpu_s') for r in grp]),
                 'median_formation_cpu_s': _median([r.get('formation_cpu_s') for r in grp]),
                 'median_total_cpu_s': _median([r.get('total_cpu_s') for r in grp])}
        if base is not None:
            b = [r for r in base if r['decision'] in ids]
            bmap = {r['decision']: r for r in b}
            entry.update({'baseline_median_solve_s': _median([r['solve_s'] for r in b]),
                          'baseline_median_formation_s': _median([r['formation_s'] for r in b]),
                          'baseline_median_total_s': _median([r['total_s'] for r in b]),
                          'baseline_median_formation_cpu_s': _median([r.get('formation_cpu_s') for r in b]),
                          'baseline_median_total_cpu_s': _median([r.get('total_cpu_s') for r in b]),
                          'median_formation_ratio': _median([r['formation_s'] / bmap[r['decision']]['formation_s']
                                                             for r in grp if r['formation_s']
                                                             and bmap[r['decision']]['formation_s']]),
                          'max_formation_objective_rel_diff': max(
                              [abs(r['formation_objective'] - bmap[r['decision']]['formation_objective'])
                               / max(abs(r['formation_objective']), 1e-12) for r in grp
                               if r['formation_objective'] is not None
                               and bmap[r['decision']]['formation_objective'] is not None] or [0.0]),
                          'baseline_proven': sum(bool(r['proven']) for r in b),
                          'median_total_ratio': _median([r['total_s'] / bmap[r['decision']]['total_s'] for r in grp]),
                          'median_solve_ratio': _median([r['solve_s'] / bmap[r['decision']]['solve_s'] for r in grp]),
                          'different_edges': [r['decision'] for r in grp
                                              if sorted(map(list, r['added'])) != sorted(map(list, bmap[r['decision']]['added']))],
                          'max_objective_rel_diff': max(abs(r['objective'] - bmap[r['decision']]['objective'])
                                                        / max(abs(r['objective']), 1e-12) for r in grp)})
        out[name] = entry
    return out


def format_decisions(summary: dict) -> str:
    lines = []
    for name, e in summary.items():
        line = (f"{name:6s}: {e['decisions']} decisions, {e['proven']} proven, median solve "
                f"{e['median_solve_s']:.3f} s + formation {e['median_formation_s'] or 0:.3f} s, median total "
                f"{e['median_total_s']:.3f} s (max {e['max_total_s']:.2f} s); CPU: solve "
                f"{e['median_solve_cpu_s'] or 0:.3f} s, formation {e['median_formation_cpu_s'] or 0:.3f} s, total "
                f"{e['median_total_cpu_s'] or 0:.3f} s")
        if 'baseline_median_total_s' in e:
            line += (f"; baseline {e['baseline_median_solve_s']:.3f} + {e['baseline_median_formation_s'] or 0:.3f}, "
                     f"total {e['baseline_median_total_s']:.3f} s, {e['baseline_proven']} proven; median ratio "
                     f"{e['median_total_ratio']:.3f} (solve {e['median_solve_ratio']:.3f}); different edges "
                     f"{e['different_edges']}, max objective diff {e['max_objective_rel_diff']:.2g}; formation "
                     f"ratio {e['median_formation_ratio'] or 0:.3f}, baseline CPU formation "
                     f"{e['baseline_median_formation_cpu_s'] or 0:.3f} s, total {e['baseline_median_total_cpu_s'] or 0:.3f} s, "
                     f"max formation objective diff {e['max_formation_objective_rel_diff']:.2g}")
        lines.append(line)
    return '\n'.join(lines)


def run_decisions(args: argparse.Namespace) -> int:
    """``--decisions``: record if needed, time (and the baseline), write the JSON, print the medians.
    Exit status 1 when a decision is not proven."""
    if not os.path.exists(args.decisions):
        record_decisions(args.decisions, parse_ints(args.record_seeds), args.record_steps, args.record_every,
                         args.record_n)
    data = load_decisions(args.decisions)
    out = {'machine': {'cpus': os.cpu_count(), 'loadavg_start': os.getloadavg()}, 'decisions_file': args.decisions,
           'recorded': data['params'], 'recorded_runs': [{k: v for k, v in d.items() if not isinstance(v, np.ndarray)}
                                                         for d in data['decisions']]}
    base = None
    if args.baseline_rev:
        base = baseline_rows(args.decisions, args.baseline_rev, not args.no_formation)
        out['baseline_rev'] = args.baseline_rev
        out['baseline'] = base
    rows = time_decisions(args.decisions, not args.no_formation)
    out['results'] = rows
    out['summary'] = summarise_decisions(rows, base)
    out['machine']['loadavg_end'] = os.getloadavg()
    with open(args.json, 'w') as fh:
        json.dump(out, fh, indent=1)
    print(format_decisions(out['summary']), flush=True)
    return 0 if all(r['proven'] for r in rows) else 1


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
    ap.add_argument('--decisions', metavar='PATH',
                    help='benchmark the recorded paper-preset decisions in PATH (.npz; recorded first if missing)')
    ap.add_argument('--record-seeds', default='0,1', help='with --decisions: seeds of the recorded runs')
    ap.add_argument('--record-steps', type=int, default=31, help='with --decisions: steps per recorded run')
    ap.add_argument('--record-every', type=int, default=10, help='with --decisions: steps between degradations')
    ap.add_argument('--record-n', type=int, default=30, help='with --decisions: team size')
    ap.add_argument('--baseline-rev', metavar='REV',
                    help="with --decisions: also time git revision REV's base_station on the same decisions")
    ap.add_argument('--no-formation', action='store_true', help='with --decisions: MISDPs only')
    ap.add_argument('--time-decisions', metavar='PATH', help=argparse.SUPPRESS)  # the baseline's interpreter
    args = ap.parse_args(argv)
    if args.time_decisions:
        with open(args.json, 'w') as fh:
            json.dump({'decisions': time_decisions(args.time_decisions, not args.no_formation)}, fh)
        return 0
    if args.decisions:
        return run_decisions(args)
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
