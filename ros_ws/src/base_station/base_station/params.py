"""Typed parameters of configuration generation and formation synthesis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


#: The rules for a robot with fewer T-GCs than the others (:attr:`ReconfigParams.short_tgcs`).
SHORT_TGCS = ('prior', 'drop')

#: The rules that give the connectivity margin ``nu`` of a decision (:attr:`ReconfigParams.nu_rule`).
NU_RULES = ('capped', 'exact', 'half_mh')

#: Implementations of the formation's annealing (:attr:`FormationParams.kernel`).
FORMATION_KERNELS = ('numpy', 'compiled')


@dataclass(frozen=True)
class ReconfigParams:
    """Configuration-generation settings.

    Attributes
    ----------
    edge_budget : int
        ``e``: at most this many edges may change from the current graph.
    nu : float
        Connectivity margin in ``(1/n) 1 1^T + (1 - nu) I - A >= 0`` (``eqn:cons:connectivity``),
        as :attr:`nu_rule` applies it. Positive; 0 only with ``nu_rule = 'exact'``.
    nu_rule : {'capped', 'exact', 'half_mh'}
        How a decision's margin follows from ``nu`` (:meth:`margin`). ``'capped'`` (default):
        ``min(nu, gap_path(n) / 4)`` (:func:`~base_station.graphs.connectivity_margin`), feasible
        for any team size. ``'exact'``: ``nu`` as given, so a margin no configuration within the
        edge budget reaches makes the MISDP infeasible (status ``'infeasible'``, the
        configuration in force stays); ``nu = 0`` is the closure of the paper's free
        ``nu > 0``, which only asks for a positive gap, and lets a robot's weights fall to 0.
        ``'half_mh'``: half the consensus gap of the graph in force with Metropolis-Hastings
        weights (``nu`` is not used); always feasible, the lazy weights ``(I + A_MH) / 2`` sit
        on it.
    eps_diag : float
        Lower bound ``A_ii >= eps`` (the paper's strict ``A_ii > 0``).
    time_limit_s : float
        Branch-and-bound time limit [s]; on time-out the best configuration found is returned.
    rel_gap : float
        Relative optimality gap at which branch and bound stops.
    max_alpha : int
        Cap on ``alpha``, the T-GCs per robot in the MISDPs (TCGMC has ``n alpha`` LMIs, so a team
        seeing many targets would otherwise make it arbitrarily slow). The T-GCs kept are the
        ``max_alpha`` of *largest weight* (callers pass each robot's covariances heaviest first;
        :class:`~base_station.station.BaseStation` does). Why weight: the T-GCs are chosen by the
        rank rule as the components most likely to be targets, and the weight is that likelihood
        (the expected number of targets the component stands for), so the heaviest are the real,
        confirmed targets, and they are the same targets in every robot's list. Smallest trace
        would keep the targets that are already tracked best and drop exactly the uncertain ones
        fusion should improve; largest trace would favour broad, often spurious components.
    short_tgcs : {'prior', 'drop'}
        What a robot with fewer than ``alpha`` T-GCs contributes. ``'prior'`` (default): ``alpha``
        is the largest T-GC count of the team (capped by ``max_alpha``), and a robot short of it
        stands for each target it knows nothing about with the prior covariance
        ``diag(prior_std^2)``: a decision never does nothing because one robot sees no target.
        ``'drop'``: the paper's rule, ``alpha`` is the smallest count, and the MISDP strategies keep
        the configuration (``'no_tgcs'``) as soon as one robot has none.
    prior_std : tuple of 4 floats
        Standard deviations ``(x, y, vx, vy)`` of that prior covariance; the scenario links it to
        ``filter.birth_std`` (a robot that has seen nothing knows what the birth model knows).
    """

    edge_budget: int = 1
    nu: float = 1e-3
    nu_rule: str = 'capped'
    eps_diag: float = 1e-3
    time_limit_s: float = 60.0
    rel_gap: float = 1e-7
    max_alpha: int = 5
    short_tgcs: str = 'prior'
    prior_std: tuple = (10.0, 10.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        if int(self.edge_budget) < 0:
            raise ValueError(f'edge_budget: must be >= 0, got {self.edge_budget!r}')
        if self.nu_rule not in NU_RULES:
            raise ValueError(f'nu_rule: expected one of {list(NU_RULES)}, got {self.nu_rule!r}')
        if not (np.isfinite(self.nu) and (self.nu > 0 or (self.nu == 0 and self.nu_rule == 'exact'))):
            raise ValueError(f"nu: must be positive (0 only with nu_rule 'exact'), got {self.nu!r}")
        for name in ('eps_diag', 'time_limit_s'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name}: must be positive, got {v!r}')
        if not (0.0 <= self.rel_gap < 1.0):
            raise ValueError(f'rel_gap: must be in [0, 1), got {self.rel_gap!r}')
        if (isinstance(self.max_alpha, bool) or not isinstance(self.max_alpha, (int, float, np.integer, np.floating))
                or not math.isfinite(self.max_alpha) or int(self.max_alpha) != self.max_alpha or int(self.max_alpha) < 1):
            raise ValueError(f'max_alpha: must be an integer >= 1, got {self.max_alpha!r}')
        if self.short_tgcs not in SHORT_TGCS:
            raise ValueError(f'short_tgcs: expected one of {list(SHORT_TGCS)}, got {self.short_tgcs!r}')
        std = np.asarray(self.prior_std, dtype=float)
        if std.shape != (4,) or not np.all(np.isfinite(std)) or not np.all(std > 0):
            raise ValueError(f'prior_std: expected 4 positive numbers, got {self.prior_std!r}')

    def margin(self, adjacency: np.ndarray) -> float:
        """The connectivity margin ``nu`` of a decision on the graph in force ``adjacency`` (:attr:`nu_rule`)."""
        from .graphs import check_adjacency, connectivity_margin, consensus_gap, metropolis_hastings
        adj = check_adjacency(adjacency)
        if self.nu_rule == 'capped':
            return connectivity_margin(adj.shape[0], self.nu)
        if self.nu_rule == 'exact':
            return float(self.nu)
        return 0.5 * consensus_gap(metropolis_hastings(adj))

    @property
    def prior_covariance(self) -> np.ndarray:
        """``diag(prior_std^2)``, (4, 4): what a robot short of ``alpha`` T-GCs contributes."""
        return np.diag(np.asarray(self.prior_std, dtype=float) ** 2)


@dataclass(frozen=True)
class FormationParams:
    """Formation-synthesis settings (paper Sec. Formation Synthesis).

    Attributes
    ----------
    d_safe : float
        ``d_s`` [m]: minimum distance between any two robots.
    d_comm : float
        ``d_mc`` [m]: maximum distance between neighbours.
    d_sen : float
        FOV radius [m] used in the coverage objective.
    box_min, box_max : tuple of 3 floats
        Robot bounding box [m].
    team_target_distance : float
        ``E`` [m]: the team centroid stays within this distance of the degraded robot's
        T-GC centroid.
    anneal_iterations : int
        Upper bound on the simulated-annealing moves before the local polish; the count used is
        ``min(anneal_iterations, anneal_moves_per_robot * n)``.
    anneal_moves_per_robot : int
        Annealing moves per robot (iteration count chosen by team size).
    anneal_candidates : int
        Positions evaluated at once per annealing move (vectorised heat-bath choice).
    anneal_penalty_weight : float
        Weight ``w`` of the squared constraint violations [1] in the annealing energy.
    polish_max_iter : int
        SLSQP iteration limit of the local polish.
    restarts : int
        Further attempts (fresh constructive layout and annealing) when an attempt ends infeasible.
    warm_start_tolerance : float
        Relative coverage a warm-started formation (robots move less) may give up against the
        best cold-started one and still be chosen.
    time_limit_s : float
        No further attempt starts once this much wall time [s] has passed (one attempt is
        always completed).
    kernel : str
        Implementation of the annealing's moves and move energies: ``'compiled'`` (numba
        kernels of base_station.formation_kernels, compiled once and cached on disk) or
        ``'numpy'`` (the vectorised numpy reference). Both make the same moves from the same
        random draws.
    """

    d_safe: float = 10.0
    d_comm: float = 25.0
    d_sen: float = 20.0
    box_min: tuple = (-50.0, -50.0, 0.0)
    box_max: tuple = (50.0, 100.0, 100.0)
    team_target_distance: float = 15.0
    anneal_iterations: int = 4000
    anneal_moves_per_robot: int = 100
    anneal_candidates: int = 16
    anneal_penalty_weight: float = 1000.0
    polish_max_iter: int = 300
    restarts: int = 2
    warm_start_tolerance: float = 0.01
    time_limit_s: float = 5.0
    kernel: str = 'compiled'

    def __post_init__(self) -> None:
        for name in ('d_safe', 'd_comm', 'd_sen', 'team_target_distance'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name}: must be positive, got {v!r}')
        if self.d_safe > self.d_comm:
            raise ValueError(f'd_safe: must not exceed d_comm ({self.d_comm!r}), got {self.d_safe!r}')
        lo, hi = np.asarray(self.box_min, float), np.asarray(self.box_max, float)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f'box_min/box_max: expected 3 numbers each, got {self.box_min!r}/{self.box_max!r}')
        if np.any(lo > hi):
            raise ValueError(f'box_min: must be <= box_max elementwise, got {self.box_min!r} > {self.box_max!r}')
        if int(self.anneal_iterations) < 0:
            raise ValueError(f'anneal_iterations: must be >= 0, got {self.anneal_iterations!r}')
        for name in ('anneal_moves_per_robot', 'polish_max_iter', 'restarts'):
            if int(getattr(self, name)) < 0:
                raise ValueError(f'{name}: must be >= 0, got {getattr(self, name)!r}')
        if int(self.anneal_candidates) < 2:
            raise ValueError(f'anneal_candidates: must be >= 2, got {self.anneal_candidates!r}')
        if not (np.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ValueError(f'time_limit_s: must be positive, got {self.time_limit_s!r}')
        if not (np.isfinite(self.warm_start_tolerance) and self.warm_start_tolerance >= 0):
            raise ValueError(f'warm_start_tolerance: must be >= 0, got {self.warm_start_tolerance!r}')
        if not (np.isfinite(self.anneal_penalty_weight) and self.anneal_penalty_weight > 0):
            raise ValueError(f'anneal_penalty_weight: must be positive, got {self.anneal_penalty_weight!r}')
        if self.kernel not in FORMATION_KERNELS:
            raise ValueError(f'kernel: expected one of {FORMATION_KERNELS}, got {self.kernel!r}')
