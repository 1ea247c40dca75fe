"""The sweep's yardsticks: the undegraded arm's world, the recovered share, the paired tests, the
degraded robot's windows and the density on the support of A, against hand computations."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from mtt_bringup.sweep.cell import RUN_COLUMNS, cell_scenario, paired_degradations, run_cell, support_density, window_ospa
from mtt_bringup.sweep.grid import UNDEGRADED, Cell, grid_from_dict, run_seed
from mtt_bringup.sweep.recovery import (bootstrap_share, degradation_cost, evaluate_recovery, format_recovery,
                                        paired_tests, recovered_share, recovered_shares, window_summary)
from sim_world.config import ConfigError
from sim_world.sensors import measure_with_sources
from sim_world.world import World


def _runs(values: dict, metric: str = 'mean_ospa_after_burn_in') -> pd.DataFrame:
    """A runs table from ``{strategy: {(n, sequence): value}}`` (fusion gmf; both metrics get the value)."""
    rows = []
    for s, cells in values.items():
        for (n, q), v in cells.items():
            rows.append({'n': n, 'sequence': q, 'fusion': 'gmf', 'strategy': s, 'status': 'ok',
                         'mean_ospa_after_burn_in': v, 'nmse': v})
    return pd.DataFrame(rows)


#: A made-up table: 2 sizes x 2 sequences; per pair the baseline, the undegraded arm and two strategies.
PAIRS = [(5, 0), (5, 1), (10, 0), (10, 1)]
NONE = [3.0, 4.0, 5.0, 2.0]
UNDEG = [2.0, 2.0, 4.0, 1.5]
GOOD = [2.5, 3.0, 5.0, 1.0]
BAD = [3.5, 4.0, 6.0, 2.0]


def _made_up() -> pd.DataFrame:
    return _runs({s: dict(zip(PAIRS, v)) for s, v in
                  (('none', NONE), (UNDEGRADED, UNDEG), ('good', GOOD), ('bad', BAD))})


def test_the_recovered_share_is_the_ratio_of_pooled_gains_by_hand():
    shares = {(r['strategy'], r['n'], r['metric']): r for r in recovered_shares(_made_up())}
    # pooled: gains 0.5 + 1 + 0 + 1 = 2.5 over costs 1 + 2 + 1 + 0.5 = 4.5
    assert shares[('good', 'all', 'mean_ospa_after_burn_in')]['share'] == pytest.approx(2.5 / 4.5, rel=1e-12)
    # n = 5: (0.5 + 1) / (1 + 2); n = 10: (0 + 1) / (1 + 0.5)
    assert shares[('good', 5, 'nmse')]['share'] == pytest.approx(1.5 / 3.0, rel=1e-12)
    assert shares[('good', 10, 'nmse')]['share'] == pytest.approx(1.0 / 1.5, rel=1e-12)
    # bad: gains -0.5 + 0 - 1 + 0 over 4.5 (a mean of per-run ratios would be -0.5/1 + 0 - 1/1 + 0 over 4)
    assert shares[('bad', 'all', 'nmse')]['share'] == pytest.approx(-1.5 / 4.5, rel=1e-12)
    assert shares[('bad', 'all', 'nmse')]['pairs'] == 4 and shares[('bad', 5, 'nmse')]['pairs'] == 2
    cost = {(r['n'], r['metric']): r for r in degradation_cost(_made_up())}
    assert cost[('all', 'nmse')]['cost'] == pytest.approx(4.5 / 4)
    assert cost[(10, 'nmse')]['cost'] == pytest.approx(0.75)
    assert cost[('all', 'nmse')]['ci_low'] <= 4.5 / 4 <= cost[('all', 'nmse')]['ci_high']
    with pytest.raises(ValueError, match='paired'):
        recovered_share([1.0], [1.0, 2.0], [1.0])


def test_a_pair_missing_an_arm_is_left_out_of_every_sum():
    runs = _made_up()
    runs = runs[~((runs['strategy'] == 'good') & (runs['n'] == 10) & (runs['sequence'] == 1))]
    good = {r['n']: r for r in recovered_shares(runs) if r['strategy'] == 'good' and r['metric'] == 'nmse'}
    assert good['all']['pairs'] == 3 and good['all']['share'] == pytest.approx(1.5 / 4.0, rel=1e-12)


def test_the_bootstrap_interval_holds_the_share_and_is_deterministic_for_a_seed():
    rng = np.random.default_rng(7)
    none = rng.uniform(2.0, 3.0, size=30)
    undeg = none - rng.uniform(0.05, 0.3, size=30)
    x = none - 0.6 * (none - undeg) + rng.normal(0.0, 0.05, size=30)
    share = recovered_share(none, x, undeg)
    lo, hi, undefined = bootstrap_share(none, x, undeg, seed=3)
    assert lo < share < hi and undefined == 0
    assert bootstrap_share(none, x, undeg, seed=3) == (lo, hi, undefined)
    assert bootstrap_share(none, x, undeg, seed=4) != (lo, hi, undefined)
    # a strategy that wins back exactly 60 % of every pair's cost: every resample gives 0.6
    exact = none - 0.6 * (none - undeg)
    assert bootstrap_share(none, exact, undeg) == (pytest.approx(0.6), pytest.approx(0.6), 0)


def test_no_cost_gives_no_share():
    none = np.array([2.0, 3.0])
    assert np.isnan(recovered_share(none, none - 0.1, none))
    assert np.isnan(recovered_share(none, none - 0.1, none + 1e-12))            # round-off, not a cost
    lo, hi, undefined = bootstrap_share(none, none - 0.1, none, resamples=50)
    assert np.isnan(lo) and np.isnan(hi) and undefined == 50


def test_paired_tests_are_one_sided_wilcoxon_with_holm_by_hand():
    pairs = [(5, 0), (5, 1), (5, 2), (10, 0), (10, 1), (10, 2)]
    target = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    lower_all = target + np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])      # target lower in every pair
    lower_five = target + np.array([-0.05, 0.2, 0.3, 0.4, 0.5, 0.6])   # higher once, at the smallest |d|
    higher = target - np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    runs = _runs({'none': dict(zip(pairs, lower_all)), 'random': dict(zip(pairs, lower_five)),
                  'greedy': dict(zip(pairs, higher)), 'x': dict(zip(pairs, target))})
    rows = {r['other']: r for r in paired_tests(runs, ['x']) if r['metric'] == 'mean_ospa_after_burn_in'}
    assert set(rows) == {'none', 'random', 'greedy'}
    # exact one-sided signed-rank p: W+ = 0 of 2^6 sign patterns; W+ = 1 (rank 1 positive): 2 of 64
    assert rows['none']['p'] == pytest.approx(1 / 64) and rows['random']['p'] == pytest.approx(2 / 64)
    assert rows['greedy']['p'] == pytest.approx(1.0)
    for other, d in (('none', target - lower_all), ('random', target - lower_five)):
        assert rows[other]['p'] == pytest.approx(stats.wilcoxon(d, alternative='less').pvalue, rel=1e-12)
    # Holm: 3 x 1/64 = 0.046875; max(that, 2 x 2/64) = 0.0625; max(that, 1 x 1) = 1
    assert rows['none']['p_holm'] == pytest.approx(3 / 64) and rows['none']['significant']
    assert rows['random']['p_holm'] == pytest.approx(4 / 64) and not rows['random']['significant']
    assert rows['greedy']['p_holm'] == pytest.approx(1.0)
    assert rows['random']['target_lower'] == 5 and rows['none']['mean_diff'] == pytest.approx(-0.35)
    # every strategy is a target by default; the undegraded arm is never a strategy
    targets = {r['target'] for r in paired_tests(_made_up())}
    assert targets == {'good', 'bad'}


def test_window_ospa_by_hand():
    # 10 steps, 3 robots; robot 1 degraded at 3, robot 0 at 6; robot 2 lost from step 8
    ospa = np.arange(30, dtype=float).reshape(10, 3)
    per_step = [{'step': k, 'ospa': [None if (i == 2 and k >= 8) else ospa[k, i] for i in range(3)]} for k in range(10)]
    deg, other, text = window_ospa(per_step, [(6, 0), (3, 1)])
    # window 3-5: robot 1 -> 10, 13, 16; others mean((9, 11), (12, 14), (15, 17)) -> 10, 13, 16
    # window 6-9: robot 0 -> 18, 21, 24, 27; others 19.5, 22.5, 25 (robot 2 lost), 28
    assert deg == pytest.approx(np.mean([10, 13, 16, 18, 21, 24, 27]))
    assert other == pytest.approx(np.mean([10, 13, 16, 19.5, 22.5, 25, 28]))
    assert text == '3:1:13:13,6:0:22.5:23.75'
    assert window_ospa(per_step, []) == (None, None, '')


def test_support_density_counts_only_the_edges_that_carry_weight():
    w = np.array([[0.5, 0.5, 0.0, 0.0], [0.5, 0.5 - 1e-9, 1e-9, 0.0], [0.0, 1e-9, 0.6, 0.4 - 1e-9],
                  [0.0, 0.0, 0.4 - 1e-9, 0.6 + 1e-9]])
    assert support_density(w, 4) == pytest.approx(2 / 6)      # edges 0-1 and 2-3; 1-2 is below SUPPORT_TOL
    assert support_density(np.eye(1), 1) == 0.0


def _grid(**kw):
    return grid_from_dict({'grid': 'smoke', 'sizes': [4], 'sequences': 1, 'steps': 30, 'fault_every': 6, **kw})


def test_the_undegraded_world_has_the_same_targets_clutter_and_scans():
    grid = _grid()
    n, seed = 4, run_seed(grid.base_seed, 4, 0)
    degraded, clean = World(cell_scenario(grid, n), n, seed), World(cell_scenario(grid, n, degraded=False), n, seed)
    hit = {}
    for k in range(grid.steps):
        a, b = degraded.step(), clean.step()
        assert b.degraded == []
        for r in a.degraded:
            hit.setdefault(r, k)
        np.testing.assert_array_equal(a.truth.states, b.truth.states)
        np.testing.assert_array_equal(a.truth.ids, b.truth.ids)
        np.testing.assert_array_equal(a.positions, b.positions)
        for i in range(n):
            za, zb = a.measurements[i].z, b.measurements[i].z
            if i not in hit:                      # not degraded (yet): the very same scan
                np.testing.assert_array_equal(za, zb)
                np.testing.assert_array_equal(a.measurements[i].R, b.measurements[i].R)
                continue
            # degraded: the same detections and clutter; target noise through the other covariance's factor
            ma, src = measure_with_sources(i, k, a.truth.states, a.positions[i], a.measurements[i].R,
                                           degraded.scenario.sensor, degraded.sensor_rng(k, i))
            mb, src_b = measure_with_sources(i, k, b.truth.states, b.positions[i], b.measurements[i].R,
                                             clean.scenario.sensor, clean.sensor_rng(k, i))
            np.testing.assert_array_equal(ma.z, za)
            np.testing.assert_array_equal(mb.z, zb)
            np.testing.assert_array_equal(src, src_b)
            np.testing.assert_array_equal(za[src < 0], zb[src < 0])
            truth_xy = a.truth.states[src[src >= 0], :2]
            la, lb = np.linalg.cholesky(a.measurements[i].R), np.linalg.cholesky(b.measurements[i].R)
            np.testing.assert_allclose((za[src >= 0] - truth_xy) @ np.linalg.inv(la).T,
                                       (zb[src >= 0] - truth_xy) @ np.linalg.inv(lb).T, atol=1e-9)
    assert len(hit) >= 2                          # the comparison did cover degraded robots
    events = paired_degradations(grid, n, seed, grid.steps)
    assert [k for k, _ in events] == [6, 12, 18, 24] and {r for _, r in events} == set(hit)


def test_the_undegraded_cell_pairs_with_the_baseline_cell():
    grid = _grid(steps=20, fault_every=5)
    none = run_cell(grid.to_dict(), Cell(4, 0, 'none', 'gmf'))
    clean = run_cell(grid.to_dict(), Cell(4, 0, UNDEGRADED, 'gmf'))
    assert none['run']['status'] == clean['run']['status'] == 'ok', clean['run']['traceback']
    for col in ('truth_count', 'truth_total'):
        assert [s[col] for s in none['steps']] == [s[col] for s in clean['steps']]
    assert clean['run']['degradations'] == '' and clean['run']['decisions'] == 0 and clean['run']['variant'] == 'none'
    assert clean['run']['degradation_magnitude'] == none['run']['degradation_magnitude'] == 5.0
    assert none['run']['degradations'] and none['run']['decisions'] == 3
    # the undegraded arm's windows are the baseline's degradations
    starts = [w.split(':')[:2] for w in clean['run']['degradation_windows'].split(',')]
    assert starts == [d.split(':') for d in none['run']['degradations'].split(',')]
    # before the first degradation the two runs are the same run
    first = int(starts[0][0])
    assert [s['team_ospa'] for s in none['steps'][:first]] == [s['team_ospa'] for s in clean['steps'][:first]]
    # with Metropolis-Hastings weights every edge of Pi carries weight
    for res in (none, clean):
        assert res['run']['max_support_edge_density'] == res['run']['max_edge_density']
        assert res['run']['final_support_edge_density'] == res['run']['final_edge_density']


def test_the_magnitude_override_scales_the_same_degradations():
    base, strong = _grid(), _grid(degradation_magnitude=20)
    assert cell_scenario(strong, 4).degradation.magnitude == 20.0
    assert cell_scenario(strong, 4, degraded=False).degradation.mode == 'none'
    seed = run_seed(0, 4, 0)
    assert paired_degradations(base, 4, seed, 30) == paired_degradations(strong, 4, seed, 30)
    a, b = World(cell_scenario(base, 4), 4, seed), World(cell_scenario(strong, 4), 4, seed)
    for _ in range(30):
        a.step(), b.step()
    r0 = cell_scenario(base, 4).sensor.R_matrix
    for ra, rb in zip(a.R, b.R):
        np.testing.assert_allclose(rb - r0, (20.0 / cell_scenario(base, 4).degradation.magnitude) * (ra - r0), rtol=1e-12)
    for bad in (0, -1, 'big', True):
        with pytest.raises(ConfigError, match='degradation_magnitude'):
            _grid(degradation_magnitude=bad)


def test_the_grid_s_new_keys_keep_old_fingerprints_and_cells():
    grid = grid_from_dict({'grid': 'smoke'})
    keys = [c.key for c in grid.cells()]
    assert 'n03-s000-undegraded-gmf' in keys and keys.index('n03-s000-undegraded-gmf') == keys.index('n03-s000-tc-gmf') + 1
    without = dataclasses.replace(grid, undegraded=False)
    assert [c.key for c in without.cells()] == [k for k in keys if '-undegraded-' not in k]
    assert without.fingerprint() == grid.fingerprint()
    # the fingerprint of a grid that leaves the magnitude to the scenario is the one it had before the key
    d = {k: v for k, v in grid.to_dict().items()
         if k not in ('sizes', 'sequences', 'strategies', 'fusions', 'undegraded', 'degradation_magnitude')}
    assert grid.fingerprint() == hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]
    assert _grid(degradation_magnitude=20).fingerprint() == _grid(degradation_magnitude=20.0).fingerprint() \
        != _grid().fingerprint()
    with pytest.raises(ConfigError, match='undegraded'):
        grid_from_dict({'undegraded': 'yes'})


def test_a_cell_stored_without_today_s_columns_is_run_again(tmp_path):
    from mtt_bringup.sweep.store import ResultStore
    grid = _grid()
    store = ResultStore(tmp_path, grid)
    cell = grid.cells()[0]
    row = {c: None for c in RUN_COLUMNS}
    row.update(key=cell.key, status='ok')
    store.write(cell, {'run': row, 'steps': []})
    assert store.done([cell]) == [cell]
    del row['degraded_robot_ospa']
    store.write(cell, {'run': row, 'steps': []})
    assert store.done([cell]) == [] and store.stale(cell)
    assert store.tables([cell])[0].empty


def test_the_report_and_the_window_summary_on_a_made_up_table():
    runs = _made_up()
    runs['degraded_robot_ospa'] = runs['mean_ospa_after_burn_in'] + 1.0
    runs['other_robots_ospa'] = runs['mean_ospa_after_burn_in']
    summary = {(r['strategy']): r for r in window_summary(runs)}
    assert summary['good']['degraded_robot_ospa'] - summary['good']['other_robots_ospa'] == pytest.approx(1.0)
    assert summary[UNDEGRADED]['runs'] == 4
    result = evaluate_recovery(runs)
    json.dumps(result)                                    # JSON-able as plot_sweep writes it
    text = format_recovery(result)
    assert '## What the degradation costs' in text and '| good | gmf | +56 % [' in text
    assert '## Paired tests' in text and '## The degraded robot apart' in text
    no_arm = format_recovery(evaluate_recovery(runs[runs['strategy'] != UNDEGRADED]))
    assert 'No undegraded arm' in no_arm
    runs['degradation_magnitude'] = 5.0
    assert 'magnitude (`degradation.magnitude`): 5 m^2' in format_recovery(evaluate_recovery(runs))
    runs.loc[runs.index[:2], 'degradation_magnitude'] = 20.0
    with pytest.raises(ValueError, match='degradation_magnitude'):
        evaluate_recovery(runs)
