"""Robot bodies: 3D positions flying toward waypoints at bounded speed, and the initial formation.

Each robot's sensor sees a ground disc of radius ``d_sen`` centred under it (the altitude does
not change the FOV). Every step a robot moves along the straight segment to its waypoint by at
most ``max_speed`` [m/step], landing exactly on the waypoint when it is closer than that.
"""

from __future__ import annotations

import math

import numpy as np

from sim_world.config import RobotsConfig, WorldScenario

#: Waypoints may leave the robot box by this much [m] (solver round-off); they are clipped.
BOX_TOL = 1e-6


def _snake_index(t: int, m: int, r: int) -> tuple:
    """Lattice cell ``(i, j, l)`` of the ``t``-th robot on a boustrophedon of ``m x r`` layers.

    Row direction flips with every row (counted over all layers), the row order flips with
    every layer, so consecutive ``t`` are always lattice neighbours.
    """
    layer, t_in = divmod(t, m * r)
    row_travel, col_travel = divmod(t_in, m)
    global_row = layer * r + row_travel
    i = col_travel if global_row % 2 == 0 else m - 1 - col_travel
    j = row_travel if layer % 2 == 0 else r - 1 - row_travel
    return i, j, layer


def initial_positions(n: int, cfg: WorldScenario) -> np.ndarray:
    """Initial positions for a LINE communication graph (robot ``i`` linked to ``i + 1``).

    The robots sit on a cubic lattice of spacing ``s = robots.initial_spacing`` (which the
    scenario keeps in ``[d_safe, d_comm]``), visited in snake (boustrophedon) order: rows of
    ``m = min(ceil(sqrt(n)), columns that fit)`` robots along ``x``, alternating direction,
    stacked along ``y`` as far as the box allows, then further layers up in ``z``. Consecutive
    robots are lattice neighbours (exactly ``s`` apart, within ``d_comm``) and distinct lattice
    points are at least ``s >= d_safe`` apart. The block is centred over the ground box centre
    at ``robots.altitude``, shifted as needed to stay inside the robot box.

    Parameters
    ----------
    n : int
        Team size (>= 1).
    cfg : WorldScenario
        Uses ``robots`` (box, spacing, altitude) and ``world`` (ground box centre).

    Returns
    -------
    ndarray, shape (n, 3)
        Positions [m].

    Raises
    ------
    ValueError
        ``n < 1``, or the lattice does not fit ``n`` robots into the robot box.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f'n: must be an integer >= 1, got {n!r}')
    n = int(n)
    rc = cfg.robots
    s = rc.initial_spacing
    lo, hi = np.asarray(rc.box_min, dtype=float), np.asarray(rc.box_max, dtype=float)
    fit = np.floor((hi - lo) / s + 1e-9).astype(int) + 1
    m = int(min(fit[0], math.ceil(math.sqrt(n))))
    r = int(min(fit[1], math.ceil(n / m)))
    layers = math.ceil(n / (m * r))
    if layers > fit[2]:
        raise ValueError(f'n: {n} robots do not fit a lattice of spacing {s} in the robot box '
                         f'{tuple(rc.box_min)}..{tuple(rc.box_max)}')
    cells = np.array([_snake_index(t, m, r) for t in range(n)], dtype=float)
    extent = np.array([m - 1, r - 1, layers - 1], dtype=float) * s
    centre = (np.asarray(cfg.world.box_min) + np.asarray(cfg.world.box_max)) / 2.0
    origin = np.array([centre[0] - extent[0] / 2.0, centre[1] - extent[1] / 2.0, rc.altitude])
    origin = np.clip(origin, lo, hi - extent)
    return origin + cells * s


class RobotBodies:
    """Positions and waypoints of ``n`` robots.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Initial positions [m]; also the initial waypoints (the robots hover).
    cfg : RobotsConfig
        Box and ``max_speed``.
    """

    def __init__(self, positions: np.ndarray, cfg: RobotsConfig) -> None:
        pos = np.array(positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
            raise ValueError(f'positions: expected shape (n, 3) with n >= 1, got {pos.shape}')
        self.cfg = cfg
        self._lo = np.asarray(cfg.box_min, dtype=float)
        self._hi = np.asarray(cfg.box_max, dtype=float)
        self.positions = pos
        self.waypoints = pos.copy()

    @property
    def n(self) -> int:
        """Team size."""
        return int(self.positions.shape[0])

    def set_waypoints(self, waypoints: np.ndarray) -> None:
        """Set every robot's waypoint, shape (n, 3) [m], inside the robot box (to ``BOX_TOL``)."""
        wp = np.array(waypoints, dtype=float)
        if wp.shape != self.positions.shape:
            raise ValueError(f'waypoints.positions: expected shape {self.positions.shape}, got {wp.shape}')
        if not np.all(np.isfinite(wp)):
            raise ValueError('waypoints.positions: contains NaN or inf')
        out = (wp < self._lo - BOX_TOL) | (wp > self._hi + BOX_TOL)
        if out.any():
            i = int(np.flatnonzero(out.any(axis=1))[0])
            raise ValueError(f'waypoints.positions[{i}]: outside the robot box, got {wp[i].tolist()!r}')
        self.waypoints = np.clip(wp, self._lo, self._hi)

    def move(self) -> None:
        r"""Move every robot toward its waypoint: :math:`x \leftarrow x + \min(1, v / \lVert w - x \rVert)(w - x)`."""
        delta = self.waypoints - self.positions
        dist = np.linalg.norm(delta, axis=1)
        arrive = dist <= self.cfg.max_speed
        scale = np.where(arrive, 1.0, self.cfg.max_speed / np.maximum(dist, 1e-300))
        new = self.positions + delta * scale[:, None]
        new[arrive] = self.waypoints[arrive]
        self.positions = new


__all__ = ['initial_positions', 'RobotBodies', 'BOX_TOL']
