"""The simulated world: targets, robot bodies, sensors and faults, advanced in lockstep.

Order inside step ``k`` (the first call to :meth:`World.step` is step 0):

1. targets advance (survival, motion, exits, then births; :mod:`sim_world.targets`);
2. robots move toward their waypoints (at most ``max_speed``);
3. the degradation scheduled at ``k`` is applied to the robots' ``R``;
4. every robot takes its scan with its current position and ``R``.

Random streams: ``numpy.random.SeedSequence(seed).spawn(3)`` gives the birth, motion and
degradation streams (:func:`world_streams`); robot ``i``'s scan at step ``k`` draws from its own
stream ``SeedSequence(seed, spawn_key=(SENSOR_STREAM, k, i))``. So the targets and the fault
times do not depend on the team size, nothing the robots do (where they fly, what they see)
changes the target trajectories or the fault sequence, and a robot that flies elsewhere after a
reconfiguration changes no one else's draws and none of its own at other steps: runs of
different strategies on one seed share their random numbers step by step. The degradations
change no draw either: a world without them (``degradation.mode: none``) has the same targets,
detections and clutter, and a degraded robot's noise is the same standard normal draws through
another covariance's Cholesky factor. What still differs between runs is what the draws are
used for: a robot that sees other targets spends its stream on them (which detections, whose
noise, where clutter falls in its new field of view).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

import numpy as np

from mtt_msgs_py.types import Measurements, TruthSnapshot, Waypoints
from sim_world.config import WorldScenario
from sim_world.degradation import DegradationSchedule
from sim_world.robots import RobotBodies, initial_positions
from sim_world.sensors import measure
from sim_world.targets import TargetPopulation

#: First element of the sensor streams' spawn keys; the children 0, 1, 2 are births, motion, faults.
SENSOR_STREAM = 3


def world_streams(seed: int) -> tuple:
    """The birth, motion and degradation streams of the world of ``seed``: three ``SeedSequence``."""
    births, motion, faults = np.random.SeedSequence(int(seed)).spawn(3)
    return births, motion, faults


@dataclass(frozen=True)
class WorldStep:
    """What the world produced at one step.

    Attributes
    ----------
    step : int
        Time step ``k``.
    truth : TruthSnapshot
        True target states and ids at ``k``.
    positions : ndarray, shape (n, 3)
        Robot positions at ``k`` [m].
    measurements : list of Measurements
        One scan per robot (index = robot), with its ``H``, current ``R`` and position.
    degraded : list of int
        Robots whose sensor was degraded at this step (ascending, no repeats).
    """

    step: int
    truth: TruthSnapshot
    positions: np.ndarray
    measurements: List[Measurements]
    degraded: List[int]


class World:
    """Targets, robots, sensors and faults of one run, deterministic for a seed.

    Parameters
    ----------
    scenario : WorldScenario
        World, targets, sensor, robots and degradation sections are used.
    n_robots : int
        Team size ``n`` (>= 1); robots start at :func:`sim_world.robots.initial_positions`.
    seed : int
        Root seed (>= 0).
    """

    def __init__(self, scenario: WorldScenario, n_robots: int, seed: int) -> None:
        if isinstance(n_robots, bool) or int(n_robots) != n_robots or n_robots < 1:
            raise ValueError(f'n_robots: must be an integer >= 1, got {n_robots!r}')
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f'seed: must be an integer >= 0, got {seed!r}')
        self.scenario = scenario
        self.n_robots = int(n_robots)
        self.seed = int(seed)
        births, motion, faults = world_streams(self.seed)
        self._targets = TargetPopulation(scenario.world, scenario.targets, np.random.default_rng(births),
                                         np.random.default_rng(motion))
        self._faults = DegradationSchedule(scenario.degradation, self.n_robots, np.random.default_rng(faults))
        self._bodies = RobotBodies(initial_positions(self.n_robots, scenario), scenario.robots)
        r0 = scenario.sensor.R_matrix
        self._R = [r0.copy() for _ in range(self.n_robots)]
        self._degraded: set = set()
        self._k = 0
        self.waypoint_epoch = -1

    @property
    def positions(self) -> np.ndarray:
        """Current robot positions, shape (n, 3) [m] (a copy)."""
        return self._bodies.positions.copy()

    @property
    def waypoints(self) -> np.ndarray:
        """Current waypoints, shape (n, 3) [m] (a copy)."""
        return self._bodies.waypoints.copy()

    @property
    def R(self) -> List[np.ndarray]:
        """Current measurement noise covariance of every robot, (2, 2) each (copies)."""
        return [r.copy() for r in self._R]

    @property
    def degraded(self) -> List[int]:
        """Robots whose sensor has been degraded so far (ascending): a degradation is permanent."""
        return sorted(self._degraded)

    @property
    def next_step(self) -> int:
        """The step number the next :meth:`step` call returns."""
        return self._k

    @property
    def truth(self) -> TruthSnapshot:
        """Targets after the last step (empty before the first)."""
        return TruthSnapshot(step=max(self._k - 1, 0), states=self._targets.states.copy(),
                             ids=self._targets.ids.copy())

    def sensor_rng(self, step: int, robot: int) -> np.random.Generator:
        """The generator of ``robot``'s scan at ``step``: a stream of its own (module docstring)."""
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(SENSOR_STREAM, int(step), int(robot))))

    def set_waypoints(self, waypoints: Waypoints) -> None:
        """Fly the robots toward ``waypoints.positions`` (n, 3) from the next step on.

        Raises
        ------
        ValueError
            Wrong shape, or a waypoint outside the robot box (beyond round-off).
        """
        self._bodies.set_waypoints(waypoints.positions)
        self.waypoint_epoch = int(waypoints.epoch)

    def step(self) -> WorldStep:
        """Advance one step (order in the module docstring) and return what it produced."""
        k = self._k
        self._targets.advance()
        self._bodies.move()
        degraded = set()
        for robot, D in self._faults.events_at(k):
            self._R[robot] = self._R[robot] + D
            degraded.add(robot)
        self._degraded.update(degraded)
        states = self._targets.states
        pos = self._bodies.positions
        cfg = self.scenario.sensor
        meas = [measure(i, k, states, pos[i], self._R[i], cfg, self.sensor_rng(k, i)) for i in range(self.n_robots)]
        truth = TruthSnapshot(step=k, states=states.copy(), ids=self._targets.ids.copy())
        self._k += 1
        return WorldStep(step=k, truth=truth, positions=pos.copy(), measurements=meas, degraded=sorted(degraded))


__all__ = ['World', 'WorldStep', 'world_streams']
