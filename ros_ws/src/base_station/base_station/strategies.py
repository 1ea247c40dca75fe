"""The base station's reconfiguration strategies, in one table.

Each entry says what the strategy does when a robot's sensor degraded: solve a configuration-
generation MISDP (``tc`` team-centric, ``rc`` robot-centric; the team's fusion rule picks the GMC
or AMC variant through its ``model`` in :data:`tracker_node.fusion_rules.RULES`), or run a
baseline (``greedy``, ``random``, ``none``; :mod:`base_station.baselines`).

To add a strategy: write a function ``decide(problem: Problem) -> ConfigResult`` and add one
entry to :data:`STRATEGIES`. :class:`~base_station.station.BaseStation`, the headless engine, the
base station node's ``strategy`` parameter and the scripts' ``--strategy`` choices all read this
table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional

import numpy as np

from tracker_node import fusion_rules

from .baselines import greedy_configuration, none_configuration, random_configuration
from .branch_and_bound import ConfigResult, generate_configuration
from .params import ReconfigParams

#: The MISDP families a strategy may solve: team-centric and robot-centric objectives.
MISDP_FAMILIES = ('tc', 'rc')


@dataclass(frozen=True)
class Problem:
    """One degradation, as a strategy sees it.

    Attributes
    ----------
    variant : str
        The MISDP variant for an MISDP strategy (``'tcgmc'`` .. ``'rcamc'``, :func:`variant_for`),
        else the strategy's name.
    covariances : list of ndarray (alpha, 4, 4)
        Per robot, its ``alpha`` heaviest T-GC covariances.
    adjacency : ndarray of bool, shape (n, n)
        The current graph.
    weights : ndarray, shape (n, n)
        The current fusion weights.
    degraded : int
        The robot whose sensor degraded.
    sensor_trace : ndarray, shape (n,)
        Each robot's latest ``trace(R)`` (``inf`` if it never reported).
    params : ReconfigParams
        Edge budget and solver settings.
    rng : numpy.random.Generator
        Source of the strategy's random choices.
    """

    variant: str
    covariances: list
    adjacency: np.ndarray
    weights: np.ndarray
    degraded: int
    sensor_trace: np.ndarray
    params: ReconfigParams
    rng: np.random.Generator


@dataclass(frozen=True)
class Strategy:
    """One reconfiguration strategy.

    Attributes
    ----------
    decide : callable
        ``decide(problem: Problem) -> ConfigResult``. A result without an adjacency, or with status
        ``'unchanged'`` or ``'no_tgcs'``, keeps the previous configuration.
    misdp : {'tc', 'rc'} or None
        The MISDP family the strategy solves (the variant is this plus ``'gmc'`` or ``'amc'``), or
        None for a baseline, whose decisions optimise nothing and are never "proven".
    description : str
        One line for help texts.
    """

    decide: Callable[[Problem], ConfigResult]
    misdp: Optional[str]
    description: str

    def __post_init__(self) -> None:
        if self.misdp is not None and self.misdp not in MISDP_FAMILIES:
            raise ValueError(f'misdp: expected one of {list(MISDP_FAMILIES)} or None, got {self.misdp!r}')


def solve_misdp(problem: Problem) -> ConfigResult:
    """The MISDP ``problem.variant`` solved exactly (:func:`~base_station.branch_and_bound.generate_configuration`).

    Input the solver rejects (e.g. covariances a tracker produced that are not SPD) gives a
    ``'solver_error: ...'`` result: the previous configuration stays.
    """
    try:
        return generate_configuration(problem.variant, problem.covariances, problem.adjacency, problem.degraded,
                                      problem.params, current_weights=problem.weights)
    except ValueError as exc:
        return ConfigResult(None, None, np.inf, -np.inf, np.inf, 0, 0.0, f'solver_error: {exc}'[:300])


def keep_configuration(problem: Problem) -> ConfigResult:
    """The current graph and weights, status ``'unchanged'``."""
    result = none_configuration(problem.adjacency, problem.weights)
    result.status = 'unchanged'
    return result


def link_best_sensor(problem: Problem) -> ConfigResult:
    """Link the degraded robot to its non-neighbour with the smallest ``trace(R)`` (greedy baseline)."""
    return greedy_configuration(problem.adjacency, problem.degraded, problem.sensor_trace,
                                problem.params.edge_budget)


def mix_fastest(problem: Problem) -> ConfigResult:
    """The edges and PSD weights with the largest spectral gap (:mod:`base_station.mixing`)."""
    from .mixing import fastest_mixing_configuration
    return fastest_mixing_configuration(problem.adjacency, problem.degraded, problem.params.edge_budget,
                                        problem.params.eps_diag)


def link_random_pair(problem: Problem) -> ConfigResult:
    """Add one uniformly random non-edge of the current graph (random baseline)."""
    return random_configuration(problem.adjacency, problem.rng, problem.params.edge_budget)


STRATEGIES: Dict[str, Strategy] = {
    'tc': Strategy(solve_misdp, 'tc', 'team-centric MISDP (TCGMC / TCAMC with the fusion rule)'),
    'rc': Strategy(solve_misdp, 'rc', 'robot-centric MISDP (RCGMC / RCAMC with the fusion rule)'),
    'greedy': Strategy(link_best_sensor, None, 'link the degraded robot to the best sensor it is not linked to'),
    'random': Strategy(link_random_pair, None, 'add a uniformly random edge'),
    'none': Strategy(keep_configuration, None, 'keep the graph and weights'),
    'fastmix': Strategy(mix_fastest, None, 'the edges and weights that make the consensus rounds mix fastest (proven)'),
}


def strategy(name: str) -> Strategy:
    """The entry of ``name``; ValueError naming the known strategies if there is none."""
    try:
        return STRATEGIES[name]
    except (KeyError, TypeError):
        raise ValueError(f'strategy: expected one of {list(STRATEGIES)}, got {name!r}') from None


def variant_for(name: str, fusion: str) -> str:
    """The variant a strategy runs with a fusion rule: ``tc``/``rc`` give ``tcgmc`` .. ``rcamc``.

    The fusion rule's ``model`` (``'geometric'``: GMC, ``'arithmetic'``: AMC) picks the MISDP
    family; a baseline's variant is its own name. Raises ValueError on an unknown strategy or rule.
    """
    spec = strategy(name)
    model = fusion_rules.rule(fusion).model
    if spec.misdp is None:
        return name
    return f"{spec.misdp}{'g' if model == 'geometric' else 'a'}mc"


__all__ = ['MISDP_FAMILIES', 'Problem', 'Strategy', 'STRATEGIES', 'strategy', 'variant_for', 'solve_misdp',
           'keep_configuration', 'link_best_sensor', 'link_random_pair']
