"""Arithmetic mean fusion of Gaussian-mixture PHDs (Li et al. 2018).

* :func:`amf_exact` -- ``eqn: AMF GM-PHD``: ``v_AMF = sum_j omega_j v_j`` (all components kept).
* :func:`amf_reduce` -- the reduction of components that describe the same target, one per robot
  (``eqn: AMF weight rule`` .. ``eqn: AMF covariance rule``). **Deviation from the paper:** its
  weight rule sums the alphas without the fusion weights (``alpha = sum_i alpha_i``), which is
  not the arithmetic mean it starts from and multiplies the cardinality by the number of robots.
  We follow the mean: the reduced component carries exactly the mass the components
  have in ``v_AMF``, ``alpha = sum_i omega_i alpha_i``, and the state rule weights accordingly,
  ``mu = sum_i omega_i alpha_i mu_i / alpha``. The covariance rule is the paper's,
  ``P = sum_i omega_i P_i``, with the omegas renormalised over the components being reduced.
* :class:`AMFRule` (:data:`AMF_RULE`, ``AMF_RULE.fuse(...)``) -- what the tracker uses:
  sequential (own first, then neighbours in ascending id) gated optimal one-to-one association
  (:func:`~tracker_node.association.sequential_fusion`; as for GMF, squared Mahalanobis distance
  with ``P_a + P_b``) decides which T-GCs describe the same target; each group is reduced with
  :func:`amf_reduce`; an unmatched T-GC of robot ``j`` keeps its place in the mean with mass
  ``omega_j alpha`` (the other robots contribute 0 mass there, as in ``v_AMF``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from mtt_msgs_py.types import GaussianMixture
from tracker_node.association import FusionRule, stack_sources
from tracker_node.gmphd import symmetrise


def amf_exact(mixtures: Sequence[GaussianMixture], omegas: Sequence[float]) -> GaussianMixture:
    """``eqn: AMF GM-PHD``: ``v_AMF = sum_j omega_j sum_i alpha^j_i N(s; mu^j_i, P^j_i)``.

    Parameters
    ----------
    mixtures : sequence of GaussianMixture
    omegas : sequence of float
        Normalised fusion weights (non-negative, summing to 1).
    """
    w = np.asarray(omegas, dtype=float)
    if w.shape != (len(mixtures),) or len(mixtures) == 0:
        raise ValueError(f'omegas: expected {len(mixtures)} weights, got shape {w.shape}')
    if not np.all(np.isfinite(w)) or np.any(w < 0) or abs(w.sum() - 1.0) > 1e-9:
        raise ValueError(f'omegas: must be >= 0 and sum to 1, got {w.tolist()}')
    parts = [GaussianMixture.unchecked(wj * m.weights, m.means, m.covs) for wj, m in zip(w, mixtures)]
    return GaussianMixture.concatenate(parts)


def amf_reduce(alphas: np.ndarray, means: np.ndarray, covs: np.ndarray,
               omegas: np.ndarray) -> tuple:
    """Reduce groups of components describing one target each (batched over groups).

    .. math::
        \\alpha = \\sum_i \\omega_i \\alpha_i, \\quad
        \\mu = \\frac{\\sum_i \\omega_i \\alpha_i \\mu_i}{\\alpha}, \\quad
        P = \\frac{\\sum_i \\omega_i P_i}{\\sum_i \\omega_i}

    (``eqn: AMF weight rule``, ``eqn: AMF state rule``, ``eqn: AMF covariance rule``, with the
    fusion weights in the weight rule -- see the module docstring). If all ``alpha_i`` of a group
    are 0 the mean is the omega-weighted mean of the ``mu_i``.

    Parameters
    ----------
    alphas, omegas : ndarray, shape (..., n)
    means : ndarray, shape (..., n, d)
    covs : ndarray, shape (..., n, d, d)

    Returns
    -------
    alpha (...), mean (..., d), cov (..., d, d)
    """
    alphas = np.asarray(alphas, dtype=float)
    omegas = np.broadcast_to(np.asarray(omegas, dtype=float), alphas.shape)
    wa = omegas * alphas
    alpha = wa.sum(axis=-1)
    s = omegas.sum(axis=-1)
    safe = np.where(alpha > 0.0, alpha, 1.0)
    mean_a = np.einsum('...i,...id->...d', wa, means) / safe[..., None]
    mean_w = np.einsum('...i,...id->...d', omegas, means) / s[..., None]
    mean = np.where((alpha > 0.0)[..., None], mean_a, mean_w)
    cov = symmetrise(np.einsum('...i,...iab->...ab', omegas, covs) / s[..., None, None])
    return alpha, mean, cov


class AMFRule(FusionRule):
    """Running omega-weighted sums of each group (``sum w alpha``, ``sum w alpha mu``,
    ``sum w mu``, ``sum w P``, ``sum w``), reduced at the end with the rules of
    :func:`amf_reduce`. :func:`tracker_node.kernels.amf_fusion` computes the same fusion in
    compiled code."""

    compiled_kernel = 'amf_fusion'

    def start(self, own: GaussianMixture, weight: float, sources: Sequence[GaussianMixture]) -> dict:
        offset, alpha, mean, cov = stack_sources(own, sources)
        w = float(weight)
        return {'src_alpha': alpha, 'src_mean': mean, 'src_cov': cov, 'offset': offset, 'size': len(own),
                'wa': w * alpha, 'wam': w * alpha[:, None] * mean, 'wm': w * mean, 'wp': w * cov,
                'w': np.full(alpha.shape[0], w)}

    def current(self, state: dict) -> tuple:
        size = state['size']
        wa, w = state['wa'][:size], state['w'][:size]
        safe = np.where(wa > 0.0, wa, 1.0)
        mean = np.where((wa > 0.0)[:, None], state['wam'][:size] / safe[:, None], state['wm'][:size] / w[:, None])
        return mean, symmetrise(state['wp'][:size] / w[:, None, None])

    def combine(self, state: dict, rows: np.ndarray, source: int, index: np.ndarray, weight: float) -> None:
        g = state['offset'][source + 1] + index
        alpha, mean = state['src_alpha'][g], state['src_mean'][g]
        state['wa'][rows] += weight * alpha
        state['wam'][rows] += weight * alpha[:, None] * mean
        state['wm'][rows] += weight * mean
        state['wp'][rows] += weight * state['src_cov'][g]
        state['w'][rows] += weight

    def add(self, state: dict, source: int, index: np.ndarray, weight: float) -> None:
        g = state['offset'][source + 1] + index
        rows = np.arange(state['size'], state['size'] + g.size)
        alpha, mean = state['src_alpha'][g], state['src_mean'][g]
        state['wa'][rows] = weight * alpha
        state['wam'][rows] = weight * alpha[:, None] * mean
        state['wm'][rows] = weight * mean
        state['wp'][rows] = weight * state['src_cov'][g]
        state['w'][rows] = weight
        state['size'] += g.size

    def finalize(self, state: dict) -> GaussianMixture:
        if state['size'] == 0:
            return GaussianMixture.empty()
        mean, cov = self.current(state)
        return GaussianMixture.unchecked(state['wa'][:state['size']], mean, cov)


#: The rule object of ``'amf'`` in :data:`tracker_node.fusion_rules.RULES`.
AMF_RULE = AMFRule()


__all__ = ['amf_exact', 'amf_reduce', 'AMFRule', 'AMF_RULE']
