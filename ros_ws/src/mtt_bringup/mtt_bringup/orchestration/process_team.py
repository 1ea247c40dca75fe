"""The process-per-node layout: every node of a run in its own Python process, supervised.

The recorder, the base station and the world are started as ``python -m <module>``; the
trackers are forked by one :class:`~mtt_bringup.fork_server.ForkServer` that has imported the
tracker's modules once (a start-up of n interpreters costs n imports of rclpy and numpy on the
run's cores). A failing child stops the whole run with its log tail.

A robot lost by the scenario's ``failures`` schedule at step ``k`` has its process killed with
SIGKILL once the world has finished step ``k - 1``. Every node is given the schedule (the
``losses`` parameter), so none waits for it and its own node takes no scan of step ``k`` even
before it is killed.

A tracker or the base station that dies unscheduled (killed from outside, crashed) once the
run has stepped is not an error by itself: the world's liveness rule (``team.node_timeout_s``)
declares the robot lost or the station down, and the run goes on; the orchestrator raises
TeamError only if the world has not declared it within ``2 team.node_timeout_s + 10 s`` of the
death (``liveness.json`` in the run folder). With ``TeamRun.restart_base_station`` a dead
station is started again at once, with ``resume`` set: it takes the configuration in force
(held by the world) and decides from the next degradation.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from typing import Callable, Dict, List, Optional, Set

from mtt_msgs_py import topics
from mtt_bringup.fork_server import ForkServer
from mtt_bringup.orchestration.description import (NODE_MODULES, TeamError, TeamNode, TeamRun, due_losses,
                                                   rejections_dir, run_losses, team_nodes, write_files)
from mtt_bringup.orchestration.environment import participant_profiles, pick_domain_id, run_environment
from mtt_bringup.orchestration.processes import Child, how_it_ended, log_tail, spawn_child, stop_children, \
    wait_rcl_init
from mtt_bringup.orchestration.run_folder import barrier_waits, read_liveness, read_progress, read_rejections, \
    with_rejections, world_finished
from mtt_bringup.orchestration.shared_memory import clean_stale_shared_memory

#: Modules the fork server imports before it forks the trackers: what a tracker needs, no more.
TRACKER_PRELOAD = ('numpy', 'rclpy', 'rclpy.experimental', 'tracker_node.tracker_ros')

#: Base-station restarts a run allows (``TeamRun.restart_base_station``).
MAX_STATION_RESTARTS = 3

#: Time beyond two node timeouts the orchestrator gives the world to declare a dead node [s].
DECLARE_GRACE_S = 10.0

#: Grace after SIGINT for the nodes other than the recorder once the world has finished [s]:
#: longer than a normal stop, and a node stuck in its DDS teardown has nothing left to do.
END_GRACE_S = 8.0

#: Longest wait for the non-tracker nodes to initialise rcl before the trackers start [s].
STARTUP_WAIT_S = 15.0


def namespace_args(node: TeamNode) -> tuple:
    """The ROS arguments that put ``node`` in its namespace (none for ``'/'``)."""
    return () if node.namespace == '/' else ('-r', f'__ns:={node.namespace}')


class ProcessTeam:
    """Every node of a run in its own process, watched until the world has run every step.

    Creating one writes the run's files and resets what an earlier run left in its folder (its
    progress, summary and rejection counts). Use it as a context manager: :meth:`run` starts the
    nodes, watches them and returns the summary; leaving the block stops every process still
    running, closes the fork server and cleans the shared memory, a failed run's too.

    Attributes
    ----------
    run_cfg : TeamRun
        The run.
    children : list of Child
        The running node processes: the other nodes in :func:`team_nodes` order, then the
        trackers in robot order. A restarted base station takes its predecessor's place.
    world : Child or None
        The world's process, once started.
    by_robot : dict of int to Child
        Each robot's tracker process.
    killed : set of int
        Robots whose tracker was killed by the loss schedule.
    restarts : int
        Base-station restarts so far.
    """

    def __init__(self, run: TeamRun) -> None:
        self.run_cfg = run
        self.domain = run.domain_id if run.domain_id is not None else pick_domain_id()
        self.params = write_files(run)
        self.env = run_environment(run, self.domain)
        self.log_dir = run.out_dir / 'log'
        self.progress_file = run.out_dir / 'progress'
        self.summary_file = run.out_dir / 'summary.json'
        self.liveness_file = run.out_dir / 'liveness.json'
        self.progress_file.write_text('0')
        for old in rejections_dir(run).glob('*.json'):
            old.unlink()
        self.summary_file.unlink(missing_ok=True)   # an old run's summary must not pass for this one's
        self.node_args = ['--ros-args', '--params-file', str(self.params), '--log-level', run.log_level]
        nodes = team_nodes(run)
        self.others = [n for n in nodes if n.kind != 'tracker']     # started first, the trackers forked after
        self.trackers = [n for n in nodes if n.kind == 'tracker']
        # a restarted station gets a participant id of its own: the dead one's ports may be left behind
        self.restart_labels = [f'base_station.restart{i}' for i in range(1, MAX_STATION_RESTARTS + 1)] \
            if run.restart_base_station else []
        self.profiles = participant_profiles(self.env, [n.label for n in self.others + self.trackers]
                                             + self.restart_labels, run.out_dir / 'fastdds')
        self.losses = run_losses(run)
        self.children: List[Child] = []
        self.server: Optional[ForkServer] = None
        self.world: Optional[Child] = None
        self.by_robot: Dict[int, Child] = {}
        self.killed: Set[int] = set()
        self.restarts = 0
        self._died: Dict[str, float] = {}   # child name -> when it was seen dead, until the world declares it
        self._tolerated: Set[int] = set()    # ids of the children the world declared lost or down
        self._started_at = 0.0

    def __enter__(self) -> 'ProcessTeam':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, progress: Optional[Callable[[int, int], None]] = None,
            timeout_s: Optional[float] = None) -> dict:
        """Start every node, watch them until the world has finished, stop them; return the summary.

        Raises
        ------
        TeamError
            For a node that could not start or died unexcused, a run over ``timeout_s`` or with
            no step within its start and step timeouts, or a world that ended without its summary.
        """
        self.start()
        self.watch(progress, timeout_s)
        return self.finish(progress)

    def start(self) -> None:
        """Start the other nodes, then fork the trackers once those have initialised rcl."""
        clean_stale_shared_memory()
        for node in self.others:
            self.children.append(self.spawn(node))
        [self.world] = [c for c, n in zip(self.children, self.others) if n.kind == 'world']
        self.start_fork_server()      # it imports while those nodes start
        # n discovering trackers starve the imports of the nodes that gate the barrier (the base
        # station's configuration, the world): those reach rclpy.init first. The trackers then
        # start together: discovery converges faster in one burst than participant by participant.
        wait_rcl_init(self.children, self.log_dir, STARTUP_WAIT_S)
        try:
            for node in self.trackers:
                self.children.append(self.fork(node))
        except RuntimeError as exc:
            raise TeamError(f'cannot start the trackers: {exc}') from None
        self.by_robot = dict(enumerate(self.children[len(self.others):]))
        self.write_pids()
        self._started_at = time.monotonic()

    def spawn(self, node: TeamNode, extra: tuple = (), label: Optional[str] = None) -> Child:
        """Start ``node`` as ``python -m <its module>``.

        ``extra`` are more ROS arguments; ``label`` names the participant profile and the log
        of a restart (default: the node's own label).
        """
        run = self.run_cfg
        profile = self.profiles.get(label or node.label, {})
        return spawn_child(node.label, NODE_MODULES[node.kind], node.params_file, {**self.env, **profile},
                           self.log_dir, (*namespace_args(node), *extra), log_level=run.log_level, log_name=label,
                           cpu_policy=run.cpu_policy)

    def start_fork_server(self) -> None:
        """Start the fork server that forks the trackers, with their modules imported."""
        run = self.run_cfg
        # compiled kernels are loaded once, in the server: every forked tracker shares their pages
        preload = list(TRACKER_PRELOAD) + (['tracker_node.kernels'] if run.scenario.filter.kernel == 'compiled' else [])
        try:
            self.server = ForkServer(self.env, str(run.out_dir.resolve()), preload, timeout_s=run.start_timeout_s,
                                     cpu_policy=run.cpu_policy)
        except RuntimeError as exc:
            raise TeamError(f'cannot start the trackers: {exc}') from None

    def fork(self, node: TeamNode) -> Child:
        """Fork ``node`` (a tracker) from the fork server."""
        log = self.log_dir / f'{node.label.replace("/", "_")}.log'
        proc = self.server.spawn(node.label, NODE_MODULES[node.kind], [*self.node_args, *namespace_args(node)],
                                 str(log), env=self.profiles.get(node.label))
        return Child(node.label, proc, log)

    def write_pids(self) -> None:
        """Write ``pids.json`` to the run folder: every node's process id."""
        (self.run_cfg.out_dir / 'pids.json').write_text(json.dumps({c.name: c.proc.pid for c in self.children},
                                                                   indent=1))

    def watch(self, progress: Optional[Callable[[int, int], None]] = None,
              timeout_s: Optional[float] = None) -> None:
        """Until the world's process ends: stop the lost robots, judge the dead children, check the timeouts."""
        run = self.run_cfg
        shown = -1
        while self.world.proc.poll() is None:
            self.stop_lost_robots()
            for c in list(self.children):
                self.check(c)
            if timeout_s is not None and time.monotonic() - self._started_at > timeout_s:
                raise TeamError(f'run did not finish within {timeout_s} s')
            done = read_progress(self.progress_file)
            if done == 0 and time.monotonic() - self._started_at > run.start_timeout_s + run.step_timeout_s:
                waits = barrier_waits(self.log_dir)
                raise TeamError(f'no step finished within {run.start_timeout_s + run.step_timeout_s:.0f} s of the '
                                'start; ' + ('the ready barrier waits: ' + '; '.join(waits) if waits else
                                             f'logs in {self.log_dir}'))
            if progress is not None and done != shown:
                shown = done
                progress(done, run.steps)
            time.sleep(0.05)

    def stop_lost_robots(self) -> None:
        """SIGKILL the tracker of every robot whose scheduled loss has come."""
        for robot in due_losses(self.losses, read_progress(self.progress_file), self.killed):
            try:
                self.by_robot[robot].proc.send_signal(signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.killed.add(robot)
            print(f'team: {self.by_robot[robot].name} killed (SIGKILL): robot {robot} lost from step '
                  f'{dict((r, k) for k, r in self.losses)[robot]}', file=sys.stderr)

    def check(self, c: Child) -> None:
        """Judge ``c`` if its process has ended unscheduled: restart it, let the run go on without it,
        give the world time to declare it, or raise TeamError."""
        code = c.proc.poll()
        if c is self.world or code is None or c in [self.by_robot[r] for r in self.killed] \
                or id(c) in self._tolerated:
            return
        run = self.run_cfg
        done = read_progress(self.progress_file)
        if (c.name == topics.BASE_STATION_NAME and run.restart_base_station and done > 0
                and self.restarts < MAX_STATION_RESTARTS):
            self.restart_station(c, code)
            return
        if self.declared(c, done):
            self._tolerated.add(id(c))
            print(f'team: {c.name} {how_it_ended(code)} {self.when()}; the world '
                  'declared it ' + ('down' if c.name == topics.BASE_STATION_NAME else 'lost') +
                  '; the run goes on without it', file=sys.stderr)
            return
        first = self._died.setdefault(c.name, time.monotonic())
        if done > 0 and run.node_timeout_s is not None and \
                time.monotonic() - first < 2 * run.node_timeout_s + DECLARE_GRACE_S:
            return    # the world's liveness rule declares it within about a node timeout
        raise TeamError(f'node {c.name} {how_it_ended(code)} {self.when()}; '
                        f'its log ({c.log}) ends with:\n{log_tail(c.log)}')

    def declared(self, c: Child, done: int) -> bool:
        """Whether the world's liveness rule covers the death of ``c`` (after the first step)."""
        if done == 0 or self.run_cfg.node_timeout_s is None:
            return False
        doc = read_liveness(self.liveness_file)
        robot = next((r for r, t in self.by_robot.items() if t is c), None)
        if robot is not None:
            return any(e['robot'] == robot for e in doc.get('lost', []))
        return c.name == topics.BASE_STATION_NAME and any(o.get('to_step') is None
                                                           for o in doc.get('base_station', []))

    def restart_station(self, dead: Child, code: int) -> None:
        """Start the base station again in the place of ``dead``, resuming from the configuration in force."""
        self.restarts += 1
        label = self.restart_labels[self.restarts - 1]
        [spec] = [n for n in self.others if n.kind == 'base_station']
        new = self.spawn(spec, ('-p', 'resume:=true'), label)
        self.children[self.children.index(dead)] = new
        self.write_pids()
        print(f'team: {dead.name} {how_it_ended(code)} {self.when()}; restarted '
              f'(pid {new.proc.pid}, log {new.log}) to resume from the configuration in force',
              file=sys.stderr)

    def when(self) -> str:
        """``'after 3 of 30 steps'`` (the world's progress file), or ``'before the first step'``."""
        done = read_progress(self.progress_file)
        return f'after {done} of {self.run_cfg.steps} steps' if done else 'before the first step'

    def finish(self, progress: Optional[Callable[[int, int], None]] = None) -> dict:
        """Once the world's process has ended: check it finished, stop the others, return the summary."""
        world, run = self.world, self.run_cfg
        if world.proc.returncode != 0:
            if not world_finished(self.progress_file, self.summary_file, run.steps):
                raise TeamError(f'the world {how_it_ended(world.proc.returncode)} {self.when()}; '
                                f'the run cannot go on without its clock; its log ({world.log}) ends with:\n'
                                f'{log_tail(world.log)}')
            print(f'team: the world {how_it_ended(world.proc.returncode)} after its last step and its summary '
                  f'(its teardown; log {world.log})', file=sys.stderr)
        if progress is not None:
            progress(run.steps, run.steps)
        # the others have done their work: one stuck in its middleware teardown is not waited for long
        self.stop(grace_s=END_GRACE_S)
        try:
            with open(self.summary_file, encoding='utf-8') as fh:
                return with_rejections(json.load(fh), read_rejections(rejections_dir(run)))
        except (OSError, ValueError) as exc:
            raise TeamError(f'the world finished but its summary {str(self.summary_file)!r} cannot be read '
                            f'({exc}); its log ({world.log}) ends with:\n{log_tail(world.log)}') from None

    def stop(self, grace_s: float = 30.0) -> None:
        """Stop the recorder, then every other node (:func:`stop_children`, ``grace_s`` after SIGINT).

        The recorder goes first, with the full grace, to finish its MCAP while the other
        participants are still there (31 participants leaving at once flood its ~200 readers
        with unmatch events).
        """
        stop_children([c for c in self.children if c.name == 'recorder'])
        stop_children(self.children, grace_s=grace_s)

    def close(self) -> None:
        """Stop every node still running, close the fork server, clean the shared memory."""
        self.stop()
        if self.server is not None:
            self.server.close()
        clean_stale_shared_memory()     # a node that had to be killed leaves its segments


def run_process_per_node(run: TeamRun, progress: Optional[Callable[[int, int], None]] = None,
                         timeout_s: Optional[float] = None) -> dict:
    """Run every node in its own process; return the summary dict (raises TeamError on failure).

    The run folder gets ``pids.json``: every node's process id.
    """
    with ProcessTeam(run) as team:
        return team.run(progress, timeout_s)
