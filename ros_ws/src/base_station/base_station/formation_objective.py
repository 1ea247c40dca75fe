"""Coverage objective and constraint violations of formation synthesis (no ROS).

Paper Sec. Formation Synthesis, ``obj-coverage`` .. ``teamdist2target``, with our correction:
only overlapping FOV pairs are penalised (``max(0, 2 d_sen - d)``), so that the
objective of a spread-out team is the sum of its FOV areas.
"""

from __future__ import annotations

from typing import Dict

import numpy as np

from base_station.params import FormationParams


def pair_distances(positions: np.ndarray) -> np.ndarray:
    """Distances ``||X_i - X_j||`` of all pairs ``i < j`` in ``np.triu_indices(n, 1)`` order [m]."""
    i, j = np.triu_indices(positions.shape[0], 1)
    return np.linalg.norm(positions[i] - positions[j], axis=1)


def coverage_objective(positions: np.ndarray, d_sen: float) -> float:
    r"""Coverage objective to maximise, our corrected form of ``eqn: obj-coverage``.

    .. math::
        J(X) = \pi \sum_i \Big(d_{sen}^2 - \sum_{j \ne i} \tfrac12 \max(0, 2 d_{sen}
               - \|X_i - X_j\|)^2\Big)
             = \pi \Big(n d_{sen}^2 - \sum_{i<j} \max(0, 2 d_{sen} - \|X_i - X_j\|)^2\Big)

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Robot positions [m].
    d_sen : float
        FOV radius [m] (the same for every robot).

    Returns
    -------
    float
        ``J`` [m^2]; ``pi n d_sen^2`` when no two FOV discs overlap.
    """
    overlap = np.maximum(0.0, 2.0 * d_sen - pair_distances(positions))
    return float(np.pi * (positions.shape[0] * d_sen ** 2 - np.sum(overlap ** 2)))


def constraint_violations(positions: np.ndarray, adjacency: np.ndarray, target_centroid: np.ndarray,
                          params: FormationParams) -> Dict[str, float]:
    r"""Largest violation [m] of each constraint family of formation synthesis.

    ``eqn: con-collision`` (edges: ``d_s <= ||X_i - X_j|| <= d_mc``), ``eqn: con-nonneighbor``
    (every pair: ``||X_i - X_j|| >= d_s``), ``eqn: con-box`` (``B_min <= X_i <= B_max``) and
    ``eqn: teamdist2target`` on the ground plane (``||mean_i X_i[:2] - X_target|| <= E``).

    Returns
    -------
    dict
        ``{'comm': ..., 'safety': ..., 'box': ..., 'centroid': ...}``, each ``>= 0`` (0 when the
        family holds).
    """
    n = positions.shape[0]
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    edge = np.asarray(adjacency, bool)[i, j]
    lo, hi = np.asarray(params.box_min, float), np.asarray(params.box_max, float)
    centroid = positions[:, :2].mean(axis=0)
    return {
        'comm': float(np.max(d[edge] - params.d_comm, initial=0.0)),
        'safety': float(np.max(params.d_safe - d, initial=0.0)),
        'box': float(max(np.max(lo - positions, initial=0.0), np.max(positions - hi, initial=0.0))),
        'centroid': float(max(0.0, np.linalg.norm(centroid - np.asarray(target_centroid, float))
                              - params.team_target_distance)),
    }


def max_constraint_violation(positions: np.ndarray, adjacency: np.ndarray, target_centroid: np.ndarray,
                             params: FormationParams) -> float:
    """Largest violation [m] over all constraints (see :func:`constraint_violations`)."""
    return max(constraint_violations(positions, adjacency, target_centroid, params).values())


def tree_coverage_optimum(n: int, d_sen: float, d_comm: float) -> float:
    r"""Closed-form optimum of the corrected coverage objective for a tree graph.

    Every edge overlaps by at least ``max(0, 2 d_sen - d_mc)``; the optimum puts edges at
    ``d_mc`` and all other pairs at least ``2 d_sen`` apart (possible in 3D for trees of small
    degree with room in the box):

    .. math:: J^* = \pi\,(n d_{sen}^2 - (n - 1) \max(0, 2 d_{sen} - d_{mc})^2)

    It is an upper bound of :func:`coverage_objective` for every feasible formation of any
    connected graph.
    """
    return float(np.pi * (n * d_sen ** 2 - (n - 1) * max(0.0, 2.0 * d_sen - d_comm) ** 2))
