"""Target-likely Gaussian components (T-GCs): the rank rule of Li et al. (2018, partial consensus).

The paper defines the T-GC count once as ``ceil(alpha)`` and once as "the integer closest to the
expected number of targets". We use the closest integer, ``N = floor(alpha + 1/2)`` (halves round
up, never to even): with ``ceil`` a PHD holding a single birth component of weight 0.05 would
already publish one T-GC, i.e. report a target where almost surely there is none.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from mtt_msgs_py.types import GaussianMixture


def tgc_count(total_weight: float) -> int:
    """Number of T-GCs: the integer closest to the total weight, ``floor(alpha + 1/2)``.

    Raises
    ------
    ValueError
        If ``total_weight`` is negative or not finite.
    """
    if not (np.isfinite(total_weight) and total_weight >= 0.0):
        raise ValueError(f'total_weight: must be finite and >= 0, got {total_weight!r}')
    return int(np.floor(total_weight + 0.5))


def select_tgc_indices(mixture: GaussianMixture, eligible: Optional[np.ndarray] = None) -> np.ndarray:
    """Indices of the T-GCs of ``mixture``: the rank rule, optionally on a part of the PHD.

    Without ``eligible``: the ``tgc_count(sum w)`` heaviest components. With a boolean mask
    ``eligible`` (m,): the ``tgc_count(sum of the eligible weights)`` heaviest eligible
    components -- the rank rule applied to that part of the PHD only (the tracker passes its
    detected part, see :class:`~tracker_node.tracker.Tracker`).

    Ties are broken by component index; the result is ordered heaviest first and never longer
    than the (eligible part of the) mixture.
    """
    if eligible is None:
        n = min(tgc_count(mixture.total_weight), len(mixture))
        order = np.lexsort((np.arange(len(mixture)), -mixture.weights))
        return order[:n]
    eligible = np.asarray(eligible, dtype=bool)
    if eligible.shape != (len(mixture),):
        raise ValueError(f'eligible: expected shape ({len(mixture)},), got {eligible.shape}')
    idx = np.flatnonzero(eligible)
    n = min(tgc_count(float(mixture.weights[idx].sum())), idx.size)
    return idx[np.lexsort((idx, -mixture.weights[idx]))][:n]


def select_tgcs(mixture: GaussianMixture) -> GaussianMixture:
    """The T-GCs of ``mixture`` (rank rule), heaviest first."""
    return mixture.take(select_tgc_indices(mixture))


__all__ = ['tgc_count', 'select_tgc_indices', 'select_tgcs']
