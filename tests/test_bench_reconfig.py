"""scripts/bench_reconfig.py: every row says whether it is proven, and the counts cannot hide one."""

from __future__ import annotations

import dataclasses
import json


def test_unproven_rows_are_counted_listed_printed_and_fail_the_run(load_script, tmp_path, monkeypatch, capsys):
    bench = load_script('bench_reconfig')
    real = bench.generate_configuration

    def generate(variant, *args, **kwargs):
        res = real(variant, *args, **kwargs)
        if variant == 'rcamc':  # as if a node had failed: same configuration, bound 10 % below
            return dataclasses.replace(res, bound=res.objective - 0.1 * abs(res.objective), gap=0.1,
                                       status='numerical: solver_error: status InsufficientProgress')
        return res

    monkeypatch.setattr(bench, 'generate_configuration', generate)
    out = tmp_path / 'br.json'
    rc = bench.main(['--json', str(out), '--sizes', '5', '--alphas', '1', '--variants', 'rcgmc,rcamc',
                     '--seeds', '0-1', '--no-e2', '--formation-sizes', ''])
    data = json.loads(out.read_text())
    assert rc == 1
    assert (data['rows'], data['proven'], data['unproven']) == (4, 2, 2)
    assert [(r['variant'], r['seed']) for r in data['unproven_rows']] == [('rcamc', 0), ('rcamc', 1)]
    assert [r['proven'] for r in data['results']] == [True, True, False, False]
    # the enumeration oracle runs at n = 5 and agrees with every row (the configurations are optimal)
    assert data['enumeration_checked'] == 4 and data['enumeration_mismatches'] == 0
    printed = capsys.readouterr().out
    assert 'rows 4: proven 2, unproven 2' in printed
    assert printed.count('not proven: rcamc n 5 alpha 1 e 1 seed') == 2
    rc = bench.main(['--json', str(out), '--sizes', '5', '--alphas', '1', '--variants', 'rcgmc', '--seeds', '0',
                     '--no-e2', '--formation-sizes', '', '--no-enumeration'])
    assert rc == 0 and json.loads(out.read_text())['unproven'] == 0


def test_seed_ranges(load_script):
    assert load_script('bench_reconfig').parse_ints('0-3,7') == [0, 1, 2, 3, 7]


def test_recorded_decisions_reproduce_the_runs_choices(load_script, tmp_path, capsys):
    """The recorded inputs are what the base station solved: re-solving them gives the run's own edges."""
    bench = load_script('bench_reconfig')
    path = tmp_path / 'dec.npz'
    data = bench.record_decisions(str(path), [3], steps=25, every=12, n=4)
    decs = data['decisions']
    assert decs, 'degradations at steps 12 and 24 give decisions'
    assert {d['variant'] for d in decs} <= {'tcgmc', 'rcgmc', 'tcamc', 'rcamc'}
    for d in decs:
        assert d['step'] % 12 == 0 and d['covs'].shape == (4, d['alpha'], 4, 4)
        assert d['adjacency'].shape == (4, 4) and d['positions'].shape == (4, 3) and d['centroid'].shape == (2,)
    rows = bench.time_decisions(str(path), formation=True)
    for d, r in zip(decs, rows):
        assert sorted(map(list, r['added'])) == sorted(map(list, d['run_added'] or []))
        assert abs(r['objective'] - d['run_objective']) <= 1e-6 * max(abs(d['run_objective']), 1.0)
        assert r['total_s'] >= r['solve_s'] and (r['formation_s'] is None) == (not r['added'])
    summary = bench.summarise_decisions(rows, rows)
    assert summary['all']['decisions'] == len(decs) and summary['all']['proven'] == sum(r['proven'] for r in rows)
    assert summary['all']['median_total_ratio'] == 1.0 and summary['all']['different_edges'] == []
    assert summary['all']['max_formation_objective_rel_diff'] == 0.0
    # the strategies' groups partition the decisions
    strategies = [k for k in summary if k in ('tc', 'rc')]
    assert strategies and sum(summary[k]['decisions'] for k in strategies) == len(decs)
    assert all(summary[k]['decisions'] == sum(d['variant'][:2] == k for d in decs) for k in strategies)
    assert all(r['total_cpu_s'] >= r['solve_cpu_s'] >= 0.0 for r in rows)
