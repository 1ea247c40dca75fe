"""The base station and the trackers stamp (and the station reads) sim time with the scenario's
step period (``world.dt``).

The world stamps the robot poses with ``world.dt`` and reads the station's done marker with it;
a station on the default 1 s period would reject the poses of every odd step at ``dt = 0.5`` and
take the others for the wrong step. Checked on the node itself, without a world.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rclpy.parameter import Parameter

from mtt_msgs_py import convert, topics

N, HALF_S = 2, 500_000_000


def _scenario(dt: float):
    from mtt_bringup.scenario import load_scenario
    sc = load_scenario(None, preset='default')
    return dataclasses.replace(sc, world=dataclasses.replace(sc.world, dt=dt), filter=dataclasses.replace(sc.filter, dt=dt))


def test_the_parameters_file_gives_the_station_the_world_s_step_period(tmp_path):
    import yaml

    from mtt_bringup.orchestration import TeamRun, write_files
    for dt, period in ((0.5, HALF_S), (1.0, convert.STEP_PERIOD_NS), (0.1, 100_000_000)):
        run = TeamRun(scenario=_scenario(dt), robots=N, steps=3, out_dir=tmp_path / str(dt))
        params = yaml.safe_load(write_files(run).read_text())
        assert params['/base_station']['ros__parameters']['step_period_ns'] == period
        assert params['/**/tracker']['ros__parameters']['step_period_ns'] == period


def _station(context, period_ns=None):
    from base_station.station_ros import BaseStationNode
    params = [Parameter('n_robots', value=N)]
    if period_ns is not None:
        params.append(Parameter('step_period_ns', value=period_ns))
    return BaseStationNode(context=context, parameter_overrides=params)


def test_a_station_on_the_world_s_period_takes_its_poses_and_stamps_its_done_marker_with_it(context):
    positions = np.arange(3.0 * N).reshape(N, 3)
    station, default = _station(context, HALF_S), _station(context)
    try:
        done = []
        station.pub_done.publish = done.append      # what the world would receive
        for node in (station, default):
            for k in (1, 2):
                node.on_poses(convert.robot_poses_to_msg(k, positions, HALF_S))   # as the world stamps them
        assert sorted(station.poses) == [1, 2] and 'poses' not in station.rejections
        np.testing.assert_array_equal(station.poses[1], positions)
        # on the default period step 1 (0.5 s) is no step boundary, step 2 (1 s) reads as step 1
        assert default.rejections.get('poses') == 1 and sorted(default.poses) == [1]
        station._step_done(2)
        [marker] = done
        decoded = convert.done_from_msg(marker, N, HALF_S)          # as the world decodes it
        assert (decoded.sender, decoded.step) == (topics.BASE_STATION_NAME, 2)
    finally:
        station.destroy_node()
        default.destroy_node()


def test_a_team_at_half_second_steps_keeps_lockstep_and_equals_headless(domain_id, make_scenario, tmp_path):
    # the world reads every done marker (trackers' and station's) with world.dt: a node on the
    # default 1 s period would be taken for late, or for lost, at every step
    from mtt_bringup.engine import HeadlessTeam
    from mtt_bringup.orchestration import TeamRun, run_team
    sc0 = make_scenario([(4, 0)])
    sc = dataclasses.replace(sc0, world=dataclasses.replace(sc0.world, dt=0.5),
                             filter=dataclasses.replace(sc0.filter, dt=0.5))
    run = TeamRun(scenario=sc, robots=3, steps=10, seed=4, strategy='greedy', layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id, step_timeout_s=20.0)
    ros = run_team(run, timeout_s=300.0)
    ref = HeadlessTeam(sc, 3, 4, strategy='greedy').run(10).summary
    assert ros['lockstep_kept'] and not ros['late_steps'] and not ros['losses']
    assert [r['step'] for r in ros['reconfigurations']] == [r['step'] for r in ref['reconfigurations']] == [4]
    for a, b in zip(ros['per_step'], ref['per_step'], strict=True):
        assert a['ospa'] == pytest.approx(b['ospa'], rel=1e-9, abs=1e-12), a['step']
        assert a['cardinality'] == pytest.approx(b['cardinality'], rel=1e-9, abs=1e-12), a['step']
