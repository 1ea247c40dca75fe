"""The in-process layout: every node of a run in this process, on one EventsExecutor.

The executor is spun in slices (:class:`~mtt_runtime.spinning.SliceSpinner`), so that the
orchestrator checks its deadlines and the loss schedule between them. A robot lost by the
scenario's ``failures`` schedule at step ``k`` has its tracker node destroyed once the world
has finished step ``k - 1``.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Callable, Optional

from mtt_msgs_py import topics
from mtt_bringup.orchestration.description import TeamError, TeamRun, due_losses, run_losses, team_nodes, write_files
from mtt_bringup.orchestration.environment import pick_domain_id, run_environment
from mtt_bringup.orchestration.run_folder import with_rejections


class InProcessTeam:
    """Every node of a run in this process, in its own rclpy Context, on one executor.

    Use as a context manager; :meth:`run` spins until the world finishes. The nodes stay
    reachable (``world``, ``base_station``, ``trackers``, ``recorder``) for tests.
    """

    def __init__(self, run: TeamRun) -> None:
        self.run_cfg = run
        self.domain = run.domain_id if run.domain_id is not None else pick_domain_id()
        self.params = write_files(run)
        self.env = run_environment(run, self.domain)
        self.nodes: list = []
        self.executor = None
        self.context = None
        self._saved: dict = {}
        self.losses = run_losses(run)
        #: Robots whose tracker node was destroyed by a scheduled loss.
        self.stopped: set = set()
        self._lost_rejections: dict = {}   # fully qualified name -> rejections of a destroyed tracker

    def __enter__(self) -> 'InProcessTeam':
        import rclpy
        from rclpy.context import Context

        from base_station.station_ros import BaseStationNode
        from mtt_runtime.spinning import make_executor
        from sim_world.world_ros import WorldNode
        from tracker_node.packet_cache import PacketCache
        from tracker_node.tracker_ros import TrackerNode

        run = self.run_cfg
        self._saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain,
                   args=['--ros-args', '--params-file', str(self.params), '--log-level', run.log_level])
        try:
            # one neighbour packet reaches several trackers of this process: decoded once for all
            cache = PacketCache()
            classes = {'base_station': BaseStationNode, 'world': WorldNode,
                       'tracker': lambda **kw: TrackerNode(packet_cache=cache, **kw)}
            if run.fuzz_rate_hz is not None:
                from mtt_bringup.fuzzer_ros import FuzzerNode
                classes['fuzzer'] = FuzzerNode
            if run.record is not None:
                from mtt_bringup.team_recorder_ros import TeamRecorderNode
                classes['recorder'] = TeamRecorderNode
            kinds: dict = {}
            for spec in team_nodes(run):
                node = classes[spec.kind](context=self.context, namespace=spec.namespace)
                if node.get_fully_qualified_name() != spec.fqn:
                    raise TeamError(f'node {node.get_fully_qualified_name()!r}: team_nodes() names it {spec.fqn!r}')
                self.nodes.append(node)
                kinds.setdefault(spec.kind, []).append(node)
            self.recorder = kinds.get('recorder', [None])[0]
            self.fuzzer = kinds.get('fuzzer', [None])[0]
            [self.base_station], self.trackers, [self.world] = kinds['base_station'], kinds['tracker'], kinds['world']
            self.executor = make_executor(context=self.context)
            for node in self.nodes:
                self.executor.add_node(node)
        except ValueError as exc:    # a bad parameter: named by the node's declare()
            self.__exit__(None, None, None)
            raise TeamError(f'a node rejected its parameters: {exc}') from None
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def stop_tracker(self, robot: int) -> None:
        """Destroy robot ``robot``'s tracker node (a scheduled loss); it stays in :attr:`trackers`."""
        node = self.trackers[robot]
        # its rejection counts outlive the node (a destroyed node has no name to ask for)
        self._lost_rejections[node.get_fully_qualified_name()] = node.rejections
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()
        self.stopped.add(robot)
        print(f'team: {topics.robot_ns(robot)}/tracker destroyed: robot {robot} lost from step '
              f'{dict((r, k) for k, r in self.losses)[robot]}', file=sys.stderr)

    def add_node(self, node) -> None:
        """Spin an extra node (e.g. a test probe created in :attr:`context`) with the team."""
        self.nodes.append(node)
        self.executor.add_node(node)

    def run(self, progress: Optional[Callable[[int, int], None]] = None,
            timeout_s: Optional[float] = None) -> dict:
        """Spin until the world has run every step; return its summary."""
        from mtt_runtime.spinning import SliceSpinner
        from mtt_runtime.node_main import StopSignal

        world, run = self.world, self.run_cfg
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        shown = -1
        spinner = SliceSpinner(self.executor, world, 0.05)
        # Ctrl-C interrupts between slices, not inside a node's callback (see StopSignal)
        stop = StopSignal()
        try:
            while not world.finished:
                if stop.requested:
                    raise KeyboardInterrupt(stop.signum)   # the signal number, for the caller's exit code
                if deadline is not None and time.monotonic() > deadline:
                    raise TeamError(f'run did not finish within {timeout_s} s '
                                    f'(step {len(world.log.evaluations)} of {run.steps})')
                if not world.started and time.monotonic() - world.created > run.start_timeout_s:
                    raise TeamError(f'ready barrier not passed within {run.start_timeout_s} s; '
                                    f"waiting for {'; '.join(world.barrier.waiting()) or 'the settle pause'}")
                spinner.spin_slice()
                for robot in due_losses(self.losses, len(world.log.evaluations), self.stopped):
                    self.stop_tracker(robot)
                if progress is not None and len(world.log.evaluations) != shown:
                    shown = len(world.log.evaluations)
                    progress(shown, run.steps)
            linger = time.monotonic() + 0.5  # the recorder receives the summary
            spinner.spin_until(lambda: stop.requested or time.monotonic() >= linger)
        finally:
            stop.restore()
            spinner.close()
        live = [self.base_station, self.world] + [t for i, t in enumerate(self.trackers) if i not in self.stopped]
        return with_rejections(world.summary, {
            **self._lost_rejections,
            **{node.get_fully_qualified_name(): node.rejections
               for node in live + ([self.recorder] if self.recorder else [])
               if getattr(node, 'rejections', None) is not None}})

    def __exit__(self, *exc) -> None:
        import rclpy
        for node in reversed(self.nodes):
            if self.executor is not None:
                self.executor.remove_node(node)
            node.destroy_node()
        self.nodes = []
        if self.executor is not None:
            self.executor.shutdown()
            self.executor = None
        if self.context is not None:
            rclpy.shutdown(context=self.context)
            self.context = None
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_in_process(run: TeamRun, progress: Optional[Callable[[int, int], None]] = None,
                   timeout_s: Optional[float] = None) -> dict:
    """Run every node in this process on one executor; return the summary dict."""
    with InProcessTeam(run) as team:
        return team.run(progress, timeout_s)
