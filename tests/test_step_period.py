"""The base station reads and stamps sim time with the scenario's step period (``world.dt``).

The world stamps the robot poses with ``world.dt`` and reads the station's done marker with it;
a station on the default 1 s period would reject the poses of every odd step at ``dt = 0.5`` and
take the others for the wrong step. Checked on the node itself, without a world.
"""

from __future__ import annotations

import dataclasses

import numpy as np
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
        assert sorted(station.poses) == [1, 2] and 'poses' not in station.throttle.rejections
        np.testing.assert_array_equal(station.poses[1], positions)
        # on the default period step 1 (0.5 s) is no step boundary, step 2 (1 s) reads as step 1
        assert default.throttle.rejections.get('poses') == 1 and sorted(default.poses) == [1]
        station._step_done(2)
        [marker] = done
        decoded = convert.done_from_msg(marker, N, HALF_S)          # as the world decodes it
        assert (decoded.sender, decoded.step) == (topics.BASE_STATION_NAME, 2)
    finally:
        station.destroy_node()
        default.destroy_node()
