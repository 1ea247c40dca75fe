"""Downward-looking sensor: detections inside the ground FOV disc, Gaussian noise, Poisson clutter.

Per scan of a robot at ground position ``c`` with FOV radius ``d_sen`` (paper, Problem
formulation): a target with position ``p`` is detected with probability ``p_D`` if
``||p - c|| <= d_sen`` and never otherwise, at most once; a detection gives ``z = H s + v``
with ``v ~ N(0, R_k)``; ``Poisson(clutter_rate)`` clutter returns are spread uniformly over the
disc. Target returns and clutter are shuffled together (the order reveals nothing).
"""

from __future__ import annotations

import numpy as np

from mtt_msgs_py.types import Measurements
from sim_world.config import SensorConfig

#: Observation matrix: the sensor measures the target's ground position.
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


def in_fov(xy: np.ndarray, position: np.ndarray, radius: float) -> np.ndarray:
    """Mask of the ground points ``xy`` (m, 2) inside the disc of ``radius`` under ``position`` (3,)."""
    d2 = ((np.asarray(xy, dtype=float) - np.asarray(position, dtype=float)[:2]) ** 2).sum(axis=1)
    return d2 <= radius * radius


def uniform_disc(rng: np.random.Generator, count: int, centre: np.ndarray, radius: float) -> np.ndarray:
    r"""``count`` points uniform over a disc: :math:`r = d\sqrt{u}`, :math:`\theta \sim U[0, 2\pi)`."""
    rad = radius * np.sqrt(rng.random(count))
    ang = rng.uniform(0.0, 2.0 * np.pi, size=count)
    return np.asarray(centre, dtype=float)[:2] + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


def measure_with_sources(robot: int, step: int, states: np.ndarray, position: np.ndarray, R: np.ndarray,
                         cfg: SensorConfig, rng: np.random.Generator) -> tuple:
    """One scan, with the origin of every measurement.

    Parameters
    ----------
    robot, step : int
        Robot index and time step (copied into the result).
    states : ndarray, shape (m, 4)
        True target states.
    position : ndarray, shape (3,)
        Robot position [m].
    R : ndarray, shape (2, 2)
        Current measurement noise covariance [m^2].
    cfg : SensorConfig
        ``p_detect``, ``clutter_rate`` and ``fov_radius``.
    rng : numpy.random.Generator
        This robot's sensor stream.

    Returns
    -------
    meas : Measurements
        The scan.
    sources : ndarray of int64, shape (q,)
        For each row of ``meas.z``, the index into ``states`` of the target it came from, or
        ``-1`` for clutter.
    """
    states = np.asarray(states, dtype=float).reshape(-1, 4)
    R = np.asarray(R, dtype=float)
    visible = np.flatnonzero(in_fov(states[:, :2], position, cfg.fov_radius))
    detected = visible[rng.random(visible.size) < cfg.p_detect]
    # z = H s + v,  v ~ N(0, R)
    noise = rng.standard_normal((detected.size, 2)) @ np.linalg.cholesky(R).T
    z_t = states[detected] @ H.T + noise
    n_clutter = int(rng.poisson(cfg.clutter_rate))
    z_c = uniform_disc(rng, n_clutter, position, cfg.fov_radius)
    z = np.vstack([z_t, z_c])
    sources = np.concatenate([detected, np.full(n_clutter, -1)]).astype(np.int64)
    order = rng.permutation(z.shape[0])
    meas = Measurements(robot=int(robot), step=int(step), z=z[order], H=H.copy(), R=R.copy(),
                        position=np.asarray(position, dtype=float).copy(), fov_radius=float(cfg.fov_radius))
    return meas, sources[order]


def measure(robot: int, step: int, states: np.ndarray, position: np.ndarray, R: np.ndarray,
            cfg: SensorConfig, rng: np.random.Generator) -> Measurements:
    """One scan (see :func:`measure_with_sources`, without the origins)."""
    return measure_with_sources(robot, step, states, position, R, cfg, rng)[0]


__all__ = ['H', 'in_fov', 'uniform_disc', 'measure', 'measure_with_sources']
