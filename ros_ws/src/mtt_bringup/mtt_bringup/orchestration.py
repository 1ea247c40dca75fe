"""Start a whole ROS 2 team: world, base station, n trackers and the MCAP recorder.

Two layouts, same nodes, same parameters file:

* ``process-per-node`` (default): every node in its own Python process (children inherit the
  environment, are stopped with SIGINT so Fast DDS releases its shared memory, and a failing
  child stops the whole run with its log tail);
* ``in-process``: every node in this process, on one EventsExecutor (spun in slices,
  :class:`~mtt_runtime.spinning.SliceSpinner`).

A robot lost by the scenario's ``failures`` schedule at step ``k`` is stopped once the world
has finished step ``k - 1``: its process is killed with SIGKILL (process per node), or its node
is destroyed (in-process). Every node is given the schedule (the ``losses`` parameter), so none
waits for it and its own node takes no scan of step ``k`` even before it is stopped.

Process per node, a tracker or the base station that dies unscheduled (killed from outside,
crashed) once the run has stepped is not an error by itself: the world's liveness rule
(``team.node_timeout_s``) declares the robot lost or the station down, and the run goes on; the
orchestrator raises TeamError only if the world has not declared it within
``2 team.node_timeout_s + 10 s`` of the death (``liveness.json`` in the run folder). With
``TeamRun.restart_base_station`` a dead station is started again at once, with ``resume`` set:
it takes the configuration in force (held by the world) and decides from the next degradation.

Every run gets localhost-only discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` plus the
loopback-only Fast DDS profile shipped in mtt_runtime), its own ``ROS_DOMAIN_ID`` unless the
user set one, and ``ROS_LOG_DIR`` inside the run folder. Used by ``scripts/start_team.py``, by
the integration tests and, for its node list and files (:func:`team_nodes`, :func:`write_files`),
by the launch file ``mtt_bringup/launch/team.launch.py``.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, List, NamedTuple, Optional

import numpy as np
import yaml

from mtt_msgs_py import topics
from mtt_runtime.robot_losses import losses_parameter
from mtt_runtime.node_main import STACK_DUMP_SIGNAL
from mtt_runtime.rejections import REJECTIONS_DIR_ENV
from mtt_runtime.node_params import dataclass_to_parameters
from mtt_bringup import blas_threads
from mtt_bringup.cpu_policy import check_policy, spawning_under
from mtt_bringup.scenario import Scenario
from sim_world.robots import initial_positions

LAYOUTS = ('process-per-node', 'in-process')
LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')

#: Modules the fork server imports before it forks the trackers: what a tracker needs, no more.
TRACKER_PRELOAD = ('numpy', 'rclpy', 'rclpy.experimental', 'tracker_node.tracker_ros')

#: Python module (with a ``main``) of each node kind in the process-per-node layout.
NODE_MODULES = {
    'recorder': 'mtt_bringup.team_recorder_ros',
    'base_station': 'base_station.station_ros',
    'tracker': 'tracker_node.tracker_ros',
    'world': 'sim_world.world_ros',
    'fuzzer': 'mtt_bringup.fuzzer_ros',
}

#: Package and console script (a ``setup.py`` entry point to the module's ``main``) of each node kind.
NODE_EXECUTABLES = {
    'recorder': ('mtt_bringup', 'team_recorder'),
    'base_station': ('base_station', 'base_station'),
    'tracker': ('tracker_node', 'tracker'),
    'world': ('sim_world', 'world'),
    'fuzzer': ('mtt_bringup', 'fuzzer'),
}

#: Name of the fuzzer node (:mod:`mtt_bringup.fuzzer_ros`), started with ``TeamRun.fuzz_rate_hz``.
FUZZER_NAME = 'fuzzer'

#: Highest ``TeamRun.fuzz_rate_hz`` [messages per second per topic] (the node's parameter range).
MAX_FUZZ_RATE_HZ = 1000.0


class TeamError(RuntimeError):
    """A node failed to start or died; the message names it and quotes its log."""


@dataclass
class TeamRun:
    """Everything that defines one ROS run of the team."""

    scenario: Scenario
    robots: int
    steps: int
    seed: int = 0
    fusion: str = 'gmf'
    strategy: str = 'none'
    layout: str = 'process-per-node'
    out_dir: Path = Path('out/run')
    record: Optional[Path] = None
    rate_hz: Optional[float] = None
    domain_id: Optional[int] = None
    step_timeout_s: float = 60.0
    #: A tracker's wait for a neighbour's packet before it fuses a round without it [s].
    round_timeout_s: float = 10.0
    start_timeout_s: float = 60.0
    #: How long a ready-barrier item stays missing before a node logs it [s] (None: the nodes'
    #: default, ``mtt_runtime.ready_barrier.BARRIER_LOG_AFTER_S``).
    barrier_log_after_s: Optional[float] = None
    burn_in: Optional[int] = None
    extra_env: dict = field(default_factory=dict)
    #: Severity threshold of the nodes' ROS logs ('debug', 'info', 'warn', 'error', 'fatal').
    log_level: str = 'info'
    #: Start the fuzzer node: this many malformed messages per second on each decoded topic
    #: (None: no fuzzer). Every one is rejected, so the results equal a run without it.
    fuzz_rate_hz: Optional[float] = None
    #: Process per node: start a base station that died again, resuming from the configuration in force.
    restart_base_station: bool = False
    #: Process per node: the CPU scheduling policy of the nodes' processes
    #: (:data:`mtt_bringup.cpu_policy.POLICIES`; ``batch``: no wake-up preemption). The
    #: in-process layout runs in the caller's process and keeps its policy.
    cpu_policy: str = 'batch'

    @property
    def node_timeout_s(self) -> Optional[float]:
        """The liveness rule's wait (``team.node_timeout_s`` against ``step_timeout_s``); None = no rule."""
        return self.scenario.team.node_timeout(self.step_timeout_s)

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f'layout: expected one of {LAYOUTS}, got {self.layout!r}')
        if self.log_level not in LOG_LEVELS:
            raise ValueError(f'log_level: expected one of {LOG_LEVELS}, got {self.log_level!r}')
        if self.fuzz_rate_hz is not None and not 0.0 < self.fuzz_rate_hz <= MAX_FUZZ_RATE_HZ:
            raise ValueError(f'fuzz_rate_hz: expected a rate in (0, {MAX_FUZZ_RATE_HZ:g}] messages/s, '
                             f'got {self.fuzz_rate_hz!r}')
        if self.barrier_log_after_s is not None and not 0.0 < self.barrier_log_after_s <= 3600.0:
            raise ValueError(f'barrier_log_after_s: expected a time in (0, 3600] s, got {self.barrier_log_after_s!r}')
        self.out_dir = Path(self.out_dir)
        self.node_timeout_s  # ValueError naming team.node_timeout_s if it is not shorter than step_timeout_s
        if self.restart_base_station and self.layout != 'process-per-node':
            raise ValueError(f'restart_base_station: needs layout process-per-node, got {self.layout!r}')
        check_policy(self.cpu_policy)


def profile_path() -> str:
    """Path of the loopback-only Fast DDS profile (installed next to mtt_runtime)."""
    import mtt_runtime
    return str(Path(mtt_runtime.__file__).resolve().parent / 'fastdds_localhost.xml')


def pick_domain_id() -> int:
    """A ROS domain id for a new run: ``ROS_DOMAIN_ID`` if the user set one, else random 1..101."""
    env = os.environ.get('ROS_DOMAIN_ID')
    if env not in (None, ''):
        return int(env)
    return random.SystemRandom().randint(1, 101)


def run_environment(run: TeamRun, domain_id: int) -> dict:
    """The environment every process of the run uses (children inherit it)."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_LOG_DIR'] = str((run.out_dir / 'log').resolve())
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile_path())
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    # a node's log lines reach its file as they are written, not when it exits
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    blas_threads.pin(env)  # many processes on few cores; and the same as the orchestrator's
    env[REJECTIONS_DIR_ENV] = str(rejections_dir(run))   # each node's rejected messages, at its exit
    env.update(run.extra_env)
    return env


def participant_profiles(env: dict, names: list, folder: Path) -> dict:
    """One Fast DDS profile per node, each with its own ``participantID``: ``{name: env update}``.

    Without an explicit id, Fast DDS picks a participant id (and its ports) by probing, and
    participants created at the same moment can pick the same one: the loser fails with
    ``open_and_lock_file failed`` on its shared-memory port and can stay unmatched. The
    profiles copy the run's profile (our loopback profile) and add the id; a profile the user
    set is kept as it is (empty result).
    """
    base = Path(env.get('FASTRTPS_DEFAULT_PROFILES_FILE', ''))
    if base != Path(profile_path()) or not base.is_file():
        return {}
    text = base.read_text(encoding='utf-8')
    if text.count('<rtps>') != 1:
        return {}
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for pid, name in enumerate(names):
        path = folder / f"{name.strip('/').replace('/', '_')}.xml"
        path.write_text(text.replace('<rtps>', f'<rtps>\n        <participantID>{pid}</participantID>'),
                        encoding='utf-8')
        out[name] = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(path.resolve())}
    return out


class TeamNode(NamedTuple):
    """One node of a run: what to start, under which name, with which parameters file.

    Attributes
    ----------
    package, executable : str
        The node's ROS package and console script (``ros2 run <package> <executable>``).
    name, namespace : str
        Its ROS name (the name its class gives it) and namespace (``'/'`` or ``'/robot_<i>'``).
    params_file : Path
        The run's parameters file, keyed by node name (:func:`write_files`).
    kind : str
        Its key in :data:`NODE_MODULES` and :data:`NODE_EXECUTABLES`.
    """

    package: str
    executable: str
    name: str
    namespace: str
    params_file: Path
    kind: str

    @property
    def fqn(self) -> str:
        """Fully qualified node name, e.g. ``/robot_0/tracker``: what the ready barriers expect."""
        return f"{self.namespace.rstrip('/')}/{self.name}"

    @property
    def label(self) -> str:
        """The name without its leading slash (``robot_0/tracker``): log files, ``pids.json``."""
        return self.fqn.lstrip('/')


def params_path(run: TeamRun) -> Path:
    """The run's parameters file (written by :func:`write_files`)."""
    return (run.out_dir / 'params.yaml').resolve()


def team_nodes(run: TeamRun) -> List[TeamNode]:
    """Every node of ``run``: the recorder (with ``run.record``), the base station, the trackers, the world.

    The one node list that both layouts of the orchestrator and the launch file
    (``mtt_bringup/launch/team.launch.py``) start, so they cannot differ; the names are those
    the nodes' ready barriers wait for (:func:`mtt_msgs_py.topics.node_fqn`).
    """
    params = params_path(run)

    def node(kind: str, name: str, namespace: str = '/') -> TeamNode:
        package, executable = NODE_EXECUTABLES[kind]
        return TeamNode(package, executable, name, namespace, params, kind)

    nodes = [node('recorder', topics.RECORDER_NAME)] if run.record is not None else []
    nodes.append(node('base_station', topics.BASE_STATION_NAME))
    nodes.extend(node('tracker', topics.TRACKER_NAME, f'/{topics.robot_ns(i)}') for i in range(run.robots))
    nodes.append(node('world', topics.WORLD_NAME))
    if run.fuzz_rate_hz is not None:
        nodes.append(node('fuzzer', FUZZER_NAME))
    return nodes


#: The launch file's arguments ``(name, default, description)``; all but ``record`` and ``out``
#: are the start_team flags of the same name, checked by the same parser (:func:`launch_run`).
LAUNCH_ARGUMENTS = (
    ('robots', '5', 'team size n'),
    ('steps', '60', 'number of time steps K'),
    ('seed', '0', 'random seed'),
    ('fusion', 'gmf', 'fusion rule (the table tracker_node.fusion_rules)'),
    ('strategy', 'none', 'reconfiguration strategy: tc, rc, greedy, random or none'),
    ('preset', 'default', 'scenario preset when no config is given: default or paper '
                          '(their files are installed in share/mtt_bringup/config)'),
    ('config', '', "scenario YAML file, may start with 'preset: paper' ('' = the preset alone)"),
    ('record', '', "record every topic to this MCAP file ('' = no recording)"),
    ('out', '', "run folder for the parameters, scenario, logs and summary ('' = out/team-<time>)"),
)


def launch_run(arguments: dict) -> TeamRun:
    """The run that the launch file's ``arguments`` (names of :data:`LAUNCH_ARGUMENTS`) describe.

    The values are strings, as ``ros2 launch`` gives them; missing ones take their defaults. They
    are checked as start_team.py checks its flags (the same parser and scenario loading).

    Raises
    ------
    ValueError
        For an unknown argument or a bad value; the message names the argument and the value.
    """
    import argparse

    from mtt_bringup.cli import add_run_arguments, scenario_from_args

    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:
            raise ValueError(f'team.launch.py: {message}')

    defaults = {name: default for name, default, _ in LAUNCH_ARGUMENTS}
    unknown = sorted(set(arguments) - set(defaults))
    if unknown:
        raise ValueError(f"team.launch.py: unknown argument(s) {', '.join(unknown)}; expected {', '.join(defaults)}")
    values = {**defaults, **{k: str(v) for k, v in arguments.items()}}
    parser = Parser(prog='team.launch.py')
    add_run_arguments(parser)
    argv = [item for name in ('robots', 'steps', 'seed', 'fusion', 'strategy', 'preset', 'config')
            if values[name] != '' for item in (f'--{name}', values[name])]
    args = parser.parse_args(argv)
    scenario = scenario_from_args(parser, args)
    record = values['record'] or None
    if record is not None and not record.endswith('.mcap'):
        raise ValueError(f'team.launch.py: record: expected a path ending in .mcap, got {record!r}')
    out_dir = Path(values['out'] or f'out/team-{time.strftime("%Y%m%d-%H%M%S")}')
    return TeamRun(scenario=scenario, robots=args.robots, steps=args.steps, seed=args.seed, fusion=args.fusion,
                   strategy=args.strategy, out_dir=out_dir, record=None if record is None else Path(record))


def write_files(run: TeamRun) -> Path:
    """Write the run's scenario YAML and the parameters file keyed by node name; return the latter."""
    run.out_dir.mkdir(parents=True, exist_ok=True)
    (run.out_dir / 'log').mkdir(exist_ok=True)
    scenario_file = (run.out_dir / 'scenario.yaml').resolve()
    with open(scenario_file, 'w', encoding='utf-8') as fh:
        yaml.safe_dump(run.scenario.to_dict(), fh, sort_keys=False)
    sc = run.scenario
    init = initial_positions(run.robots, sc)
    losses = losses_parameter(run_losses(run))
    log_after = {} if run.barrier_log_after_s is None else {'barrier_log_after_s': float(run.barrier_log_after_s)}
    barrier = {'expect_recorder': run.record is not None, **log_after}   # every node's ready barrier
    world = {**barrier,
        'scenario_file': str(scenario_file), 'n_robots': run.robots, 'seed': run.seed, 'steps': run.steps,
        'fusion': run.fusion, 'strategy': run.strategy, 'layout': run.layout,
        'edge_budget': int(sc.reconfig.edge_budget), 'consensus_rounds': int(sc.filter.rounds(run.robots)),
        'mode': 'rate' if run.rate_hz else 'lockstep', 'rate_hz': float(run.rate_hz or 2.0),
        'step_timeout_s': float(run.step_timeout_s),
        # the run folder's copy (the orchestrator reads it back; start_team.py writes --summary)
        'summary_path': str((run.out_dir / 'summary.json').resolve()),
        'burn_in': -1 if run.burn_in is None else int(run.burn_in),
        'progress_path': str((run.out_dir / 'progress').resolve()),
        'liveness_path': str((run.out_dir / 'liveness.json').resolve()),
    }
    lease = float(run.node_timeout_s or 0.0)
    tracker = {**barrier, 'n_robots': run.robots, 'fusion': run.fusion, 'use_sim_time': True,
               'round_timeout_s': float(run.round_timeout_s),
               'drop_rate': float(sc.faults.drop_rate), 'seed': run.seed, 'losses': losses,
               'liveliness_lease_s': lease, 'step_period_ns': int(round(sc.world.dt * 1e9)),
               'filter': dataclass_to_parameters(sc.filter)}
    base = {**barrier, 'n_robots': run.robots, 'fusion': run.fusion, 'strategy': run.strategy, 'seed': run.seed,
            'use_sim_time': True, 'losses': losses, 'liveliness_lease_s': lease,
            'step_period_ns': int(round(sc.world.dt * 1e9)),
            'initial_positions': [float(v) for v in np.asarray(init, dtype=float).reshape(-1)],
            'reconfig': dataclass_to_parameters(sc.reconfig),
            'formation': dataclass_to_parameters(sc.formation)}
    params = {
        '/world': {'ros__parameters': world},
        '/base_station': {'ros__parameters': base},
        '/**/tracker': {'ros__parameters': tracker},
    }
    if run.fuzz_rate_hz is not None:
        params['/' + FUZZER_NAME] = {'ros__parameters': {
            'n_robots': run.robots, 'consensus_rounds': int(sc.filter.rounds(run.robots)),
            'rate_hz': float(run.fuzz_rate_hz), 'seed': run.seed, 'step_period_ns': int(round(sc.world.dt * 1e9))}}
    if run.record is not None:
        params['/recorder'] = {'ros__parameters': {**log_after,
            'output': str(Path(run.record).resolve()), 'team_size': run.robots, 'use_sim_time': True,
            'step_period_ns': int(round(sc.world.dt * 1e9))}}
    path = params_path(run)
    with open(path, 'w', encoding='utf-8') as fh:
        yaml.safe_dump(params, fh, sort_keys=False)
    return path


def run_losses(run: TeamRun) -> list:
    """The run's scheduled robot losses ``[(step, robot), ...]`` (``failures`` of its scenario).

    Raises
    ------
    ValueError
        For a schedule that does not fit the team (a robot outside it, lost twice, or all lost).
    """
    return run.scenario.failures.schedule(run.robots, run.seed, run.steps)


def rejections_dir(run: TeamRun) -> Path:
    """The folder where the nodes of a process-per-node run write their rejected-message counts."""
    return (run.out_dir / 'rejections').resolve()


def read_rejections(folder: Path) -> dict:
    """``{node name: {key: count}}`` from the files the nodes wrote at exit (:func:`mtt_runtime.rejections.write_rejections`).

    A node that was killed (a scheduled loss) wrote none; an unreadable file is skipped.
    """
    out = {}
    for path in sorted(folder.glob('*.json')):
        try:
            entry = json.loads(path.read_text(encoding='utf-8'))
            out[str(entry['node'])] = {str(k): int(v) for k, v in entry['rejections'].items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
    return out


def with_rejections(summary: dict, counts: dict) -> dict:
    """``summary`` with ``rejected_messages``: ``{node: {key: count}}`` of the messages each node's
    decoders rejected (the key names the subscription: ``tgc``, ``meas``, ``config``, ``est``, ...),
    nodes that rejected none left out, and ``rejected_total``."""
    kept = {node: dict(sorted((k, int(v)) for k, v in c.items() if v)) for node, c in sorted(counts.items())}
    kept = {node: c for node, c in kept.items() if c}
    return {**summary, 'rejected_messages': kept, 'rejected_total': int(sum(sum(c.values()) for c in kept.values()))}


def _due_losses(losses: list, done: int, stopped: set) -> list:
    """The robots whose loss step ``k`` has come (``done >= k`` steps finished) and who are not
    stopped yet."""
    return [robot for step, robot in losses if done >= step and robot not in stopped]


def _read_liveness(path: Path) -> dict:
    """The world's liveness declarations: ``{'lost': [{'step', 'robot', 'detected'}], 'base_station': [...]}``."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {'lost': [], 'base_station': []}


def _read_progress(path: Path) -> int:
    try:
        return int(path.read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def world_finished(progress_file: Path, summary_file: Path, steps: int) -> bool:
    """Whether the world ran all ``steps`` and wrote its summary (then how its process ended
    afterwards, e.g. a teardown that ended itself, does not change the run's result)."""
    return _read_progress(progress_file) >= steps and summary_file.is_file()


# -- in-process layout ------------------------------------------------------------------------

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
        from tracker_node.tracker_ros import TrackerNode

        run = self.run_cfg
        self._saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain,
                   args=['--ros-args', '--params-file', str(self.params), '--log-level', run.log_level])
        try:
            classes = {'base_station': BaseStationNode, 'tracker': TrackerNode, 'world': WorldNode}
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
                for robot in _due_losses(self.losses, len(world.log.evaluations), self.stopped):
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


# -- process-per-node layout ------------------------------------------------------------------

@dataclass
class _Child:
    name: str
    proc: subprocess.Popen
    log: Path


def _spawn(name: str, module: str, params: Path, env: dict, log_dir: Path, extra: tuple = (),
           log_level: str = 'info', log_name: Optional[str] = None, cpu_policy: Optional[str] = None) -> _Child:
    log = log_dir / f'{(log_name or name).strip("/").replace("/", "_")}.log'
    fh = open(log, 'w', encoding='utf-8')
    cmd = [sys.executable, '-m', module, '--ros-args', '--params-file', str(params), '--log-level', log_level,
           *extra]
    with spawning_under(cpu_policy):
        proc = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    fh.close()
    return _Child(name, proc, log)


def _how_it_ended(code: int) -> str:
    """``'exited with code 2'``, or ``'was killed by SIGKILL'`` for a child ended by a signal."""
    if code < 0:
        try:
            return f'was killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'was killed by signal {-code}'
    return f'exited with code {code}'


def _when(progress_file: Path, steps: int) -> str:
    """``'after 3 of 30 steps'`` (the world's progress file), or ``'before the first step'``."""
    done = _read_progress(progress_file)
    return f'after {done} of {steps} steps' if done else 'before the first step'


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
    except OSError:
        return '(no log)'


def stop_children(children: list, grace_s: float = 30.0) -> None:
    """SIGINT every live child, wait ``grace_s``, then SIGTERM, then SIGKILL the stragglers.

    SIGINT is repeated every second of the grace: a node that is still starting (a forked
    tracker before its handler is installed, its SIGINT ignored like the fork server's) loses the
    first one, and a node that is already stopping ignores the repeats. A child that needs more
    than SIGINT is named on stderr with its threads' kernel states (:func:`thread_states`), and
    told to write its Python stacks to its log (:data:`STACK_DUMP_SIGNAL`, if it handles it)
    before it is sent SIGTERM: that is where it hung.
    """
    def send(live: list, sig: int) -> None:
        for c in live:
            try:
                c.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        live = [c for c in children if c.proc.poll() is None]
        if not live:
            return
        if sig == signal.SIGTERM:
            for c in live:
                print(f'team: {c.name} (pid {c.proc.pid}) did not stop on SIGINT; its threads: '
                      f"{'; '.join(thread_states(c.proc.pid)) or 'unknown'}", file=sys.stderr)
            dumping = [c for c in live if catches_signal(c.proc.pid, STACK_DUMP_SIGNAL)]
            send(dumping, STACK_DUMP_SIGNAL)
            if dumping:
                time.sleep(STACK_DUMP_WAIT_S)
        if sig != signal.SIGINT:
            print(f"team: {', '.join(c.name for c in live)} still running; sending {signal.Signals(sig).name}",
                  file=sys.stderr)
        send(live, sig)
        end = time.monotonic() + wait
        again = time.monotonic() + 1.0
        while time.monotonic() < end and any(c.proc.poll() is None for c in live):
            time.sleep(0.05)
            if sig == signal.SIGINT and time.monotonic() >= again:
                send([c for c in live if c.proc.poll() is None], sig)
                again += 1.0


#: Time a straggler is given to write its stacks to its log before it is sent SIGTERM [s].
STACK_DUMP_WAIT_S = 0.5


def thread_states(pid: int) -> List[str]:
    """``'<thread name> <state> <kernel wait channel>'`` of every thread of ``pid`` (from /proc).

    Empty if the process is gone or /proc is not readable. The state is the kernel's letter
    (R running, S sleeping, D uninterruptible, T stopped); the wait channel names the kernel
    function a sleeping thread waits in (``futex_wait_queue``: a lock or condition variable).
    """
    out = []
    try:
        tids = sorted(os.listdir(f'/proc/{pid}/task'), key=int)
    except OSError:
        return out
    for tid in tids:
        base = f'/proc/{pid}/task/{tid}'
        try:
            stat = Path(f'{base}/stat').read_text()
            comm = stat[stat.index('(') + 1:stat.rindex(')')]
            state = stat[stat.rindex(')') + 2:].split(' ', 1)[0]
            wchan = Path(f'{base}/wchan').read_text().strip() or '-'
        except (OSError, ValueError):
            continue
        out.append(f'{comm} {state} {wchan if wchan != "0" else "-"}')
    return out


def catches_signal(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (``SigCgt`` of /proc/<pid>/status)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('SigCgt:'):
                return bool(int(line.split()[1], 16) >> (int(signum) - 1) & 1)
    except (OSError, ValueError, IndexError):
        pass
    return False


#: Base-station restarts a run allows (``TeamRun.restart_base_station``).
MAX_STATION_RESTARTS = 3

#: Time beyond two node timeouts the orchestrator gives the world to declare a dead node [s].
DECLARE_GRACE_S = 10.0

#: Grace after SIGINT for the nodes other than the recorder once the world has finished [s]:
#: longer than a normal stop, and a node stuck in its DDS teardown has nothing left to do.
END_GRACE_S = 8.0

#: Longest wait for the non-tracker nodes to initialise rcl before the trackers start [s].
STARTUP_WAIT_S = 15.0


def clean_stale_shared_memory() -> Optional[str]:
    """Remove the Fast DDS shared-memory files that no live process holds (``fastdds shm clean``).

    A process killed with SIGKILL leaves its ports and segments in /dev/shm; a new participant
    that picks the same port then fails with ``open_and_lock_file failed`` and can stay
    unmatched. Fast DDS's own tool only removes files whose lock no process holds, so other
    runs on the machine are untouched. Returns the tool's output, or None if the tool is not
    installed or failed (then nothing is cleaned).
    """
    tool = Path(sys.prefix) / 'tools' / 'fastdds' / 'fastdds.py'
    if not tool.is_file():
        return None
    try:
        res = subprocess.run([sys.executable, str(tool), 'shm', 'clean'], capture_output=True, text=True,
                             timeout=30, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired):
        return None
    remove_unmapped_ports()
    return res.stdout if res.returncode == 0 else None


def _mapped_shm_files() -> Optional[set]:
    """Names of the /dev/shm files some process maps; None without /proc.

    A process whose map this user may not read (a sandbox's init, another user's daemon) was
    not started by a run of this user, so it cannot be a participant of ours, and is skipped.
    """
    if not Path('/proc/self/maps').exists():
        return None
    mapped = set()
    for maps in Path('/proc').glob('[0-9]*/maps'):
        try:
            text = maps.read_text(errors='replace')
        except (FileNotFoundError, ProcessLookupError, PermissionError):   # gone, or not ours
            continue
        for line in text.splitlines():
            at = line.find('/dev/shm/')
            if at >= 0:
                mapped.add(line[at + len('/dev/shm/'):].split(' ')[0])
    return mapped


#: A port mutex without its port is removed only once it is this old [s]: a participant opening
#: a port takes the mutex first and creates the port file right after.
ORPHAN_MUTEX_AGE_S = 60.0


def remove_unmapped_ports(shm: Path = Path('/dev/shm'), mutex_age_s: float = ORPHAN_MUTEX_AGE_S) -> list:
    """Remove the Fast DDS port files that no process maps, and the mutexes of ports that are gone.

    A port's owner maps it (``fastrtps_port<N>``) for as long as it listens, so a port no process
    maps belongs to a participant that is gone. ``fastdds shm clean`` judges by the port's lock
    file and leaves the ports of a participant that died without one; a new participant given
    that port number then fails to open it.

    A port's mutex (``sem.fastrtps_port<N>_mutex``) is opened only around each access, so a live
    port's mutex is not mapped either: it is removed when neither its port nor the port's lock
    file (``_el``, ``_sl``) exists, no process maps it, and it is ``mutex_age_s`` old. Fast DDS
    itself and the tool leave such mutexes behind, one file per port number ever used.
    Returns the names removed.
    """
    import re
    mapped = _mapped_shm_files()
    if mapped is None:
        return []
    port = re.compile(r'^fastrtps_port\d+$')
    mutex = re.compile(r'^sem\.(fastrtps_port\d+)_mutex$')
    removed = []
    for path in shm.glob('*fastrtps_port*'):
        if port.match(path.name) and path.name not in mapped:
            try:
                path.unlink()
                removed.append(path.name)
            except OSError:
                continue
    now = time.time()
    for path in shm.glob('sem.fastrtps_port*_mutex'):
        hit = mutex.match(path.name)
        if hit is None or path.name in mapped:
            continue
        owner = hit.group(1)
        if any((shm / f'{owner}{suffix}').exists() for suffix in ('', '_el', '_sl')):
            continue
        try:
            if now - path.stat().st_mtime < mutex_age_s:
                continue
            path.unlink()
            removed.append(path.name)
        except OSError:
            continue
    return sorted(removed)


def _wait_rcl_init(children: list, log_dir: Path, timeout_s: float) -> bool:
    """Wait until every child has initialised rcl or exited (True), or ``timeout_s`` passes (False).

    rcl creates the process's log file ``<executable>_<pid>_<time>.log`` in ``ROS_LOG_DIR`` in
    ``rclpy.init``, after the middleware has created the process's DDS participant. Without
    those files (logging to files disabled) this returns False after ``timeout_s``.
    """
    end = time.monotonic() + timeout_s
    while True:
        names = [p.name for p in log_dir.glob('*_*_*.log')]
        if all(c.proc.poll() is not None or any(f'_{c.proc.pid}_' in name for name in names) for c in children):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)


def run_process_per_node(run: TeamRun, progress: Optional[Callable[[int, int], None]] = None,
                         timeout_s: Optional[float] = None) -> dict:
    """Run every node in its own process; return the summary dict (raises TeamError on failure).

    The recorder, the base station and the world are started as ``python -m <module>``; the
    trackers are forked by one :class:`~mtt_bringup.fork_server.ForkServer` that has imported
    the tracker's modules once (a start-up of n interpreters costs n imports of rclpy and
    numpy on the run's cores). The run folder gets ``pids.json``: every node's process id.
    """
    from mtt_bringup.fork_server import ForkServer

    domain = run.domain_id if run.domain_id is not None else pick_domain_id()
    params = write_files(run)
    env = run_environment(run, domain)
    log_dir = run.out_dir / 'log'
    progress_file = run.out_dir / 'progress'
    progress_file.write_text('0')
    for old in rejections_dir(run).glob('*.json'):
        old.unlink()
    summary_file = run.out_dir / 'summary.json'
    summary_file.unlink(missing_ok=True)   # an old run's summary must not pass for this one's
    children: list = []
    server: Optional[ForkServer] = None
    node_args = ['--ros-args', '--params-file', str(params), '--log-level', run.log_level]

    nodes = team_nodes(run)
    others = [n for n in nodes if n.kind != 'tracker']     # started first, the trackers forked after
    trackers = [n for n in nodes if n.kind == 'tracker']
    # a restarted station gets a participant id of its own: the dead one's ports may be left behind
    restart_labels = [f'base_station.restart{i}' for i in range(1, MAX_STATION_RESTARTS + 1)] \
        if run.restart_base_station else []
    profiles = participant_profiles(env, [n.label for n in others + trackers] + restart_labels,
                                    run.out_dir / 'fastdds')

    def namespace_args(node: TeamNode) -> tuple:
        return () if node.namespace == '/' else ('-r', f'__ns:={node.namespace}')

    def spawn(node: TeamNode) -> _Child:
        return _spawn(node.label, NODE_MODULES[node.kind], node.params_file, {**env, **profiles.get(node.label, {})},
                      log_dir, namespace_args(node), log_level=run.log_level, cpu_policy=run.cpu_policy)

    def fork(node: TeamNode) -> _Child:
        log = log_dir / f'{node.label.replace("/", "_")}.log'
        return _Child(node.label, server.spawn(node.label, NODE_MODULES[node.kind], [*node_args, *namespace_args(node)],
                                               str(log), env=profiles.get(node.label)), log)

    try:
        clean_stale_shared_memory()
        for node in others:
            children.append(spawn(node))
        [world] = [c for c, n in zip(children, others) if n.kind == 'world']
        try:      # the server imports while those nodes start
            # compiled kernels are loaded once, in the server: every forked tracker shares their pages
            preload = list(TRACKER_PRELOAD) + (['tracker_node.kernels'] if run.scenario.filter.kernel == 'compiled' else [])
            server = ForkServer(env, str(run.out_dir.resolve()), preload, timeout_s=run.start_timeout_s,
                                cpu_policy=run.cpu_policy)
        except RuntimeError as exc:
            raise TeamError(f'cannot start the trackers: {exc}') from None
        # n discovering trackers starve the imports of the nodes that gate the barrier (the base
        # station's configuration, the world): those reach rclpy.init first. The trackers then
        # start together: discovery converges faster in one burst than participant by participant.
        _wait_rcl_init(children, log_dir, STARTUP_WAIT_S)
        try:
            for node in trackers:
                children.append(fork(node))
        except RuntimeError as exc:
            raise TeamError(f'cannot start the trackers: {exc}') from None
        (run.out_dir / 'pids.json').write_text(json.dumps({c.name: c.proc.pid for c in children}, indent=1))
        start = time.monotonic()
        shown = -1
        losses, killed = run_losses(run), set()
        by_robot = dict(enumerate(children[len(others):]))   # the trackers, in robot order
        liveness_file = run.out_dir / 'liveness.json'
        died: dict = {}         # child name -> when it was seen dead, until the world declares it
        tolerated: set = set()  # names of children the world declared lost or down
        restarts = 0

        def declared(c: _Child, done: int) -> bool:
            """Whether the world's liveness rule covers the death of ``c`` (after the first step)."""
            if done == 0 or run.node_timeout_s is None:
                return False
            doc = _read_liveness(liveness_file)
            robot = next((r for r, t in by_robot.items() if t is c), None)
            if robot is not None:
                return any(e['robot'] == robot for e in doc.get('lost', []))
            return c.name == topics.BASE_STATION_NAME and any(o.get('to_step') is None
                                                               for o in doc.get('base_station', []))

        while world.proc.poll() is None:
            for robot in _due_losses(losses, _read_progress(progress_file), killed):
                try:
                    by_robot[robot].proc.send_signal(signal.SIGKILL)
                except ProcessLookupError:
                    pass
                killed.add(robot)
                print(f'team: {by_robot[robot].name} killed (SIGKILL): robot {robot} lost from step '
                      f'{dict((r, k) for k, r in losses)[robot]}', file=sys.stderr)
            for c in list(children):
                code = c.proc.poll()
                if c is world or code is None or c in [by_robot[r] for r in killed] or id(c) in tolerated:
                    continue
                done = _read_progress(progress_file)
                if (c.name == topics.BASE_STATION_NAME and run.restart_base_station and done > 0
                        and restarts < MAX_STATION_RESTARTS):
                    restarts += 1
                    label = restart_labels[restarts - 1]
                    [spec] = [n for n in others if n.kind == 'base_station']
                    new = _spawn(spec.label, NODE_MODULES['base_station'], spec.params_file,
                                 {**env, **profiles.get(label, {})}, log_dir, ('-p', 'resume:=true'),
                                 log_level=run.log_level, log_name=label, cpu_policy=run.cpu_policy)
                    children[children.index(c)] = new
                    (run.out_dir / 'pids.json').write_text(json.dumps({x.name: x.proc.pid for x in children},
                                                                      indent=1))
                    print(f'team: {c.name} {_how_it_ended(code)} {_when(progress_file, run.steps)}; restarted '
                          f'(pid {new.proc.pid}, log {new.log}) to resume from the configuration in force',
                          file=sys.stderr)
                    continue
                if declared(c, done):
                    tolerated.add(id(c))
                    print(f'team: {c.name} {_how_it_ended(code)} {_when(progress_file, run.steps)}; the world '
                          'declared it ' + ('down' if c.name == topics.BASE_STATION_NAME else 'lost') +
                          '; the run goes on without it', file=sys.stderr)
                    continue
                first = died.setdefault(c.name, time.monotonic())
                if done > 0 and run.node_timeout_s is not None and \
                        time.monotonic() - first < 2 * run.node_timeout_s + DECLARE_GRACE_S:
                    continue    # the world's liveness rule declares it within about a node timeout
                raise TeamError(f'node {c.name} {_how_it_ended(code)} {_when(progress_file, run.steps)}; '
                                f'its log ({c.log}) ends with:\n{_tail(c.log)}')
            if timeout_s is not None and time.monotonic() - start > timeout_s:
                raise TeamError(f'run did not finish within {timeout_s} s')
            done = _read_progress(progress_file)
            if done == 0 and time.monotonic() - start > run.start_timeout_s + run.step_timeout_s:
                waits = barrier_waits(log_dir)
                raise TeamError(f'no step finished within {run.start_timeout_s + run.step_timeout_s:.0f} s of the '
                                'start; ' + ('the ready barrier waits: ' + '; '.join(waits) if waits else
                                             f'logs in {log_dir}'))
            if progress is not None and done != shown:
                shown = done
                progress(done, run.steps)
            time.sleep(0.05)
        if world.proc.returncode != 0:
            if not world_finished(progress_file, summary_file, run.steps):
                raise TeamError(f'the world {_how_it_ended(world.proc.returncode)} {_when(progress_file, run.steps)}; '
                                f'the run cannot go on without its clock; its log ({world.log}) ends with:\n'
                                f'{_tail(world.log)}')
            print(f'team: the world {_how_it_ended(world.proc.returncode)} after its last step and its summary '
                  f'(its teardown; log {world.log})', file=sys.stderr)
        if progress is not None:
            progress(run.steps, run.steps)
        # the recorder first, with time to finish its MCAP while the other participants are still
        # there (31 participants leaving at once flood its ~200 readers with unmatch events); the
        # others have done their work: one stuck in its middleware teardown is not waited for long
        stop_children([c for c in children if c.name == 'recorder'])
        stop_children(children, grace_s=END_GRACE_S)
        try:
            with open(summary_file, encoding='utf-8') as fh:
                return with_rejections(json.load(fh), read_rejections(rejections_dir(run)))
        except (OSError, ValueError) as exc:
            raise TeamError(f'the world finished but its summary {str(summary_file)!r} cannot be read ({exc}); '
                            f'its log ({world.log}) ends with:\n{_tail(world.log)}') from None
    finally:
        # a failed run too: the recorder finishes its file before the others leave
        stop_children([c for c in children if c.name == 'recorder'])
        stop_children(children)
        if server is not None:
            server.close()
        clean_stale_shared_memory()     # a node that had to be killed leaves its segments


def barrier_waits(log_dir: Path) -> list:
    """``'<node>: <what it waits for>'``: the last ready-barrier line of every node that logged one.

    Read from rcl's own log files in ``log_dir`` (one per process, written as the lines come).
    """
    import re
    line_re = re.compile(r'\[([^\]\[]+)\]: ready barrier: waiting for (.*?)(?: \(\d+ similar messages suppressed\))?$')
    last: dict = {}
    for path in sorted(log_dir.glob('*.log')):
        try:
            text = path.read_text(errors='replace')
        except OSError:
            continue
        for line in text.splitlines():
            m = line_re.search(line)
            if m:
                last[m.group(1)] = m.group(2)
    return [f'{node}: {what}' for node, what in sorted(last.items())]


def check_rmw(env: dict) -> None:
    """Raise TeamError if ``env`` names an RMW implementation this install does not have.

    rcl would otherwise end the process with exit code 102 from inside ``rclpy.init`` (in-process,
    before any message of ours). Installed implementations are read from the ament indexes
    (``share/ament_index/resource_index/rmw_typesupport``) of the venv and of every prefix in
    ``env['AMENT_PREFIX_PATH']``; without any index nothing is checked.
    """
    name = env.get('RMW_IMPLEMENTATION')
    prefixes = [sys.prefix] + [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    indexes = [Path(p) / 'share' / 'ament_index' / 'resource_index' / 'rmw_typesupport' for p in prefixes]
    indexes = [i for i in indexes if i.is_dir()]
    if not name or not indexes:
        return
    installed = sorted({p.name for i in indexes for p in i.iterdir() if p.name != 'rmw_implementation'})
    if name not in installed:
        raise TeamError(f'RMW_IMPLEMENTATION: {name!r} is not installed here (installed: {", ".join(installed)})')


def run_team(run: TeamRun, progress: Optional[Callable[[int, int], None]] = None,
             timeout_s: Optional[float] = None) -> dict:
    """Run the team in ``run.layout`` and return the summary (TeamError on failure)."""
    check_rmw(run_environment(run, 0))   # the environment every node gets (the domain does not matter)
    if run.layout == 'in-process':
        return run_in_process(run, progress, timeout_s)
    return run_process_per_node(run, progress, timeout_s)
