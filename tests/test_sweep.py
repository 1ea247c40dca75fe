"""scripts/sweep.py on the smoke grid, through real Dask clusters: same table however it is run."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'scripts' / 'sweep.py'
#: Columns that measure time, not results.
TIMING = ['wall_s', 'cpu_s', 'median_solve_s', 'traceback']


def sweep(out: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), '--grid', 'smoke', '--out', str(out), '--no-progress', *args],
                          capture_output=True, text=True, timeout=timeout, cwd=str(ROOT))


def results(out: Path) -> tuple:
    runs = pd.read_parquet(out / 'runs.parquet').drop(columns=TIMING)
    steps = pd.read_parquet(out / 'steps.parquet')
    return runs, steps


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The smoke grid on one local worker."""
    out = tmp_path_factory.mktemp('sweep') / 'one'
    res = sweep(out, '--workers', '1')
    assert res.returncode == 0, res.stdout + res.stderr
    return results(out) + (out,)


def test_the_smoke_grid_gives_every_cell_once(reference):
    runs, steps, _ = reference
    from mtt_bringup.sweep.grid import load_grid
    grid = load_grid('smoke')
    assert list(runs['key']) == [c.key for c in grid.cells()]
    assert set(runs['strategy']) == set(grid.strategies) | {'centralised', 'undegraded'}
    assert (runs['status'] == 'ok').all() and (runs['steps'] == grid.steps).all()
    assert len(steps) == len(runs) * grid.steps
    assert runs['mean_ospa'].between(0, 5).all()                  # OSPA with c = 5 lies in [0, c]
    assert (runs['reconfigurations'] + runs['kept'] == runs['decisions']).all()
    team = runs[runs['strategy'] != 'centralised']
    # the support of A is within Pi; Metropolis-Hastings weights (none, greedy) put weight on every edge
    for col in ('max', 'final'):
        assert (team[f'{col}_support_edge_density'] <= team[f'{col}_edge_density'] + 1e-12).all()
        mh = team[team['strategy'].isin(['none', 'greedy', 'undegraded'])]
        assert (mh[f'{col}_support_edge_density'] == mh[f'{col}_edge_density']).all()
    degraded = team[team['strategy'] != 'undegraded']
    assert degraded['degraded_robot_ospa'].notna().all() and degraded['other_robots_ospa'].notna().all()


def test_every_strategy_is_paired_with_the_baseline_on_the_same_world(reference):
    runs, steps, _ = reference
    for (n, seq), group in runs.groupby(['n', 'sequence']):
        assert group['seed'].nunique() == 1                        # one world per (n, sequence)
        degraded = group[group['strategy'] != 'undegraded']
        assert degraded['degradations'].nunique() == 1 and degraded['degradations'].iloc[0]
        clean = group[group['strategy'] == 'undegraded'].iloc[0]
        assert clean['degradations'] == '' and clean['decisions'] == 0
        # its windows are those of the degraded runs of its world
        starts = ','.join(':'.join(w.split(':')[:2]) for w in clean['degradation_windows'].split(','))
        assert starts == degraded['degradations'].iloc[0]
    for (n, seq), group in steps.groupby(['n', 'sequence']):
        per_strategy = group.pivot(index='step', columns='strategy', values='truth_total')
        assert (per_strategy.nunique(axis=1) == 1).all()          # the same targets, whatever the robots do
        seen = group.pivot(index='step', columns='strategy', values='truth_count')
        assert (seen['none'] == seen['undegraded']).all()         # and the same robots' view without degradation
    seeds = runs.groupby(['n', 'sequence'])['seed'].first()
    assert seeds.nunique() == len(seeds)                           # and a different world per pair


def test_an_interrupted_sweep_resumes_without_redoing_a_finished_cell(reference, tmp_path):
    out = tmp_path / 'resumed'
    first = sweep(out, '--workers', '2', '--stop-after', '4')
    assert first.returncode == 130, first.stdout + first.stderr
    kept = {p.name: p.stat().st_mtime_ns for p in (out / 'cells').glob('*.json')}
    assert 4 <= len(kept) < len(reference[0])                      # 4, plus any finished while stopping
    time.sleep(0.05)
    second = sweep(out, '--workers', '2')
    assert second.returncode == 0, second.stdout + second.stderr
    assert f'{len(reference[0]) - len(kept)} run now, {len(kept)} found' in second.stdout
    assert {p.name: p.stat().st_mtime_ns for p in (out / 'cells').glob('*.json') if p.name in kept} == kept
    runs, steps = results(out)
    pd.testing.assert_frame_equal(runs, reference[0])
    pd.testing.assert_frame_equal(steps, reference[1])


def test_a_failing_cell_is_recorded_and_the_sweep_goes_on(reference, tmp_path):
    bad = 'n03-s001-greedy-gmf'
    res = sweep(tmp_path / 'bad', '--workers', '2', '--fail-cell', bad)
    assert res.returncode == 1, res.stdout + res.stderr
    assert f'failed: {bad}: RuntimeError: injected failure' in res.stdout
    runs = pd.read_parquet(tmp_path / 'bad' / 'runs.parquet')
    row = runs.set_index('key').loc[bad]
    assert row['status'] == 'error' and 'Traceback' in row['traceback'] and 'injected failure' in row['traceback']
    others = runs[runs['key'] != bad].drop(columns=TIMING).reset_index(drop=True)
    expected = reference[0][reference[0]['key'] != bad].reset_index(drop=True)
    pd.testing.assert_frame_equal(others, expected)
    again = sweep(tmp_path / 'bad', '--workers', '1', '--retry-failed')   # only the failed cell runs
    found = len(reference[0]) - 1
    assert again.returncode == 0 and f'1 run now, {found} found' in again.stdout, again.stdout + again.stderr
    pd.testing.assert_frame_equal(results(tmp_path / 'bad')[0], reference[0])


def test_a_worker_that_dies_in_a_cell_is_replaced_and_its_cell_rerun(reference, tmp_path):
    key = 'n03-s000-tc-gmf'
    res = sweep(tmp_path / 'dies', '--workers', '2', '--kill-worker-in-cell', key)
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'killed worker pid' in (tmp_path / 'dies' / f'.killed-{key}').read_text()   # the worker did die
    runs, steps = results(tmp_path / 'dies')
    pd.testing.assert_frame_equal(runs, reference[0])
    pd.testing.assert_frame_equal(steps, reference[1])


def test_a_cell_that_kills_more_workers_than_allowed_is_recorded_and_retried(reference, tmp_path):
    key = 'n04-s001-tc-gmf'
    env = dict(os.environ, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES='0')     # the first death is final
    res = subprocess.run([sys.executable, str(SCRIPT), '--grid', 'smoke', '--out', str(tmp_path / 'k'), '--no-progress',
                          '--workers', '2', '--kill-worker-in-cell', key], capture_output=True, text=True, timeout=300,
                         cwd=str(ROOT), env=env)
    assert res.returncode == 1, res.stdout + res.stderr
    assert f'failed: {key}: KilledWorker' in res.stdout
    runs = pd.read_parquet(tmp_path / 'k' / 'runs.parquet')
    # the cells queued on the dying worker count a death too, and fail with it
    failed = runs[runs['status'] != 'ok']
    assert key in set(failed['key']) and failed['error'].str.startswith('KilledWorker').all(), failed
    assert len(failed) < len(runs) // 2
    again = sweep(tmp_path / 'k', '--workers', '1', '--retry-failed')
    assert again.returncode == 0, again.stdout + again.stderr
    pd.testing.assert_frame_equal(results(tmp_path / 'k')[0], reference[0])


def test_an_external_scheduler_with_two_workers_gives_the_same_table(reference, tmp_path):
    dask = Path(sys.executable).with_name('dask')
    file = tmp_path / 'scheduler.json'
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1')
    procs = [subprocess.Popen([str(dask), 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                               '--scheduler-file', str(file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env=env)]
    try:
        deadline = time.monotonic() + 60
        while not file.exists():
            assert time.monotonic() < deadline and procs[0].poll() is None
            time.sleep(0.1)
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask), 'worker', '--scheduler-file', str(file), '--nthreads', '1',
                                           '--host', '127.0.0.1', '--no-dashboard'],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        import json
        address = json.loads(file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        res = sweep(tmp_path / 'ext', '--scheduler', address)
        assert res.returncode == 0, res.stdout + res.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
    runs, steps = results(tmp_path / 'ext')
    pd.testing.assert_frame_equal(runs, reference[0])
    pd.testing.assert_frame_equal(steps, reference[1])


def test_bad_grids_and_flags_are_named(tmp_path):
    from mtt_bringup.sweep.grid import grid_from_dict
    from sim_world.config import ConfigError
    for bad, key in (({'sizes': [0]}, 'sizes'), ({'strategies': ['tc', 'bogus']}, 'strategies'),
                     ({'steps': 0}, 'steps'), ({'grid': 'huge'}, 'grid'), ({'colour': 1}, 'colour')):
        with pytest.raises(ConfigError, match=key):
            grid_from_dict(bad)
    res = sweep(tmp_path / 'x', '--strategies', 'tc', 'bogus')
    assert res.returncode == 2 and "strategies" in res.stderr and 'bogus' in res.stderr and 'Traceback' not in res.stderr
    (tmp_path / 'y').mkdir()
    ok = sweep(tmp_path / 'y', '--sizes', '2', '--sequences', '1', '--strategies', 'none', '--workers', '1')
    assert ok.returncode == 0, ok.stdout + ok.stderr
    other = sweep(tmp_path / 'y', '--sizes', '2', '--sequences', '1', '--strategies', 'none', '--steps', '9')
    assert other.returncode == 2 and 'holds results of another grid' in other.stderr


def test_run_seeds_are_reproducible_and_distinct():
    from mtt_bringup.sweep.grid import run_seed
    seeds = {(n, s): run_seed(0, n, s) for n in (5, 6, 30) for s in range(30)}
    assert len(set(seeds.values())) == len(seeds)
    assert all(0 <= v < 2 ** 31 for v in seeds.values())
    assert run_seed(0, 5, 3) == run_seed(0, 5, 3) != run_seed(1, 5, 3)


def test_plot_sweep_writes_the_figures_and_the_claim_table(reference, tmp_path):
    import json
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'plot_sweep.py'), str(reference[2]), '--out',
                          str(tmp_path / 'plots')], capture_output=True, text=True, timeout=300, cwd=str(ROOT))
    assert res.returncode == 0, res.stdout + res.stderr
    for name in ('fig3_density', 'fig3_size', 'edge_density', 'recovered_share'):
        assert (tmp_path / 'plots' / f'{name}.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert b'<svg' in (tmp_path / 'plots' / f'{name}.svg').read_bytes()[:2000]
    claims = json.loads((tmp_path / 'plots' / 'claims.json').read_text())
    assert [c['claim'] for c in claims['claims']] == [1, 2, 3]
    assert all(c['verdict'] in ('supported', 'contradicted', 'inconclusive') for c in claims['claims'])
    report = (tmp_path / 'plots' / 'report.md').read_text()
    assert '## Claim 1' in report and '## Claim 3' in report and 'kept the configuration' in report
    assert "## Recovered share of the degradation's cost" in report and '## What the degradation costs' in report
    recovered = json.loads((tmp_path / 'plots' / 'recovered.json').read_text())
    assert {r['strategy'] for r in recovered['shares']} == {'greedy', 'tc'}
    assert {r['n'] for r in recovered['cost']} == {'all', 3, 4}
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'plot_sweep.py'), str(reference[2]), '--out',
                          str(tmp_path / 'p3'), '--target', 'bogus'], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--target 'bogus'" in bad.stderr
    missing = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'plot_sweep.py'), str(tmp_path / 'nothing'),
                              '--out', str(tmp_path / 'p2')], capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and 'no such file' in missing.stderr
