"""True targets: Poisson births at the four corners, constant-velocity motion, survival, exits.

Birth model (paper, Simulation: "a Gaussian distribution about a 20 unit radius of each
corner"): the number of births per step is Poisson(``birth_rate``); each birth picks one of
the four corners uniformly and draws its position as ``corner + |N(0, sigma^2 I)|`` folded
inward on each axis (``sigma = targets.birth_spread``), so that it starts inside the box; with
``sigma = 10`` 86% of births fall within 20 m of their corner (``1 - exp(-2)``, Rayleigh). A
fold larger than the box is clipped to it. The initial velocity has magnitude ``speed`` and
points from the birth position to the opposite corner.

Motion follows ``s_k = F s_{k-1} + w_k`` (paper ``eqn:tracking agent dynamics`` with ``G = 0``),
with the constant-velocity ``F`` and ``Q`` of :class:`tracker_node.params.FilterParams`.

One step (the random finite set model ``X_k = S_k(X_{k-1}) U B_k`` the GM-PHD filter
assumes): every target of ``k - 1`` survives with probability ``p_survival``; survivors move;
targets outside the ground box are removed; then the births of step ``k`` are added, at
their birth state (not yet moved, matching the filter's birth intensity at ``k``).
"""

from __future__ import annotations

import numpy as np

from sim_world.config import TargetsConfig, WorldConfig


def cv_model(dt: float, q: float) -> tuple:
    r"""Constant-velocity transition and process-noise matrices.

    .. math::
        F = \begin{bmatrix} I & \Delta t\, I \\ 0 & I \end{bmatrix}, \quad
        Q = q \begin{bmatrix} \tfrac{\Delta t^3}{3} I & \tfrac{\Delta t^2}{2} I \\
        \tfrac{\Delta t^2}{2} I & \Delta t\, I \end{bmatrix}

    Returns
    -------
    F, Q : ndarray, shape (4, 4)
    """
    eye = np.eye(2)
    F = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
    Q = q * np.block([[dt ** 3 / 3.0 * eye, dt ** 2 / 2.0 * eye], [dt ** 2 / 2.0 * eye, dt * eye]])
    return F, Q


class TargetPopulation:
    """The set of true targets, advanced one step at a time.

    Parameters
    ----------
    world : WorldConfig
        Ground box and ``dt``.
    cfg : TargetsConfig
        Birth, motion and survival settings.
    birth_rng, motion_rng : numpy.random.Generator
        Independent streams for births and for survival/motion noise.

    Attributes
    ----------
    states : ndarray, shape (m, 4)
        Current target states ``[x, y, vx, vy]`` [m, m/s].
    ids : ndarray of int64, shape (m,)
        Unique target ids (0, 1, ... in birth order; never reused).
    corners : ndarray of int64, shape (m,)
        Index of the corner each target was born at (order of :attr:`WorldConfig.corners`).
    """

    def __init__(self, world: WorldConfig, cfg: TargetsConfig, birth_rng: np.random.Generator,
                 motion_rng: np.random.Generator) -> None:
        self.world = world
        self.cfg = cfg
        self._birth_rng = birth_rng
        self._motion_rng = motion_rng
        self.F, self.Q = cv_model(world.dt, cfg.process_noise)
        # Q may be singular only if q = 0; a Cholesky of zero is then replaced by zeros.
        self._Q_chol = np.linalg.cholesky(self.Q) if cfg.process_noise > 0 else np.zeros((4, 4))
        self._lo = np.asarray(world.box_min, dtype=float)
        self._hi = np.asarray(world.box_max, dtype=float)
        self._corners = world.corners
        self.states = np.zeros((0, 4))
        self.ids = np.zeros(0, dtype=np.int64)
        self.corners = np.zeros(0, dtype=np.int64)
        self._next_id = 0
        self.last_births = 0

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """Mask of the ground positions ``xy`` (m, 2) inside the (closed) box."""
        return np.all((xy >= self._lo) & (xy <= self._hi), axis=1)

    def draw_births(self, count: int) -> tuple:
        """Draw ``count`` birth states from the birth stream.

        Returns
        -------
        states : ndarray, shape (count, 4)
        corners : ndarray of int64, shape (count,)
        """
        rng = self._birth_rng
        corner = rng.integers(0, 4, size=count)
        base = self._corners[corner]
        inward = np.sign(self._corners.mean(axis=0) - base)
        pos = base + inward * np.abs(rng.normal(0.0, self.cfg.birth_spread, size=(count, 2)))
        pos = np.clip(pos, self._lo, self._hi)
        heading = self._corners[(corner + 2) % 4] - pos
        norm = np.linalg.norm(heading, axis=1, keepdims=True)
        vel = self.cfg.speed * heading / np.maximum(norm, 1e-12)
        return np.hstack([pos, vel]), corner.astype(np.int64)

    def advance(self) -> None:
        """One step: survival, motion ``s = F s + w``, exits, then Poisson births."""
        m = self.states.shape[0]
        if m:
            rng = self._motion_rng
            alive = rng.random(m) < self.cfg.p_survival
            noise = rng.standard_normal((m, 4)) @ self._Q_chol.T
            moved = self.states @ self.F.T + noise
            keep = alive & self.inside(moved[:, :2])
            self.states, self.ids, self.corners = moved[keep], self.ids[keep], self.corners[keep]
        count = int(self._birth_rng.poisson(self.cfg.birth_rate))
        self.last_births = count
        if count:
            born, corner = self.draw_births(count)
            ids = np.arange(self._next_id, self._next_id + count, dtype=np.int64)
            self._next_id += count
            self.states = np.vstack([self.states, born])
            self.ids = np.concatenate([self.ids, ids])
            self.corners = np.concatenate([self.corners, corner])


__all__ = ['TargetPopulation', 'cv_model']
