"""Cardinality consensus (``eqn: consnss crdinlty updte``) and the rescaling that follows it."""

from __future__ import annotations

import math
from typing import Container, Mapping

import numpy as np

from mtt_msgs_py.types import Configuration, GaussianMixture


def consensus_round(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One consensus round over a whole team, ``x(l) = A x(l-1)``.

    .. math:: \\tilde\\alpha^i(l) = \\sum_{j \\in N_i \\cup \\{i\\}} A_{ij} \\tilde\\alpha^j(l-1)

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Consensus weights (doubly stochastic for convergence to the average).
    x : ndarray, shape (n,)
        Values (cardinalities) of the n robots.
    """
    A = np.asarray(A, dtype=float)
    x = np.asarray(x, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f'A: expected a square matrix, got shape {A.shape}')
    if x.shape != (A.shape[0],):
        raise ValueError(f'x: expected shape ({A.shape[0]},), got {x.shape}')
    return A @ x


def consensus_iterate(A: np.ndarray, x: np.ndarray, rounds: int) -> np.ndarray:
    """``rounds`` consensus rounds, ``A^L x``."""
    if int(rounds) < 0:
        raise ValueError(f'rounds: must be >= 0, got {rounds!r}')
    for _ in range(int(rounds)):
        x = consensus_round(A, x)
    return np.asarray(x, dtype=float)


def normalise_weights(weights: Mapping[int, float]) -> dict:
    """The weights divided by their sum, keyed in ascending robot order.

    Raises
    ------
    ValueError
        If a weight is negative or not finite, or all are zero.
    """
    # plain floats: a row of A has a handful of entries, numpy would only add call overhead
    keys = sorted(int(k) for k in weights)
    vals = [float(weights[k]) for k in keys]
    if not vals:
        raise ValueError('weights: empty')
    if not all(math.isfinite(v) and v >= 0.0 for v in vals):
        raise ValueError(f'weights: must be finite and >= 0, got {dict(zip(keys, vals))}')
    tot = math.fsum(vals)
    if tot <= 0.0:
        raise ValueError(f'weights: sum must be positive, got {tot!r}')
    return {k: v / tot for k, v in zip(keys, vals)}


def heard_weights(weights: Mapping[int, float], robot: int, heard: Container[int]) -> dict:
    """``weights`` restricted to ``robot`` and the robots in ``heard``, renormalised (:func:`normalise_weights`).

    A robot's row of A in a round where some neighbours' packets are missing: the missing ones
    drop out and the rest share their weight (:meth:`tracker_node.tracker.Tracker.fuse`).
    """
    return normalise_weights({int(k): float(v) for k, v in weights.items() if int(k) == robot or int(k) in heard})


def fusion_row(config: Configuration, robot: int) -> dict:
    """Robot ``robot``'s row of the fusion weights ``A`` on itself and its neighbours, ascending ids.

    What :meth:`~tracker_node.tracker.Tracker.fuse` takes as ``weights``; the headless engine and
    the tracker node both build it here.
    """
    ids = sorted([int(robot)] + config.neighbours(robot))
    return {j: float(config.weights[robot, j]) for j in ids}


def local_consensus(weights: Mapping[int, float], values: Mapping[int, float]) -> float:
    """Per-robot form: ``sum_j w_j x_j`` over the keys of ``weights`` (ascending order).

    ``weights`` is the robot's row of A restricted to itself and the neighbours it heard from
    (already renormalised by the caller if some were dropped); ``values`` must hold every key.
    """
    total = 0.0
    for k in sorted(weights):
        if k not in values:
            raise ValueError(f'values: missing robot {k}')
        total += float(weights[k]) * float(values[k])
    return total


def check_cardinality(cardinality: float) -> float:
    """``cardinality`` as a float, or a ValueError naming it unless it is finite and >= 0."""
    if not (np.isfinite(cardinality) and cardinality >= 0.0):
        raise ValueError(f'cardinality: must be finite and >= 0, got {cardinality!r}')
    return float(cardinality)


def rescale(mixture: GaussianMixture, cardinality: float) -> GaussianMixture:
    """Rescale the weights so they sum to ``cardinality``: ``alpha_i <- alpha_i c / sum alpha``.

    A mixture with zero total weight is returned unchanged (nothing to scale).
    """
    check_cardinality(cardinality)
    tot = mixture.total_weight
    if tot <= 0.0:
        return mixture
    return GaussianMixture.unchecked(mixture.weights * (cardinality / tot), mixture.means, mixture.covs)


__all__ = ['consensus_round', 'consensus_iterate', 'normalise_weights', 'heard_weights', 'fusion_row',
           'local_consensus', 'check_cardinality', 'rescale']
