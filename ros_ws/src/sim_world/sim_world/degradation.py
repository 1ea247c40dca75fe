"""Sensor-degradation schedules (paper, Simulation: "a random robot was chosen at every f time
step ... by adding a random positive definite matrix" to its ``R``).

Modes: ``'none'``; ``'every'``: at steps ``f, 2f, 3f, ...`` a robot drawn uniformly from the
whole team (a robot may be hit again); ``'list'``: explicit ``(step, robot)`` events. A
degraded robot stays degraded: the added matrices accumulate.

All draws come from the schedule's own generator, in step order, whatever order the steps
are queried in, so that the fault sequence depends only on the seed (not on the robots'
motion nor on the tracking).
"""

from __future__ import annotations

from typing import Dict, List, Tuple

import numpy as np

from sim_world.config import DegradationConfig


def random_pd_matrix(rng: np.random.Generator, magnitude: float) -> np.ndarray:
    r"""A random 2x2 symmetric positive-definite matrix :math:`D = U(\theta) \Lambda U(\theta)^\top`.

    :math:`\theta \sim U[0, \pi)` and the eigenvalues
    :math:`\lambda_{1,2} \sim U[0.5, 1.5] \cdot \text{magnitude}`, so ``trace(D)`` lies in
    ``[magnitude, 3 magnitude]`` (mean ``2 magnitude``) and ``D`` is never singular.
    """
    theta = rng.uniform(0.0, np.pi)
    lam = magnitude * rng.uniform(0.5, 1.5, size=2)
    c, s = np.cos(theta), np.sin(theta)
    U = np.array([[c, -s], [s, c]])
    D = (U * lam) @ U.T
    return (D + D.T) / 2.0


class DegradationSchedule:
    """Degradation events of one run.

    Parameters
    ----------
    cfg : DegradationConfig
        Mode, period, events and magnitude.
    n_robots : int
        Team size; list events must name robots in ``0 .. n_robots - 1``.
    rng : numpy.random.Generator
        The degradation stream (robot choice and added matrices).

    Raises
    ------
    ValueError
        A list event with ``robot >= n_robots`` (or negative step/robot).
    """

    def __init__(self, cfg: DegradationConfig, n_robots: int, rng: np.random.Generator) -> None:
        if n_robots < 1:
            raise ValueError(f'n_robots: must be >= 1, got {n_robots!r}')
        self.cfg = cfg
        self.n = int(n_robots)
        self._rng = rng
        self._events: Dict[int, List[Tuple[int, np.ndarray]]] = {}
        self._generated_to = 0
        if cfg.mode == 'list':
            for i, (step, robot) in enumerate(cfg.events):
                if step < 0 or not (0 <= robot < self.n):
                    raise ValueError(f'degradation.events[{i}]: needs step >= 0 and robot in [0, {self.n - 1}], '
                                     f'got {[step, robot]!r}')
            # stable sort: same-step events keep their listed order, matrices drawn in that order
            for step, robot in sorted(cfg.events, key=lambda ev: ev[0]):
                self._events.setdefault(int(step), []).append((int(robot), random_pd_matrix(rng, cfg.magnitude)))

    def _generate_until(self, step: int) -> None:
        f = self.cfg.every
        k = (self._generated_to // f + 1) * f
        while k <= step:
            robot = int(self._rng.integers(0, self.n))
            self._events[k] = [(robot, random_pd_matrix(self._rng, self.cfg.magnitude))]
            k += f
        self._generated_to = max(self._generated_to, step)

    def events_at(self, step: int) -> List[Tuple[int, np.ndarray]]:
        """The ``(robot, added matrix (2, 2))`` events scheduled at ``step`` (possibly none)."""
        if step < 0:
            raise ValueError(f'step: must be >= 0, got {step!r}')
        if self.cfg.mode == 'none':
            return []
        if self.cfg.mode == 'every' and step > self._generated_to:
            self._generate_until(step)
        return [(r, D.copy()) for r, D in self._events.get(int(step), [])]


__all__ = ['DegradationSchedule', 'random_pd_matrix']
