"""scripts/bench_quality.py: its scenarios, its JSON keys, and the pairing of every rule with the reference."""

from __future__ import annotations

import json

import numpy as np
import pytest

KEYS = {'scenario', 'n', 'rule', 'mean_ospa', 'nmse', 'ospa_ratio_to_centralised', 'ms_per_step'}


def test_the_grid_is_nine_static_robots_on_a_3x3_lattice_that_covers_the_box(load_script):
    bench = load_script('bench_quality')
    from sim_world.world import World
    sc = bench.scenario_of('grid3x3')
    world = World(sc, 9, 0)
    xy = sorted(map(tuple, world.positions[:, :2]))
    assert xy == sorted((x, y) for x in (-25.0, 0.0, 25.0) for y in (-25.0, 0.0, 25.0))
    assert sc.sensor.fov_radius == 25.0 and sc.targets.birth_rate == 0.4 and sc.world.steps == 80
    assert sc.degradation.mode == 'none' and sc.filter.kernel == 'compiled' and sc.filter.rounds(9) == 5
    for _ in range(3):
        world.step()
    np.testing.assert_array_equal(world.positions[:, :2], World(sc, 9, 0).positions[:, :2])
    with pytest.raises(ValueError, match="scenario: expected one of .*got 'grid4x4'"):
        bench.scenario_of('grid4x4')


def test_one_robot_teams_equal_the_centralised_filter_and_the_json_holds_every_rule(load_script, tmp_path, capsys):
    """With one robot the centralised filter is that robot's local filter, so every rule scores the
    reference's per-seed OSPA up to the re-reduction of a lone robot's fusion round (its detected part
    is merged again, and merging twice can join what one pass left apart: 1e-3 here), far below the
    spread between seeds (0.04): the rows are paired on the same scans."""
    bench = load_script('bench_quality')
    out = tmp_path / 'q.json'
    assert bench.main(['--json', str(out), '--scenarios', 'paper', '--sizes', '1', '--seeds', '2',
                       '--steps', '25', '--burn-in', '5']) == 0
    data = json.loads(out.read_text())
    from tracker_node.fusion_rules import RULES
    rows = {r['rule']: r for r in data['results']}
    assert set(rows) == {'centralised', *RULES}
    for r in data['results']:
        assert KEYS <= set(r) and r['scenario'] == 'paper' and r['n'] == 1 and len(r['ospa_per_seed']) == 2
        assert r['ms_per_step'] > 0 and np.isfinite(r['nmse'])
    assert rows['centralised']['ospa_ratio_to_centralised'] == 1.0
    ref = rows['centralised']['ospa_per_seed']
    assert abs(ref[1] - ref[0]) > 0.02
    for rule in RULES:
        assert rows[rule]['ospa_per_seed'] == pytest.approx(ref, abs=5e-3)
    assert '| paper | 1 | centralised |' in capsys.readouterr().out


@pytest.mark.parametrize('args, needle', [(['--seeds', '0'], '--seeds'), (['--steps', '10'], '--steps'),
                                          (['--sizes', '0'], '--sizes'), (['--rules', 'mean'], '--rules')])
def test_bad_flags_are_named(load_script, tmp_path, args, needle, capsys):
    bench = load_script('bench_quality')
    with pytest.raises(SystemExit):
        bench.main(['--json', str(tmp_path / 'q.json'), *args])
    assert needle in capsys.readouterr().err
