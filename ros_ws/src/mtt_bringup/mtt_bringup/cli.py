"""Command-line flags shared by ``scripts/simulate.py`` and ``scripts/start_team.py``.

Both runners take the same run flags and write the same summary JSON, so a headless run and a
ROS run of one seed and scenario are compared key by key.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from typing import Optional

from sim_world.config import ConfigError
from mtt_bringup.scenario import Scenario, load_scenario
from base_station.strategies import STRATEGIES
from tracker_node import fusion_rules

#: Largest team: localhost discovery probes 32 participant ids; 30 robots + world, station.
MAX_ROBOTS = 30


def _int_at_least(lowest: int, what: str, highest: Optional[int] = None):
    """An argparse type: an integer >= ``lowest`` (and <= ``highest``), else a usage error naming the value."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < lowest or (highest is not None and value > highest):
            raise argparse.ArgumentTypeError(f'expected {what}, got {text!r}' if highest is not None
                                             else f'expected a {what} integer, got {text!r}')
        return value
    return parse


def int_in_range(lowest: int, highest: int):
    """An argparse type: an integer in ``lowest..highest``, else a usage error naming the value."""
    return _int_at_least(lowest, f'an integer in {lowest}..{highest}', highest)


_positive_int = _int_at_least(1, 'positive')
_non_negative_int = _int_at_least(0, 'non-negative')


def _probability(text: str) -> float:
    """An argparse type: a number in [0, 1], else a usage error naming the value."""
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is None or not 0.0 <= value <= 1.0:   # NaN fails the comparison too
        raise argparse.ArgumentTypeError(f'expected a probability in [0, 1], got {text!r}')
    return value


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the run flags every runner understands."""
    parser.add_argument('--robots', type=_positive_int, default=5, help=f'team size n (1..{MAX_ROBOTS}, default 5)')
    parser.add_argument('--steps', type=_positive_int, default=60, help='number of time steps K (default 60)')
    parser.add_argument('--seed', type=_non_negative_int, default=0, help='random seed (default 0)')
    # the tables themselves: an entry added at run time is a valid choice
    parser.add_argument('--fusion', choices=fusion_rules.RULES, default='gmf',
                        help='fusion rule (default gmf; the table is tracker_node.fusion_rules.RULES)')
    parser.add_argument('--strategy', choices=STRATEGIES, default='none',
                        help='reconfiguration strategy: tc/rc solve the MISDPs (with --fusion), '
                             'tc_*/rc_* are their attribution arms (docs/STRATEGIES.md), '
                             'greedy/random are baselines, none keeps the graph (default none; the '
                             'table is base_station.strategies.STRATEGIES)')
    parser.add_argument('--edge-budget', type=_non_negative_int, default=None,
                        help='edges that a reconfiguration may change (default: the scenario\'s, 1)')
    parser.add_argument('--config', metavar='FILE', default=None,
                        help='scenario YAML (may start with "preset: paper"); default: the default preset')
    parser.add_argument('--preset', choices=('default', 'paper'), default=None,
                        help='scenario preset when no --config is given (default: default)')
    parser.add_argument('--fault-every', type=_positive_int, default=None, metavar='F',
                        help='degrade a random robot every F steps (overrides the scenario schedule)')
    parser.add_argument('--no-faults', action='store_true', help='disable every scheduled degradation')
    parser.add_argument('--drop-rate', type=_probability, default=None, metavar='P',
                        help='drop each T-GC packet at the sender with probability P, by a rule keyed by '
                             "(seed, step, round, sender) (overrides the scenario's faults.drop_rate, default 0)")
    parser.add_argument('--burn-in', type=_non_negative_int, default=None,
                        help='steps excluded from mean_ospa_after_burn_in (default min(10, K/5))')
    parser.add_argument('--summary', metavar='PATH', default=None, help='write the summary JSON here')


def scenario_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Scenario:
    """Load the scenario and apply the flag overrides; bad input ends in ``parser.error``."""
    if args.robots > MAX_ROBOTS:
        parser.error(f'--robots: at most {MAX_ROBOTS} robots are supported, got {args.robots}')
    if args.config is not None and not os.path.isfile(args.config):
        parser.error(f'--config: no such file: {args.config!r}')
    try:
        scenario = load_scenario(args.config, preset=args.preset or 'default')
        if args.edge_budget is not None:
            scenario = dataclasses.replace(
                scenario, reconfig=dataclasses.replace(scenario.reconfig, edge_budget=args.edge_budget))
        if args.no_faults:
            scenario = dataclasses.replace(
                scenario, degradation=dataclasses.replace(scenario.degradation, mode='none'))
        elif args.fault_every is not None:
            scenario = dataclasses.replace(
                scenario, degradation=dataclasses.replace(scenario.degradation, mode='every', every=args.fault_every))
        if args.drop_rate is not None:
            scenario = dataclasses.replace(
                scenario, faults=dataclasses.replace(scenario.faults, drop_rate=args.drop_rate))
        scenario.failures.schedule(args.robots, args.seed, args.steps)   # a loss the team cannot have
    except (ConfigError, ValueError) as exc:
        parser.error(f'config: {exc}')
    return scenario


def write_summary(summary: dict, path: Optional[str]) -> None:
    """Write ``summary`` as JSON to ``path`` (directories created) if a path is given."""
    if path is None:
        return
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as fh:
        json.dump(summary, fh, indent=1)
    os.replace(tmp, path)
