"""Scenario config: presets, YAML round trip, linked keys, and rejection of bad input."""

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from base_station.params import FormationParams, ReconfigParams
from mtt_bringup.scenario import PRESETS, Scenario, load_scenario
from sim_world.config import ConfigError, DegradationConfig, corner_birth_model
from sim_world.robots import initial_positions
from tracker_node.params import FilterParams


def write(tmp_path, data, name='s.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.mark.parametrize('preset', PRESETS)
def test_presets_load_and_are_consistent(preset):
    s = load_scenario(preset=preset)
    assert isinstance(s.filter, FilterParams)
    assert isinstance(s.reconfig, ReconfigParams)
    assert isinstance(s.formation, FormationParams)
    assert s.filter.clutter_rate == s.sensor.clutter_rate
    assert s.filter.p_detect == s.sensor.p_detect
    assert s.filter.p_survival == s.targets.p_survival
    assert s.filter.process_noise >= s.targets.process_noise
    assert s.formation.d_sen == s.sensor.fov_radius
    assert s.formation.box_min == s.robots.box_min and s.formation.box_max == s.robots.box_max
    # birth components: one near each corner, heading to the opposite corner at the target speed
    means = np.array(s.filter.birth_means)
    corners = s.world.corners
    assert means.shape == (4, 4)
    for c in range(4):
        assert np.linalg.norm(means[c, :2] - corners[c]) < 20.0
        to_opposite = corners[(c + 2) % 4] - means[c, :2]
        cos = means[c, 2:] @ to_opposite / (np.linalg.norm(means[c, 2:]) * np.linalg.norm(to_opposite))
        assert cos > 0.999
        assert np.linalg.norm(means[c, 2:]) == pytest.approx(s.targets.speed)
    assert 4 * s.filter.birth_weight == pytest.approx(s.targets.birth_rate)
    model = corner_birth_model(s.world, s.targets)
    np.testing.assert_allclose(means, np.array(model['birth_means']), atol=1e-9)
    np.testing.assert_allclose(s.filter.birth_std, model['birth_std'])


def test_paper_preset_values():
    s = load_scenario(preset='paper')
    assert (s.world.box_min, s.world.box_max) == ((-50.0, -50.0), (50.0, 50.0))
    assert s.filter.p_survival == 0.98 and s.sensor.p_detect == 0.95
    assert s.filter.merge_threshold == 0.2 and s.filter.prune_threshold == 1e-6
    assert s.filter.rounds(10) == 5 and s.reconfig.edge_budget == 1
    f = s.formation
    assert (f.d_safe, f.d_comm, f.d_sen) == (10.0, 25.0, 20.0)
    assert (s.robots.box_min, s.robots.box_max) == ((-50.0, -50.0, 0.0), (50.0, 100.0, 100.0))
    assert (s.metrics.ospa_c, s.metrics.ospa_p) == (5.0, 1.0)
    assert s.targets.birth_rate == 1.0


@pytest.mark.parametrize('preset', PRESETS)
def test_yaml_round_trip(tmp_path, preset):
    s = load_scenario(preset=preset)
    d = s.to_dict()
    json.dumps(d)  # plain, JSON-able
    path = write(tmp_path, d)
    assert load_scenario(path) == s
    assert Scenario.from_dict(yaml.safe_load(yaml.safe_dump(d))) == s


def test_file_overrides_preset_and_keeps_the_rest(tmp_path):
    path = write(tmp_path, {'preset': 'paper', 'sensor': {'p_detect': 0.8}, 'metrics': {'region': 'all'}})
    s = load_scenario(path)
    paper = load_scenario(preset='paper')
    assert s.sensor.p_detect == 0.8 and s.metrics.region == 'all'
    assert s.filter.p_detect == 0.8  # linked key follows its source
    assert s.targets == paper.targets and s.reconfig == paper.reconfig
    # without a preset key the argument (default 'default') is the base
    s2 = load_scenario(write(tmp_path, {'targets': {'speed': 3}}, 'b.yaml'))
    assert s2.targets.speed == 3.0 and isinstance(s2.targets.speed, float)
    assert s2.world == load_scenario().world
    # changing the birth process re-derives the filter's birth model
    assert np.linalg.norm(s2.filter.birth_means[0][2:]) == pytest.approx(3.0)


def test_no_births_keeps_a_valid_filter():
    s = Scenario.from_dict({'targets': {'birth_rate': 0.0}})
    assert s.targets.birth_rate == 0.0 and 0.0 < s.filter.birth_weight <= 1e-9


def test_explicit_mirror_is_kept(tmp_path):
    s = Scenario.from_dict({'sensor': {'clutter_rate': 4.0}, 'filter': {'clutter_rate': 1.5}})
    assert (s.sensor.clutter_rate, s.filter.clutter_rate) == (4.0, 1.5)
    s = Scenario.from_dict({'sensor': {'fov_radius': 15.0}})
    assert s.formation.d_sen == 15.0


def test_lists_become_tuples_and_ints_floats():
    s = Scenario.from_dict({'sensor': {'R': [[2, 0], [0, 3]]}, 'degradation': {'mode': 'list',
                                                                            'events': [[3, 1], [7, 0]]}})
    assert s.sensor.R == ((2.0, 0.0), (0.0, 3.0)) and isinstance(s.sensor.R[0][0], float)
    assert s.degradation.events == ((3, 1), (7, 0)) and isinstance(s.degradation.events[0][0], int)
    assert hash(s)  # frozen all the way down


BAD = [
    ({'targets': {'birth_rate': -1.0}}, 'targets.birth_rate', '-1.0'),
    ({'sensor': {'clutter_rate': -0.5}}, 'sensor.clutter_rate', '-0.5'),
    ({'sensor': {'p_detect': 1.5}}, 'sensor.p_detect', '1.5'),
    ({'sensor': {'p_detect': -0.1}}, 'sensor.p_detect', '-0.1'),
    ({'sensor': {'R': [[1.0, 2.0], [2.0, 1.0]]}}, 'sensor.R', '2.0'),
    ({'sensor': {'R': [[1.0, 0.5], [0.0, 1.0]]}}, 'sensor.R', '0.5'),
    ({'world': {'box_min': [60.0, -50.0]}}, 'world.box_min', '60.0'),
    ({'robots': {'box_min': [0.0, 0.0, 200.0]}}, 'robots.box_min', '200.0'),
    ({'sensor': {'bogus': 3}}, 'sensor.bogus', '3'),
    ({'nosuchsection': {}}, 'nosuchsection', '{}'),
    ({'sensor': {'p_detect': 'high'}}, 'sensor.p_detect', "'high'"),
    ({'targets': {'speed': True}}, 'targets.speed', 'True'),
    ({'world': {'steps': 2.5}}, 'world.steps', '2.5'),
    ({'world': {'box_max': 50.0}}, 'world.box_max', '50.0'),
    ({'degradation': {'mode': 'sometimes'}}, 'degradation.mode', "'sometimes'"),
    ({'degradation': {'every': 0}}, 'degradation.every', '0'),
    ({'degradation': {'events': [[-1, 0]]}}, 'degradation.events', '-1'),
    ({'metrics': {'region': 'moon'}}, 'metrics.region', "'moon'"),
    ({'filter': {'p_detect': 2.0}}, 'filter.p_detect', '2.0'),
    ({'filter': {'unknown_knob': 1}}, 'filter.unknown_knob', '1'),
    ({'formation': {'d_safe': -3.0}}, 'formation.d_safe', '-3.0'),
    ({'reconfig': {'edge_budget': 'one'}}, 'reconfig.edge_budget', "'one'"),
    ({'formation': {'d_sen': 12.0}}, 'formation.d_sen', '12.0'),
    ({'robots': {'initial_spacing': 40.0}}, 'robots.initial_spacing', '40.0'),
    ({'preset': 'huge'}, 'preset', "'huge'"),
]


@pytest.mark.parametrize('data,key,value', BAD, ids=[b[1] + '=' + b[2] for b in BAD])
def test_bad_values_are_rejected_naming_key_and_value(tmp_path, data, key, value):
    with pytest.raises(ConfigError) as info:
        load_scenario(write(tmp_path, data))
    msg = str(info.value)
    assert msg.startswith(key), msg
    assert value in msg, msg
    assert isinstance(info.value, ValueError)


def test_invalid_yaml_and_non_mapping(tmp_path):
    path = tmp_path / 'x.yaml'
    path.write_text('sensor: [1, 2\n')
    with pytest.raises(ConfigError, match='YAML'):
        load_scenario(str(path))
    path.write_text('- 1\n- 2\n')
    with pytest.raises(ConfigError, match='mapping'):
        load_scenario(str(path))


def test_replace_revalidates():
    s = load_scenario()
    with pytest.raises(ValueError, match='every'):
        dataclasses.replace(s.degradation, every=-2)
    d = dataclasses.replace(s.degradation, mode='none')
    assert dataclasses.replace(s, degradation=d).degradation.mode == 'none'
    assert DegradationConfig(mode='list', events=((0, 0),)).events == ((0, 0),)
    assert math.isfinite(s.world.dt)


@pytest.mark.parametrize('preset', PRESETS)
def test_initial_positions_support_a_line_graph(preset):
    s = load_scenario(preset=preset)
    lo, hi = np.array(s.robots.box_min), np.array(s.robots.box_max)
    f = s.formation
    for n in range(1, 31):
        X = initial_positions(n, s)
        assert X.shape == (n, 3)
        assert np.all(X >= lo - 1e-9) and np.all(X <= hi + 1e-9), n
        if n > 1:
            consecutive = np.linalg.norm(np.diff(X, axis=0), axis=1)
            assert np.all(consecutive >= f.d_safe - 1e-9) and np.all(consecutive <= f.d_comm + 1e-9), n
            d = np.linalg.norm(X[:, None] - X[None], axis=2)[np.triu_indices(n, 1)]
            assert d.min() >= f.d_safe - 1e-9, n


def test_initial_spacing_outside_safe_and_comm_range_is_rejected():
    s = load_scenario()
    with pytest.raises(ValueError, match='initial_spacing'):
        dataclasses.replace(s, robots=dataclasses.replace(s.robots, initial_spacing=5.0))


def test_the_prior_of_a_robot_without_tgcs_follows_the_filter_s_birth_std(tmp_path):
    for preset in PRESETS:
        s = load_scenario(preset=preset)
        assert s.reconfig.prior_std == s.filter.birth_std and s.reconfig.short_tgcs == 'prior'
    s = load_scenario(write(tmp_path, {'filter': {'birth_std': [4.0, 4.0, 0.2, 0.2]}}))
    assert s.reconfig.prior_std == (4.0, 4.0, 0.2, 0.2)
    s = load_scenario(write(tmp_path, {'filter': {'birth_std': [4.0, 4.0, 0.2, 0.2]},
                                       'reconfig': {'prior_std': [9.0, 9.0, 1.0, 1.0], 'short_tgcs': 'drop'}}))
    assert s.reconfig.prior_std == (9.0, 9.0, 1.0, 1.0) and s.reconfig.short_tgcs == 'drop'
    with pytest.raises(ConfigError, match='reconfig.short_tgcs'):
        load_scenario(write(tmp_path, {'reconfig': {'short_tgcs': 'pad'}}))
