"""Launch the team with ``ros2 launch`` (a source install of ROS 2): the nodes and parameters of start_team.py.

Example::

    ros2 launch mtt_bringup team.launch.py robots:=5 steps:=40 strategy:=tc fusion:=gmf \\
        preset:=paper record:=out/run.mcap

Arguments (``ros2 launch mtt_bringup team.launch.py --show-args``): robots, steps, seed, fusion,
strategy, preset or config (a scenario YAML; the presets are installed in
``share/mtt_bringup/config``), record (an MCAP path, '' = none) and out (the run folder).
The node list, the parameters file and the scenario file come from
:mod:`mtt_bringup.orchestration` (``team_nodes``, ``write_files``), as for start_team.py, so
the two cannot differ. Every node runs in its own process (the console scripts of its package);
the world exits after its last step and the launch then stops the others (the recorder finishes
its MCAP on the SIGINT). The summary is written to ``<out>/summary.json``.

The environment is the user's: choose a ``ROS_DOMAIN_ID`` and, on a shared network,
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Only the BLAS thread count is pinned (to 1 unless
set), as start_team.py pins it, so that a run reproduces the headless engine.
"""

from __future__ import annotations

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from mtt_bringup import blas_threads
from mtt_bringup.orchestration import LAUNCH_ARGUMENTS, launch_run, team_nodes, write_files


def team_actions(context) -> list:
    """The team's ``Node`` actions for the launch arguments in ``context`` (writes the run's files)."""
    run = launch_run({name: LaunchConfiguration(name).perform(context) for name, _, _ in LAUNCH_ARGUMENTS})
    write_files(run)
    env = dict(os.environ)
    blas_threads.pin(env)
    blas = {name: env[name] for name in blas_threads.VARIABLES}
    return [Node(package=node.package, executable=node.executable, name=node.name, namespace=node.namespace,
                 parameters=[str(node.params_file)], additional_env=blas, output='screen',
                 on_exit=[Shutdown(reason='the world finished its run')] if node.kind == 'world' else None)
            for node in team_nodes(run)]


def generate_launch_description() -> LaunchDescription:
    """The launch arguments and the team (built once the arguments are known)."""
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=text)
                              for name, default, text in LAUNCH_ARGUMENTS]
                             + [OpaqueFunction(function=team_actions)])
