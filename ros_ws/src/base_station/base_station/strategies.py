"""The base station's reconfiguration strategies, in one table.

Each entry says what the strategy does when a robot's sensor degraded: solve a configuration-
generation MISDP (``tc`` team-centric, ``rc`` robot-centric; the team's fusion rule picks the GMC
or AMC variant through its ``model`` in :data:`tracker_node.fusion_rules.RULES`), one of its
attribution arms (the MISDP's graph with Metropolis-Hastings weights, the weights alone, the
paper's own choices where ours differ, the paper-literal ``nu``, the relaxed MISDP), or a
baseline (``greedy``, ``random``, ``none``; :mod:`base_station.baselines`). What each arm is,
and what in it is the paper's and what is ours: ``docs/STRATEGIES.md`` (one table).

To add a strategy: write a function ``decide(problem: Problem) -> ConfigResult`` (or reuse one
with other ``overrides``) and add one entry to :data:`STRATEGIES`.
:class:`~base_station.station.BaseStation`, the headless engine, the base station node's
``strategy`` parameter, the scripts' ``--strategy`` choices and the sweep's ``strategies`` axis
all read this table.
"""

from __future__ import annotations

import dataclasses
import types
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Mapping, Optional

import numpy as np

from tracker_node import fusion_rules

from .baselines import greedy_configuration, none_configuration, random_configuration
from .branch_and_bound import ConfigResult, generate_configuration
from .graphs import metropolis_hastings
from .objectives import VARIANTS, objective_value, stack_covariances
from .params import ReconfigParams

#: The MISDP families a strategy may solve: team-centric and robot-centric objectives.
MISDP_FAMILIES = ('tc', 'rc')

#: Where a strategy comes from (:attr:`Strategy.origin`).
ORIGINS = ('paper', 'ours')

#: The fusion models of :data:`tracker_node.fusion_rules.RULES` and the MISDP suffix each selects.
MODEL_SUFFIX = {'geometric': 'gmc', 'arithmetic': 'amc'}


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
        Edge budget and solver settings, the strategy's :attr:`Strategy.overrides` applied.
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
    origin : {'paper', 'ours'}
        ``'paper'``: the paper's formulation (an MISDP or a baseline it names), up to the
        departures ``docs/STRATEGIES.md`` lists; ``'ours'``: an arm the paper does not have.
    overrides : mapping of str to value
        :class:`~base_station.params.ReconfigParams` fields and the values the strategy decides
        with (:meth:`params`; e.g. ``{'edge_budget': 0}``). Checked at construction: an unknown
        field or a value ReconfigParams rejects raises ValueError.
    variants : mapping of str to str
        Per fusion model (``'geometric'``, ``'arithmetic'``), the variant when it is not
        ``misdp`` plus the model's suffix (``tc_paper``: ``{'arithmetic': 'tcamc_paper'}``).
    optimises : bool
        True for a strategy that is not an MISDP but solves an optimisation of its own to proven
        optimality (``fastmix``): its decisions report ``proven`` as an MISDP's do.
    """

    decide: Callable[[Problem], ConfigResult]
    misdp: Optional[str]
    description: str
    origin: str = 'ours'
    overrides: Mapping[str, Any] = field(default_factory=dict)
    variants: Mapping[str, str] = field(default_factory=dict)
    optimises: bool = False

    def __post_init__(self) -> None:
        if self.misdp is not None and self.misdp not in MISDP_FAMILIES:
            raise ValueError(f'misdp: expected one of {list(MISDP_FAMILIES)} or None, got {self.misdp!r}')
        if self.origin not in ORIGINS:
            raise ValueError(f'origin: expected one of {list(ORIGINS)}, got {self.origin!r}')
        known = {f.name for f in dataclasses.fields(ReconfigParams)}
        bad = sorted(set(self.overrides) - known)
        if bad:
            raise ValueError(f'overrides: {bad[0]!r} is not a ReconfigParams field (expected one of {sorted(known)})')
        try:
            dataclasses.replace(ReconfigParams(), **self.overrides)
        except ValueError as exc:
            raise ValueError(f'overrides: {exc}') from None
        for model, variant in self.variants.items():
            if model not in MODEL_SUFFIX:
                raise ValueError(f'variants: expected a fusion model of {list(MODEL_SUFFIX)}, got {model!r}')
            if self.misdp is None or variant not in VARIANTS or not variant.startswith(self.misdp):
                raise ValueError(f'variants: {variant!r} is not a variant of the {self.misdp!r} family {VARIANTS}')
        object.__setattr__(self, 'overrides', types.MappingProxyType(dict(self.overrides)))
        object.__setattr__(self, 'variants', types.MappingProxyType(dict(self.variants)))

    def params(self, base: ReconfigParams) -> ReconfigParams:
        """``base`` with :attr:`overrides` applied (``dataclasses.replace``): what the strategy decides with."""
        return dataclasses.replace(base, **self.overrides)

    def variant(self, model: str) -> Optional[str]:
        """The MISDP variant for a fusion model, None for a baseline."""
        if self.misdp is None:
            return None
        return self.variants.get(model, self.misdp + MODEL_SUFFIX[model])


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


def misdp_graph_mh_weights(problem: Problem) -> ConfigResult:
    """The MISDP's graph (:func:`solve_misdp`) with Metropolis-Hastings weights on it.

    ``proves = 'graph'``: ``bound``, ``gap`` and ``proven`` are the search's (the graph is that of
    the MISDP's proven optimum); ``objective`` is at the Metropolis-Hastings weights and
    ``details['misdp_objective']`` at the MISDP's own. Metropolis-Hastings weights are symmetric
    and doubly stochastic on a connected graph but not PSD in general (as those of the baselines).
    """
    res = solve_misdp(problem)
    if not res.ok or res.status == 'no_tgcs':
        return res
    covs = stack_covariances(problem.covariances, problem.adjacency.shape[0])[:, :int(problem.params.max_alpha)]
    weights = metropolis_hastings(res.adjacency)
    res.details = {'misdp_objective': float(res.objective)}
    res.weights, res.objective, res.proves = weights, objective_value(problem.variant, weights, covs, problem.degraded), 'graph'
    return res


def relaxed_misdp(problem: Problem) -> ConfigResult:
    """The MISDP with ``Pi`` relaxed to [0, 1], rounded, weights solved again on the rounded graph
    (:func:`~base_station.relaxation.relaxed_configuration`; imports cvxpy). Input the solver
    rejects gives a ``'solver_error: ...'`` result, as :func:`solve_misdp`."""
    from .relaxation import relaxed_configuration
    try:
        return relaxed_configuration(problem.variant, problem.covariances, problem.adjacency, problem.degraded,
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


def _arms(family: str) -> Dict[str, Strategy]:
    """The attribution arms of one MISDP family (``docs/STRATEGIES.md``)."""
    name = {'tc': 'team-centric', 'rc': 'robot-centric'}[family]
    return {
        f'{family}_mh': Strategy(misdp_graph_mh_weights, family, f'{name} MISDP graph, Metropolis-Hastings weights'),
        f'{family}_weights': Strategy(solve_misdp, family, f'{name} MISDP weights on the graph in force (no edge added)',
                                      'paper', {'edge_budget': 0}),
        f'{family}_drop': Strategy(solve_misdp, family, f'{name} MISDP, alpha the smallest T-GC count (the paper)',
                                   'paper', {'short_tgcs': 'drop'}),
        f'{family}_nu1e-2': Strategy(solve_misdp, family, f'{name} MISDP, nu = 1e-2 exactly (no cap)', 'paper',
                                     {'nu': 1e-2, 'nu_rule': 'exact'}),
        f'{family}_nuhalf': Strategy(solve_misdp, family,
                                     f'{name} MISDP, nu = half the gap of the graph in force with Metropolis weights',
                                     'paper', {'nu_rule': 'half_mh'}),
        f'{family}_literal': Strategy(solve_misdp, family, f'{name} MISDP, nu free (nu = 0: may disconnect a robot)',
                                      'paper', {'nu': 0.0, 'nu_rule': 'exact'}),
        f'{family}_relaxed': Strategy(relaxed_misdp, family, f'{name} MISDP with Pi relaxed to [0, 1], rounded, '
                                      're-weighted'),
    }


STRATEGIES: Dict[str, Strategy] = {
    'tc': Strategy(solve_misdp, 'tc', 'team-centric MISDP (TCGMC / our minimax TCAMC with the fusion rule)', 'paper'),
    'rc': Strategy(solve_misdp, 'rc', 'robot-centric MISDP (RCGMC / RCAMC with the fusion rule)', 'paper'),
    'tc_paper': Strategy(solve_misdp, 'tc', "team-centric MISDP with the paper's TCAMC under AMF (constant objective)",
                         'paper', variants={'arithmetic': 'tcamc_paper'}),
    **_arms('tc'),
    **_arms('rc'),
    'greedy': Strategy(link_best_sensor, None, 'link the degraded robot to the best sensor it is not linked to', 'paper'),
    'random': Strategy(link_random_pair, None, 'add a uniformly random edge', 'paper'),
    'none': Strategy(keep_configuration, None, 'keep the graph and weights', 'paper'),
    'fastmix': Strategy(mix_fastest, None, 'the edges and weights that make the consensus rounds mix fastest (proven)',
                        'ours', optimises=True),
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
    family's variant (:meth:`Strategy.variant`); a baseline's variant is its own name. Raises
    ValueError on an unknown strategy or rule.
    """
    spec = strategy(name)
    model = fusion_rules.rule(fusion).model
    return name if spec.misdp is None else spec.variant(model)


__all__ = ['MISDP_FAMILIES', 'ORIGINS', 'MODEL_SUFFIX', 'Problem', 'Strategy', 'STRATEGIES', 'strategy', 'variant_for',
           'solve_misdp', 'misdp_graph_mh_weights', 'relaxed_misdp', 'keep_configuration', 'link_best_sensor',
           'link_random_pair']
