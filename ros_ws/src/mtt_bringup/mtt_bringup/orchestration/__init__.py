"""Start a whole ROS 2 team: world, base station, n trackers and the MCAP recorder.

Two layouts, same nodes, same parameters file:

* ``process-per-node`` (default): every node in its own Python process
  (:mod:`~mtt_bringup.orchestration.process_team`);
* ``in-process``: every node in this process, on one EventsExecutor
  (:mod:`~mtt_bringup.orchestration.in_process`).

The modules of the package:

* :mod:`~mtt_bringup.orchestration.description`: the run (:class:`TeamRun`), its nodes
  (:func:`team_nodes`) and the files they read (:func:`write_files`);
* :mod:`~mtt_bringup.orchestration.environment`: the environment every process of a run gets;
* :mod:`~mtt_bringup.orchestration.in_process` and
  :mod:`~mtt_bringup.orchestration.process_team`: the two layouts;
* :mod:`~mtt_bringup.orchestration.processes`: starting and stopping node processes;
* :mod:`~mtt_bringup.orchestration.run_folder`: what the nodes leave in the run folder;
* :mod:`~mtt_bringup.orchestration.shared_memory`: Fast DDS shared-memory clean-up;
* :mod:`~mtt_bringup.orchestration.proc_probes`: what ``/proc`` tells about a process.

Used by ``scripts/start_team.py``, by the integration tests and, for its node list and files
(:func:`team_nodes`, :func:`write_files`), by the launch file ``mtt_bringup/launch/team.launch.py``.
"""

from __future__ import annotations

from typing import Callable, Optional

from mtt_bringup.orchestration.description import (FUZZER_NAME, LAUNCH_ARGUMENTS, LAYOUTS, LOG_LEVELS,
                                                   MAX_FUZZ_RATE_HZ, NODE_EXECUTABLES, NODE_MODULES, TeamError,
                                                   TeamNode, TeamRun, launch_run, params_path, rejections_dir,
                                                   run_losses, team_nodes, write_files)
from mtt_bringup.orchestration.environment import (check_rmw, participant_profiles, pick_domain_id, profile_path,
                                                   run_environment)
from mtt_bringup.orchestration.in_process import InProcessTeam, run_in_process
from mtt_bringup.orchestration.proc_probes import catches_signal, thread_states
from mtt_bringup.orchestration.process_team import (DECLARE_GRACE_S, END_GRACE_S, MAX_STATION_RESTARTS,
                                                    STARTUP_WAIT_S, TRACKER_PRELOAD, ProcessTeam,
                                                    run_process_per_node)
from mtt_bringup.orchestration.processes import STACK_DUMP_WAIT_S, Child, spawn_child, stop_children
from mtt_bringup.orchestration.run_folder import barrier_waits, read_rejections, with_rejections, world_finished
from mtt_bringup.orchestration.shared_memory import (ORPHAN_MUTEX_AGE_S, clean_stale_shared_memory,
                                                     remove_unmapped_ports)

__all__ = [
    'DECLARE_GRACE_S', 'END_GRACE_S', 'FUZZER_NAME', 'LAUNCH_ARGUMENTS', 'LAYOUTS', 'LOG_LEVELS', 'MAX_FUZZ_RATE_HZ',
    'MAX_STATION_RESTARTS', 'NODE_EXECUTABLES', 'NODE_MODULES', 'ORPHAN_MUTEX_AGE_S', 'STACK_DUMP_WAIT_S',
    'STARTUP_WAIT_S', 'TRACKER_PRELOAD', 'Child', 'InProcessTeam', 'ProcessTeam', 'TeamError', 'TeamNode', 'TeamRun',
    'barrier_waits', 'catches_signal', 'check_rmw', 'clean_stale_shared_memory', 'launch_run', 'params_path',
    'participant_profiles', 'pick_domain_id', 'profile_path', 'read_rejections', 'rejections_dir',
    'remove_unmapped_ports', 'run_environment', 'run_in_process', 'run_losses', 'run_process_per_node', 'run_team',
    'spawn_child', 'stop_children', 'team_nodes', 'thread_states', 'with_rejections', 'world_finished',
    'write_files',
]


def run_team(run: TeamRun, progress: Optional[Callable[[int, int], None]] = None,
             timeout_s: Optional[float] = None) -> dict:
    """Run the team in ``run.layout`` and return the summary.

    Parameters
    ----------
    run : TeamRun
        The run.
    progress : callable, optional
        Called with ``(steps done, steps)`` as the world advances.
    timeout_s : float, optional
        Longest run [s]; None: no limit.

    Raises
    ------
    TeamError
        For a node that failed to start or died, or a run that did not finish.
    """
    check_rmw(run_environment(run, 0))   # the environment every node gets (the domain does not matter)
    if run.layout == 'in-process':
        return run_in_process(run, progress, timeout_s)
    return run_process_per_node(run, progress, timeout_s)
