"""The run description: what a ROS run of the team is, which nodes it has, the files they read.

:class:`TeamRun` holds everything that defines a run; :func:`team_nodes` is the one node list
that both layouts of the orchestrator and the launch file ``mtt_bringup/launch/team.launch.py``
start; :func:`write_files` writes the run's scenario and the parameters file keyed by node name
that every node reads. The launch file's arguments are checked by the same parser as
start_team.py's flags (:func:`launch_run`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, NamedTuple, Optional

import numpy as np
import yaml

from mtt_msgs_py import topics
from mtt_runtime.robot_losses import losses_parameter
from mtt_runtime.node_params import dataclass_to_parameters
from mtt_bringup.cpu_policy import check_policy
from mtt_bringup.scenario import Scenario
from sim_world.robots import initial_positions

LAYOUTS = ('process-per-node', 'in-process')
LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')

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


def due_losses(losses: list, done: int, stopped: set) -> list:
    """The robots whose loss step ``k`` has come (``done >= k`` steps finished) and who are not
    stopped yet."""
    return [robot for step, robot in losses if done >= step and robot not in stopped]


#: The launch file's arguments ``(name, default, description)``; all but ``record`` and ``out``
#: are the start_team flags of the same name, checked by the same parser (:func:`launch_run`).
LAUNCH_ARGUMENTS = (
    ('robots', '5', 'team size n'),
    ('steps', '60', 'number of time steps K'),
    ('seed', '0', 'random seed'),
    ('fusion', 'gmf', 'fusion rule (the table tracker_node.fusion_rules)'),
    ('strategy', 'none', 'reconfiguration strategy (the table base_station.strategies.STRATEGIES)'),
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
