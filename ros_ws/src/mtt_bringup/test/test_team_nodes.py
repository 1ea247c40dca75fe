"""The one node list (orchestration.team_nodes): start_team's files, the nodes' own names and parameters, the launch file."""

from __future__ import annotations

import importlib.util
import random
import re
from pathlib import Path

import pytest
import yaml

from mtt_bringup import orchestration
from mtt_bringup.orchestration import LAUNCH_ARGUMENTS, TeamRun, launch_run, team_nodes, write_files
from mtt_bringup.scenario import load_scenario

pytestmark = pytest.mark.dds   # the nodes start DDS participants

SRC = Path(__file__).resolve().parents[2]
LAUNCH_FILE = SRC / 'mtt_bringup' / 'launch' / 'team.launch.py'
HAVE_LAUNCH = all(importlib.util.find_spec(m) is not None for m in ('launch', 'launch_ros'))


def _run(tmp_path, robots, record):
    return TeamRun(scenario=load_scenario(None, preset='default'), robots=robots, steps=3, seed=4, fusion='amf',
                   strategy='tc', out_dir=tmp_path / 'run', record=tmp_path / 'r.mcap' if record else None)


def _matches(key: str, fqn: str) -> bool:
    """Whether the parameters-file key ``key`` applies to node ``fqn`` (an exact name or ``/**/name``)."""
    if key.startswith('/**/'):
        return fqn.rsplit('/', 1)[-1] == key[4:]
    return key == fqn


def _console_scripts(package: str) -> dict:
    """``{script: 'module:function'}`` of the package's setup.py."""
    text = (SRC / package / 'setup.py').read_text()
    return dict(re.findall(r"'([\w-]+)\s*=\s*([\w.]+:\w+)'", text))


@pytest.mark.parametrize('robots, record', [(1, False), (3, True)])
def test_the_node_list_is_the_one_start_team_writes_parameters_for(tmp_path, robots, record):
    run = _run(tmp_path, robots, record)
    nodes = team_nodes(run)
    fqns = [n.fqn for n in nodes]
    expected = ({'/recorder'} if record else set()) | {'/base_station', '/world'} | {
        f'/robot_{i}/tracker' for i in range(robots)}
    assert sorted(fqns) == sorted(expected)                  # each once
    path = write_files(run)
    sections = yaml.safe_load(path.read_text())
    for node in nodes:
        assert node.params_file == path
        assert [k for k in sections if _matches(k, node.fqn)], node.fqn
        assert _console_scripts(node.package)[node.executable] == f'{orchestration.NODE_MODULES[node.kind]}:main'
    for key in sections:                                     # no section for a node that is not started
        assert any(_matches(key, f) for f in fqns), key
    world = sections['/world']['ros__parameters']
    assert (world['n_robots'], world['steps'], world['seed'], world['fusion'], world['strategy']) == \
        (robots, 3, 4, 'amf', 'tc')
    assert world['expect_recorder'] is record


def test_every_parameter_in_the_file_is_declared_by_its_node_with_that_value(tmp_path, monkeypatch):
    # the file reaches each node under the name team_nodes gives it: a key the node does not
    # declare would be silently ignored, a node under another name would get nothing
    import rclpy
    from rclpy.context import Context

    from base_station.station_ros import BaseStationNode
    from mtt_bringup.team_recorder_ros import TeamRecorderNode
    from sim_world.world_ros import WorldNode
    from tracker_node.tracker_ros import TrackerNode
    classes = {'recorder': TeamRecorderNode, 'base_station': BaseStationNode, 'tracker': TrackerNode,
               'world': WorldNode}
    run = _run(tmp_path, 2, True)
    path = write_files(run)
    sections = yaml.safe_load(path.read_text())
    context = Context()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(context=context, domain_id=random.SystemRandom().randint(1, 101),
               args=['--ros-args', '--params-file', str(path)])
    try:
        for spec in team_nodes(run):
            node = classes[spec.kind](context=context, namespace=spec.namespace)
            try:
                assert node.get_fully_qualified_name() == spec.fqn
                given = {}
                for key, section in sections.items():
                    if _matches(key, spec.fqn):
                        given.update(_flatten(section['ros__parameters']))
                assert given
                for name, value in given.items():
                    assert node.has_parameter(name), (spec.fqn, name)
                    got = node.get_parameter(name).value
                    assert (list(got) if isinstance(value, list) else got) == value, (spec.fqn, name)
            finally:
                node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _flatten(d: dict, prefix: str = '') -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def test_launch_arguments_are_start_teams_flags_with_its_checks(tmp_path):
    config = tmp_path / 'sc.yaml'
    config.write_text('preset: paper\n')
    run = launch_run({'robots': '3', 'steps': '7', 'seed': '2', 'fusion': 'amf', 'strategy': 'rc',
                      'config': str(config), 'record': str(tmp_path / 'a.mcap'), 'out': str(tmp_path / 'o')})
    assert (run.robots, run.steps, run.seed, run.fusion, run.strategy) == (3, 7, 2, 'amf', 'rc')
    assert run.scenario == load_scenario(str(config)) and run.scenario != load_scenario(None)
    assert run.record == tmp_path / 'a.mcap' and run.out_dir == tmp_path / 'o'
    defaults = launch_run({'out': str(tmp_path / 'd')})
    assert (defaults.robots, defaults.steps, defaults.seed, defaults.record) == (5, 60, 0, None)
    assert defaults.scenario == load_scenario(None, preset='default')
    assert launch_run({'preset': 'paper', 'out': str(tmp_path / 'p')}).scenario == load_scenario(None, preset='paper')
    for args, needle in (({'robots': '0'}, "--robots: expected a positive integer, got '0'"),
                         ({'robots': '31'}, 'at most 30'),
                         ({'preset': 'huge'}, "--preset: invalid choice: 'huge'"),
                         ({'record': 'x.bag'}, "record: expected a path ending in .mcap, got 'x.bag'"),
                         ({'robot': '3'}, 'unknown argument(s) robot')):
        with pytest.raises(ValueError, match=re.escape(needle)):
            launch_run(args)
    assert [name for name, _, _ in LAUNCH_ARGUMENTS] == ['robots', 'steps', 'seed', 'fusion', 'strategy', 'preset',
                                                         'config', 'record', 'out']


def test_the_launch_file_is_installed_by_setup_py():
    text = (SRC / 'mtt_bringup' / 'setup.py').read_text()
    assert "('share/' + package_name + '/launch', glob('launch/*.launch.py'))" in text
    assert LAUNCH_FILE.is_file()


@pytest.mark.skipif(not HAVE_LAUNCH, reason='the launch package is not installed (no PyPI wheel)')
@pytest.mark.parametrize('record', [False, True])
def test_the_launch_file_starts_the_node_list(tmp_path, record):
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.launch_description_sources import get_launch_description_from_python_launch_file
    from launch.utilities import normalize_to_list_of_substitutions, perform_substitutions
    from launch_ros.actions import Node

    description = get_launch_description_from_python_launch_file(str(LAUNCH_FILE))
    declared = [e for e in description.entities if isinstance(e, DeclareLaunchArgument)]
    assert [a.name for a in declared] == [name for name, _, _ in LAUNCH_ARGUMENTS]
    context = LaunchContext()
    given = {'robots': '3', 'steps': '4', 'seed': '1', 'strategy': 'tc', 'out': str(tmp_path / 'run')}
    if record:
        given['record'] = str(tmp_path / 'r.mcap')
    context.launch_configurations.update(given)
    for arg in declared:
        arg.execute(context)                     # the defaults of the others
    [opaque] = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    actions = opaque.execute(context)
    assert all(isinstance(a, Node) for a in actions)

    def text(value):
        return perform_substitutions(context, normalize_to_list_of_substitutions(value))

    started = [(text(a.node_package), text(a.node_executable), text(a._Node__node_name),
                text(a._Node__node_namespace), [str(p.evaluate(context)) for p in a._Node__parameters]) for a in actions]
    run = launch_run(given)
    assert started == [(n.package, n.executable, n.name, n.namespace, [str(n.params_file)]) for n in team_nodes(run)]
    params = yaml.safe_load(Path(started[0][4][0]).read_text())       # written at launch time
    assert params['/world']['ros__parameters']['steps'] == 4
    assert params['/world']['ros__parameters']['expect_recorder'] is record
